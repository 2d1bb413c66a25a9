"""The workcell control channel's format: what ``softarm emulate --workcell`` serves on its
camera server under ``/workcell`` and ``RemoteWorkcell`` (``workcell.py`` here) sends.
Pure: requests parsed, replies built and read; no I/O (docs/workcell-channel.md).

Endpoints (the reply is one JSON object; an error is ``{"error": "one line"}`` with an
HTTP status of 400 bad argument, 404 unknown command or no workcell, 405 wrong method,
409 the scene refuses, 503 the emulated arm stopped, 504 no result in time):

- ``POST /workcell/place?seed=N[&reachable=0]``: a random placement where the arm
  reaches (``reachable=0``: deliberately out of reach); reply: the Placement;
- ``POST /workcell/place?x=..&y=..&z=..[&tilt_deg=..]``: stand it at the given centre
  (world frame, mm), leaning ``tilt_deg``; reply: the Placement;
- ``POST /workcell/remove``, ``POST /workcell/knock``: take it away, knock it over;
  reply: the state afterwards;
- ``GET /workcell/state``: ``t_s`` (arm clock), ``centre_mm``, ``axis``,
  ``pads_touching``;
- ``GET /workcell``: the list of endpoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from urllib.parse import parse_qsl, urlsplit

from softarm_cli.arm.protocol import MISHAPS, CylinderPose, Placement

PREFIX = "/workcell"
# command -> the one HTTP method it takes; each mishap of Workcell.disturb is a command
ENDPOINTS: dict[str, str] = {"place": "POST", "remove": "POST",
                             **{m: "POST" for m in MISHAPS}, "state": "GET"}
USAGE = ("POST /workcell/place?seed=N[&reachable=0]",
         "POST /workcell/place?x=..&y=..&z=..[&tilt_deg=..]", "POST /workcell/remove",
         *(f"POST /workcell/{m}" for m in MISHAPS), "GET /workcell/state")
_PLACE_HOW = ("seed=N [&reachable=0|1] (a random placement where the arm reaches), or "
              "x=..&y=..&z=.. (centre, mm, world frame) [&tilt_deg=..]")


class ChannelError(Exception):
    """A request the channel answers with an error: HTTP ``status`` and one line.
    ``allow``: the method to name in an Allow header (405)."""

    def __init__(self, status: int, message: str, allow: str | None = None) -> None:
        super().__init__(message)
        self.status, self.message, self.allow = status, message, allow


@dataclass(frozen=True)
class Command:
    """One parsed request. ``name``: a key of ENDPOINTS, or "help" (``GET /workcell``).
    ``args`` for place: ``seed`` (int) and ``reachable`` (bool), or ``centre_mm``
    (3 floats) and ``tilt_deg`` (float)."""

    name: str
    args: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        """``METHOD /workcell/name``, for messages."""
        if self.name == "help":
            return f"GET {PREFIX}"
        return f"{ENDPOINTS[self.name]} {PREFIX}/{self.name}"


def is_channel_path(target: str) -> bool:
    """Whether an HTTP request target belongs to the channel (``/workcell...``)."""
    path = urlsplit(target).path
    return path == PREFIX or path.startswith(PREFIX + "/")


def parse_request(method: str, target: str) -> Command:
    """The command an HTTP request asks for. ChannelError (400/404/405) with what was
    wrong and what is allowed."""
    parts = urlsplit(target)
    path = parts.path.rstrip("/")
    if path == PREFIX:
        if method != "GET":
            raise ChannelError(405, f"{PREFIX} takes GET (the list of endpoints), not {method}",
                               allow="GET")
        return Command("help")
    name = path[len(PREFIX) + 1:]
    if name not in ENDPOINTS:
        raise ChannelError(404, f"unknown command {method} {parts.path}; allowed: "
                           + ", ".join(USAGE))
    want = ENDPOINTS[name]
    label = f"{want} {PREFIX}/{name}"
    if method != want:
        raise ChannelError(405, f"{PREFIX}/{name} takes {want}, not {method}", allow=want)
    pairs = parse_qsl(parts.query, keep_blank_values=True)
    query: dict[str, str] = {}
    for k, v in pairs:
        if k in query:
            raise ChannelError(400, f"{label}: argument {k!r} given twice")
        query[k] = v
    if name != "place":
        if query:
            raise ChannelError(400, f"{label} takes no arguments (got {', '.join(query)})")
        return Command(name)
    return Command("place", _place_args(label, query))


def _place_args(label: str, q: dict[str, str]) -> dict:
    allowed = ("seed", "reachable", "x", "y", "z", "tilt_deg")
    for k in q:
        if k not in allowed:
            raise ChannelError(400, f"{label}: unknown argument {k!r}; allowed: {_PLACE_HOW}")
    xyz = [k for k in ("x", "y", "z") if k in q]
    if "seed" in q:
        if xyz or "tilt_deg" in q:
            raise ChannelError(400, f"{label}: seed or x, y, z, not both; allowed: {_PLACE_HOW}")
        try:
            seed = int(q["seed"])
        except ValueError:
            seed = -1
        if seed < 0:
            raise ChannelError(400, f"{label}: seed={q['seed']!r}: a whole number >= 0")
        reach = q.get("reachable", "1")
        if reach not in ("0", "1"):
            raise ChannelError(400, f"{label}: reachable={reach!r}: 0 or 1")
        return {"seed": seed, "reachable": reach == "1"}
    if "reachable" in q:
        raise ChannelError(400, f"{label}: reachable goes with seed=N only (a placement at "
                           "given coordinates is where you say)")
    if not xyz:
        raise ChannelError(400, f"{label} needs {_PLACE_HOW}")
    missing = [k for k in ("x", "y", "z") if k not in q]
    if missing:
        raise ChannelError(400, f"{label}: missing {', '.join(missing)}: x, y and z go "
                           "together (centre, mm, world frame)")
    vals = {k: _number(label, k, q[k], "mm" if k != "tilt_deg" else "deg")
            for k in ("x", "y", "z", "tilt_deg") if k in q}
    return {"centre_mm": (vals["x"], vals["y"], vals["z"]), "tilt_deg": vals.get("tilt_deg", 0.0)}


def _number(label: str, key: str, text: str, unit: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not math.isfinite(v):
        raise ChannelError(400, f"{label}: {key}={text!r}: a finite number ({unit})")
    return v


# ----------------------------------------------------------------------------- replies
def _num(v: float) -> float | None:
    return None if not math.isfinite(v) else float(v)  # JSON has no NaN


def placement_json(p: Placement) -> dict:
    return {"centre_mm": None if p.centre_mm is None else list(p.centre_mm),
            "axis": None if p.axis is None else list(p.axis),
            "tilt_deg": _num(p.tilt_deg), "reachable": bool(p.reachable)}


def placement_from_json(d: dict) -> Placement:
    """KeyError/TypeError/ValueError for a reply that is not a Placement."""
    tilt = d["tilt_deg"]
    return Placement(centre_mm=None if d["centre_mm"] is None else _vec3(d["centre_mm"]),
                     axis=None if d["axis"] is None else _vec3(d["axis"]),
                     tilt_deg=math.nan if tilt is None else float(tilt),
                     reachable=bool(d["reachable"]))


def state_json(pose: CylinderPose, pads: tuple[bool, bool]) -> dict:
    return {"t_s": pose.t_s, "centre_mm": list(pose.centre_mm), "axis": list(pose.axis),
            "pads_touching": [bool(pads[0]), bool(pads[1])]}


def pose_from_json(d: dict) -> CylinderPose:
    """KeyError/TypeError/ValueError for a reply that is not a state."""
    return CylinderPose(t_s=float(d["t_s"]), centre_mm=_vec3(d["centre_mm"]),
                        axis=_vec3(d["axis"]))


def pads_from_json(d: dict) -> tuple[bool, bool]:
    a, b = d["pads_touching"]
    if not (isinstance(a, bool) and isinstance(b, bool)):
        raise TypeError("pads_touching: two booleans")
    return a, b


def _vec3(v) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return x, y, z


def help_json() -> dict:
    return {"endpoints": list(USAGE)}


def error_json(message: str) -> dict:
    return {"error": message}

"""The host's side of the emulator's workcell control channel: :class:`RemoteWorkcell`, the
``Workcell`` protocol (``arm/protocol.py``) over HTTP to ``softarm emulate --workcell``
(``channel.py`` has the format, docs/workcell-channel.md the endpoints).

An automated stand-in for the person at a real rig: it places the cylinder, takes it
away, knocks it over, and reports the simulator's ground truth (recorded only, to check
the cameras' judgement). Standard library only (urllib). Every call blocks for one
request, ``timeout_s`` of wall time at most; any failure (nothing listening, no reply in
time, an error reply, a reply that is not the channel's) is an ArmError with one line
naming the URL and what went wrong.
"""

from __future__ import annotations

import http.client
import json
import socket
import urllib.error
import urllib.request
from typing import Sequence
from urllib.parse import urlencode, urlsplit

from softarm_cli.arm.protocol import MISHAPS, CylinderPose, Placement
from softarm_cli.arm.serial import channel as ch
from softarm_cli.config import Config
from softarm_cli.errors import ArmError

# wall time a request may take: longer than the emulator's own WORKCELL_TIMEOUT_S (60 s),
# so a slow plant is told by the emulator's 504 line rather than by a bare timeout here
DEFAULT_TIMEOUT_S = 90.0


class RemoteWorkcell:
    """The workcell of an emulator, at its channel's base URL ``url``
    (``http://127.0.0.1:PORT/workcell``, the 4th line ``softarm emulate --workcell``
    prints). ``cfg``: the run's configuration (the cylinder it hosts is the emulator's;
    kept beside the URL for messages and for the factory's one signature). Nothing is
    sent until the first call."""

    def __init__(self, url: str, cfg: Config, timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.netloc:
            raise ArmError(f"workcell channel {url!r}: not an http:// URL (softarm emulate "
                           "--workcell prints it: http://127.0.0.1:PORT/workcell)")
        self.url = url.rstrip("/")
        self.cfg = cfg
        self.timeout_s = float(timeout_s)

    # ------------------------------------------------------------------ protocol
    def place(self, seed: int, reachable: bool = True, again: str = "") -> Placement:
        """Put the cylinder at the emulator's random placement ``seed`` (reachable: where
        the arm reaches; else deliberately out of reach); ``again`` (why the last one was
        not used) changes nothing: the seed draws anew. Blocks for the reply (~0.1 s)."""
        reply = self._call("POST", "place", seed=int(seed), reachable=int(bool(reachable)))
        return self._read(reply, ch.placement_from_json, "place")

    def place_at(self, centre_mm: Sequence[float], tilt_deg: float = 0.0) -> Placement:
        """Stand the cylinder on its pedestal at ``centre_mm`` (world frame, mm), leaning
        ``tilt_deg`` sideways to the arm's reach (outside the ``Workcell`` protocol)."""
        x, y, z = (float(v) for v in centre_mm)
        reply = self._call("POST", "place", x=repr(x), y=repr(y), z=repr(z),
                           tilt_deg=repr(float(tilt_deg)))
        return self._read(reply, ch.placement_from_json, "place")

    def remove(self) -> None:
        """Take the cylinder away (out of the closed gripper, or off its stand)."""
        self._call("POST", "remove")

    def disturb(self, mishap: str) -> None:
        """A deliberate mishap (``MISHAPS``: "knock"); blocks until the cylinder rests."""
        if mishap not in MISHAPS:
            raise ArmError(f"workcell channel {self.url}: mishap {mishap!r} is not known; "
                           f"allowed: {', '.join(MISHAPS)}")
        self._call("POST", mishap)

    def cylinder_pose(self) -> CylinderPose:
        """The cylinder's ground truth now (the emulated arm's clock, mm, unit axis)."""
        return self._read(self._call("GET", "state"), ch.pose_from_json, "state")

    def pads_touching(self) -> tuple[bool, bool]:
        """Whether each finger pad touches the cylinder now (the emulator's contacts)."""
        return self._read(self._call("GET", "state"), ch.pads_from_json, "state")

    def close(self) -> None:
        """Nothing to release: every request had its own connection."""

    # ------------------------------------------------------------------ HTTP
    def _call(self, method: str, name: str, **query) -> dict:
        full = f"{self.url}/{name}" + (f"?{urlencode(query)}" if query else "")
        req = urllib.request.Request(full, method=method,
                                     data=b"" if method == "POST" else None)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as resp:
                body = resp.read()
        except urllib.error.HTTPError as exc:
            raise ArmError(f"workcell channel {method} {full}: the emulator answered "
                           f"{exc.code}: {_error_line(exc)}") from None
        except urllib.error.URLError as exc:
            raise ArmError(f"workcell channel {method} {full}: {self._why(exc.reason)}") from None
        except (OSError, http.client.HTTPException) as exc:  # timeouts, resets mid-reply
            raise ArmError(f"workcell channel {method} {full}: {self._why(exc)}") from None
        try:
            reply = json.loads(body)
            if not isinstance(reply, dict):
                raise ValueError("not an object")
        except ValueError:
            raise ArmError(f"workcell channel {method} {full}: the reply is not the channel's "
                           f"JSON ({body[:60]!r})") from None
        return reply

    def _why(self, reason) -> str:
        netloc = urlsplit(self.url).netloc
        if isinstance(reason, ConnectionRefusedError):
            return (f"connection refused: nothing listens at {netloc} (is `softarm emulate "
                    "--workcell` running?)")
        if isinstance(reason, (socket.timeout, TimeoutError)):
            return f"no reply within {self.timeout_s:g} s"
        if isinstance(reason, OSError) and reason.strerror:
            return reason.strerror
        return str(reason) or type(reason).__name__

    def _read(self, reply: dict, parse, name: str):
        try:
            return parse(reply)
        except (KeyError, TypeError, ValueError) as exc:
            raise ArmError(f"workcell channel {self.url}/{name}: the reply lacks what the "
                           f"channel sends ({type(exc).__name__}: {exc})") from None


def _error_line(exc: urllib.error.HTTPError) -> str:
    """The channel's one error line from an error reply, or the HTTP reason."""
    try:
        line = json.loads(exc.read()).get("error")
    except (ValueError, AttributeError, OSError):
        line = None
    return line if isinstance(line, str) and line else (exc.reason or "no reason given")


__all__ = ["DEFAULT_TIMEOUT_S", "RemoteWorkcell"]

"""Characterisation sessions: the plant measurements of the paper's Fig. 4, 5 and 6.

Each function drives any ``Arm`` (simulated or real, through the protocol only), reads
joint angles from ``arm.ground_truth()`` and returns a plain dict of lists (JSON-ready).
Joints are numbered 1..5 as in the paper (1 = shoulder). Pressures are tube-1
pressures in psi, angles deg, times s on the arm's clock. The functions block on the
arm's clock (settle, rest); they do no I/O. :class:`CharacterizeExperiment` (the
``characterize`` experiment) runs one of them as its one step and emits the result as
Measurement events (:func:`measurement_events`), so `softarm characterize` records an
MCAP like every other session; `softarm report` rebuilds the result from them
(:func:`result_from_measurements`) and draws its figure (characterize_figures.py).

- ``characterize_hysteresis``: Fig. 4, one joint's tube-1 pressure swept 0 -> max -> 0
  in constant increments, the other joints at their home pressures.
- ``characterize_relaxation``: Fig. 5, a pressure step, then the angle over 200 s.
- ``characterize_drift``: Fig. 6, the joint repeatedly moved away from and back to one
  pressure, the angle reached each time; then the same after a one-hour rest.
- ``characterize_repeatability``: how repeatable the posture at given pressures is,
  reached directly or coming up from below (neural-map+'s approach): random target
  pressures reached from random start postures.
- ``characterize_workspace``: section III-C's workspace, "approximately a cube of 750
  mm per side" at "about 3 mm" per pixel: random target pressures as a training run
  draws them, the gripper's ground truth (mm) and both cameras' view of it (px), and
  why targets are lost.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from softarm_cli.arm.limits import pressure_limits
from softarm_cli.arm.protocol import Arm
from softarm_cli.config import Config
from softarm_cli.errors import UsageError
from softarm_cli.record.events import ListSink, Measurement
from softarm_cli.sessions.experiment import Setup
from softarm_cli.sessions.observe import LOSS_CAUSES, Observer, loss_cause
from softarm_cli.sessions.position import POSITION_JOINTS, draw_pressures
from softarm_cli.vision.lights import locate

KINDS = ("hysteresis", "relaxation", "drift", "workspace", "repeatability")


def _check_joint(arm: Arm, joint: int) -> int:
    if not isinstance(joint, int) or isinstance(joint, bool) or not 1 <= joint <= arm.n_joints:
        raise UsageError(f"joint must be a number 1..{arm.n_joints}, got {joint!r}")
    return joint - 1


def _angle(arm: Arm, j: int) -> float:
    gt = arm.ground_truth()
    if gt is None:
        raise UsageError("characterize needs joint angles; this arm reports none")
    return float(gt.joint_angles_deg[j])


def _pressure_range(cfg: Config, j: int) -> tuple[float, float]:
    lo, hi = pressure_limits(cfg.arm)
    return float(lo[j]), float(hi[j])


def _go(arm: Arm, pressures: Sequence[float]) -> bool:
    arm.command(list(pressures))
    return arm.settle().settled


def characterize_hysteresis(arm: Arm, cfg: Config, joint: int, steps: int = 40) -> dict:
    """Sweep joint ``joint``'s tube-1 pressure 0 -> max -> 0 in ``steps`` equal increments
    each way (Fig. 4), settling after every increment.

    Returns ``pressure_psi`` (ascending, steps + 1 values), ``angle_up_deg`` and
    ``angle_down_deg`` (the angle reached at each of those pressures on the way up and
    on the way down), ``max_gap_deg`` (largest |up - down|), ``range_deg`` (angular
    range swept), ``gap_percent`` and ``unsettled`` (settles that timed out).
    """
    j = _check_joint(arm, joint)
    if steps < 2:
        raise UsageError(f"hysteresis sweep needs at least 2 steps, got {steps}")
    _angle(arm, j)  # fail early on an arm without joint angles
    lo, hi = _pressure_range(cfg, j)
    grid = [lo + (hi - lo) * i / steps for i in range(steps + 1)]
    p = [float(x) for x in cfg.arm.home_pressure_psi]
    unsettled = 0
    p[j] = grid[0]
    unsettled += not _go(arm, p)  # start of the loop: come down to the lowest pressure
    up, down = [], []
    for x in grid:
        p[j] = x
        unsettled += not _go(arm, p)
        up.append(_angle(arm, j))
    down_rev = [up[-1]]
    for x in reversed(grid[:-1]):
        p[j] = x
        unsettled += not _go(arm, p)
        down_rev.append(_angle(arm, j))
    down = list(reversed(down_rev))
    gap = max(abs(a - b) for a, b in zip(up, down))
    span = max(up + down) - min(up + down)
    return {
        "kind": "hysteresis",
        "joint": joint,
        "pressure_psi": grid,
        "angle_up_deg": up,
        "angle_down_deg": down,
        "max_gap_deg": gap,
        "range_deg": span,
        "gap_percent": 100.0 * gap / span if span > 0 else 0.0,
        "unsettled": unsettled,
    }


def characterize_relaxation(arm: Arm, cfg: Config, joint: int, duration_s: float = 200.0,
                            step_psi: float = 10.0, sample_s: float = 5.0,
                            before_s: float = 600.0) -> dict:
    """Fig. 5: hold the home pressures for ``before_s`` (the rubber relaxes), step joint
    ``joint``'s tube-1 pressure by ``step_psi``, settle, then sample the angle at every
    multiple of ``sample_s`` after the step, resting in between, up to ``duration_s``.

    Returns ``t_s`` (since the step, s), ``angle_deg``, ``step_psi`` and
    ``change_10_200_deg`` (angle at the sample nearest 200 s, or the last, minus the
    angle at the sample nearest 10 s).
    """
    j = _check_joint(arm, joint)
    if duration_s <= 0 or sample_s <= 0:
        raise UsageError("relaxation needs a positive duration_s and sample_s")
    _angle(arm, j)
    lo, hi = _pressure_range(cfg, j)
    p = [float(x) for x in cfg.arm.home_pressure_psi]
    _go(arm, p)
    arm.rest(before_s)
    p[j] = min(max(p[j] + step_psi, lo), hi)
    arm.command(p)
    t0 = arm.now()
    arm.settle()
    ts = [arm.now() - t0]
    angles = [_angle(arm, j)]
    k = int(ts[-1] // sample_s) + 1  # then on the grid k * sample_s after the step
    while k * sample_s <= duration_s + 1e-9:
        wait = k * sample_s - (arm.now() - t0)
        if wait > 0:
            arm.rest(wait)
            ts.append(arm.now() - t0)
            angles.append(_angle(arm, j))
        k += 1

    def near(t: float) -> float:
        return angles[min(range(len(ts)), key=lambda i: abs(ts[i] - t))]

    return {
        "kind": "relaxation",
        "joint": joint,
        "t_s": ts,
        "angle_deg": angles,
        "step_psi": p[j] - float(cfg.arm.home_pressure_psi[j]),
        "change_10_200_deg": near(200.0) - near(10.0),
    }


def characterize_drift(arm: Arm, cfg: Config, joint: int, cycles: int = 40,
                       amplitude_percent: float = 10.0, pressure_psi: float | None = None,
                       rest_s: float = 3600.0) -> dict:
    """Fig. 6: move joint ``joint`` ``cycles`` times away from a fixed tube-1 pressure by
    +``amplitude_percent`` % of its total pressure and back, settling each time, and
    record the angle reached back at the fixed pressure; then rest ``rest_s`` there and
    record it once more.

    Returns ``cycle`` (1..cycles), ``angle_deg``, ``after_rest_angle_deg``,
    ``pressure_psi``, ``amplitude_psi``, ``shift_deg`` (last - first cycle) and
    ``recovery_deg`` (last cycle - after rest).
    """
    j = _check_joint(arm, joint)
    if cycles < 2:
        raise UsageError(f"drift needs at least 2 cycles, got {cycles}")
    _angle(arm, j)
    lo, hi = _pressure_range(cfg, j)
    total = float(cfg.arm.total_pressure_psi[j])
    amp = total * amplitude_percent / 100.0
    p0 = float(cfg.arm.home_pressure_psi[j]) if pressure_psi is None else float(pressure_psi)
    p0 = min(max(p0, lo), hi - amp)
    p = [float(x) for x in cfg.arm.home_pressure_psi]
    angles = []
    for _ in range(cycles):
        p[j] = p0 + amp
        _go(arm, p)
        p[j] = p0
        _go(arm, p)
        angles.append(_angle(arm, j))
    arm.rest(rest_s)
    after = _angle(arm, j)
    return {
        "kind": "drift",
        "joint": joint,
        "cycle": list(range(1, cycles + 1)),
        "angle_deg": angles,
        "after_rest_angle_deg": after,
        "pressure_psi": p0,
        "amplitude_psi": amp,
        "rest_s": rest_s,
        "shift_deg": angles[-1] - angles[0],
        "recovery_deg": angles[-1] - after,
    }


def _extent(values: np.ndarray) -> list[float]:
    """2-98 % extent of each column (the issue's measure: robust to a stray posture)."""
    return [float(v) for v in np.percentile(values, 98, axis=0) - np.percentile(values, 2, axis=0)]


def characterize_workspace(arm: Arm, cfg: Config, targets: int = 300, seed: int | None = None,
                           find_lights: Callable = locate) -> dict:
    """Draw ``targets`` random target pressures as training does (joints 1-3 uniform in
    ``targets.pressure_*``, joints 4-5 at home), settle at each, capture both cameras and
    find the lamps; read the gripper (the lamps' midpoint) from the ground truth.

    Returns (lengths mm, image positions px, angles deg):

    - ``extent_mm`` {x, y, z}: 2-98 % extent of the seen targets along each world axis;
      ``principal_extent_mm`` {major, middle, minor}: the same along the principal axes
      of the cloud (minor: the workspace's thickness);
    - ``extent_px`` {camera1, camera2}: [x, y] 2-98 % extent of the visual input u;
      ``margin_px``: the smallest distance of a lamp's projection from an image edge;
    - ``mm_per_px`` {camera1, camera2}: world motion per image motion, from a linear fit
      of each camera's u to the gripper position (1 / mean singular value, mm/px);
    - ``lost`` {cause: count} and ``lost_fraction`` {cause: share of drawn targets}
      for out_of_frame, hidden_or_faint, merged, extra; ``lost_total_fraction``;
    - ``min_elbow_deg`` (|joint 3|; 0 = elbow straight), ``min_axis_distance_mm`` (gripper
      from joint 1's axis; 0 = hanging straight down, where joint 1 moves nothing),
      ``at_joint_limit_fraction`` (a joint within 1 deg of its limit);
    - ``gripper_mm``, ``u_px``, ``lost_u_px`` (ground-truth projections of the lost ones):
      the points themselves, for the plot.

    Blocks on the arm's clock (one settle per target); no I/O.
    """
    if not isinstance(targets, int) or isinstance(targets, bool) or targets < 10:
        raise UsageError(f"workspace needs at least 10 targets, got {targets!r}")
    rng = np.random.default_rng(cfg.run.seed if seed is None else seed)
    p = [float(x) for x in cfg.arm.home_pressure_psi]
    limits = np.asarray(cfg.plant.joint_range_deg, dtype=float)
    lost = {c: 0 for c in LOSS_CAUSES}
    sizes = [(c.width_px, c.height_px) for c in (cfg.camera1, cfg.camera2)]
    grippers, us, angles, lost_px, margins = [], [], [], [], []
    axis_xy = None
    for _ in range(targets):
        p[:3] = [float(x) for x in draw_pressures(cfg, rng)]
        arm.command(p)
        arm.settle()
        sighting = find_lights(arm.capture(), cfg.vision)
        gt = arm.ground_truth()
        if gt is None:
            raise UsageError("characterize workspace needs the simulator's ground truth; "
                             "this arm reports none")
        px = [tuple(q) for q in gt.lights_px]
        cause = loss_cause(sighting, gt, sizes)
        if cause is not None:
            lost[cause] += 1
            lost_px.append([float(v) for q in (np.mean(px[:2], axis=0), np.mean(px[2:], axis=0))
                            for v in q])
            continue
        if axis_xy is None and gt.joint_positions_mm:
            axis_xy = np.asarray(gt.joint_positions_mm[0][:2], dtype=float)
        grippers.append(gt.gripper_mm)
        us.append(sighting.u)
        angles.append(gt.joint_angles_deg)
        for k, (x, y) in enumerate(px):
            cam = cfg.camera1 if k < 2 else cfg.camera2
            margins.append(min(x, y, cam.width_px - x, cam.height_px - y))
    seen = len(grippers)
    if seen < 3:
        raise UsageError(f"only {seen} of {targets} targets were seen in both cameras; check "
                         "the cameras, lamps and targets.pressure_* ranges")
    g = np.asarray(grippers, dtype=float)
    u = np.asarray(us, dtype=float)
    a = np.asarray(angles, dtype=float)
    centred = g - g.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    ext = _extent(g)
    mm_per_px, extent_px = {}, {}
    design = np.column_stack([centred, np.ones(seen)])
    for c, name in enumerate(("camera1", "camera2")):
        uc = u[:, 2 * c:2 * c + 2]
        extent_px[name] = _extent(uc)
        coef, *_ = np.linalg.lstsq(design, uc, rcond=None)  # u ~ J (g - mean) + b
        sv = np.linalg.svd(coef[:3].T, compute_uv=False)  # px per mm
        mm_per_px[name] = float(1.0 / sv.mean())
    if axis_xy is None:
        axis_xy = np.zeros(2)
    return {
        "kind": "workspace",
        "targets": targets,
        "seen": seen,
        "extent_mm": dict(zip("xyz", ext)),
        "principal_extent_mm": dict(zip(("major", "middle", "minor"),
                                        _extent(centred @ axes.T))),
        "extent_px": extent_px,
        "margin_px": float(min(margins)),
        "mm_per_px": mm_per_px,
        "lost": lost,
        "lost_fraction": {c: n / targets for c, n in lost.items()},
        "lost_total_fraction": sum(lost.values()) / targets,
        "min_elbow_deg": float(np.abs(a[:, 2]).min()),
        "min_axis_distance_mm": float(np.hypot(*(g[:, :2] - axis_xy).T).min()),
        "at_joint_limit_fraction": float(np.mean(np.any(np.abs(a) > limits - 1.0, axis=1))),
        "gripper_mm": g.tolist(),
        "u_px": u.tolist(),
        "lost_u_px": lost_px,
    }




MAX_DWELL_S = 3600.0  # an hour's hold: the paper's pause; the creep's slowest mode is 120 s


def check_dwell(dwell_s: float) -> None:
    """Refuse (UsageError, one line) a repeatability dwell outside 0 .. MAX_DWELL_S s."""
    if not 0.0 <= dwell_s <= MAX_DWELL_S:
        raise UsageError(f"--dwell-s {dwell_s}: allowed 0 to {MAX_DWELL_S:g} s")


def characterize_repeatability(arm: Arm, cfg: Config, targets: int = 12, starts: int = 5,
                               below_psi: Sequence[float] = (0.0, 4.0, 8.0, 16.0, 24.0),
                               hold_s: float = 0.25, seed: int = 1,
                               dwell_s: float = 0.0) -> dict:
    """For each of ``targets`` random target pressures (joints 1-3, the targets range) the
    arm goes there from ``starts`` random postures, each held ``dwell_s`` s once settled
    (the tubes creep towards it meanwhile, and remember it after: a training step holds
    its previous target for seconds; 0: the start is left as soon as it settled),
    directly (0) or with every joint
    coming up from each of ``below_psi`` under, held ``hold_s`` s there
    (``Observer.approach``, neural-map+'s approach), and settles. The lights' midpoint
    in each camera is the simulator's ground truth (px); the scatter of a target is the
    mean over its arrivals of their largest deviation (max-norm over the 4 coordinates)
    from the mean arrival. Returns ``below_psi``, ``mean_px`` and ``median_px`` (over
    targets, one per approach), ``scatter_px`` (targets x approaches), ``targets``,
    ``starts``, ``dwell_s``. Blocks on the arm's clock; no I/O."""
    if targets < 1 or starts < 2:
        raise UsageError(f"repeatability needs a target and two starts, got {targets} and "
                         f"{starts}")
    check_dwell(dwell_s)
    lo, hi = np.asarray(cfg.targets.pressure_min_psi), np.asarray(cfg.targets.pressure_max_psi)
    rng = np.random.default_rng(seed)
    obs = Observer(arm, cfg, ListSink())  # the commands, not recorded: only the result is
    scatter: dict[float, list[float]] = {float(b): [] for b in below_psi}
    for _ in range(targets):
        goal = rng.uniform(lo, hi)
        froms = [rng.uniform(lo, hi) for _ in range(starts)]
        for below in scatter:
            seen = []
            for start in froms:
                obs.send_joints(POSITION_JOINTS, start)
                obs.settle()
                if dwell_s > 0.0:
                    obs.rest(dwell_s)
                obs.approach(POSITION_JOINTS, goal, below, hold_s, every_joint=True)
                obs.settle()
                gt = arm.ground_truth()
                if gt is None:
                    raise UsageError("characterize repeatability needs the simulator's ground "
                                     "truth; this arm reports none")
                px = np.asarray(gt.lights_px).reshape(2, 2, 2)
                seen.append(px.mean(axis=1).ravel())
            seen = np.asarray(seen)
            scatter[below].append(float(np.abs(seen - seen.mean(axis=0)).max(axis=1).mean()))
    return {
        "kind": "repeatability",
        "targets": targets,
        "starts": starts,
        "hold_s": hold_s,
        "dwell_s": dwell_s,
        "below_psi": list(scatter),
        "mean_px": [float(np.mean(v)) for v in scatter.values()],
        "median_px": [float(np.median(v)) for v in scatter.values()],
        "scatter_px": [list(row) for row in zip(*scatter.values())],
    }


# ----------------------------------------------------------------------------- as events
_COUNT_KEYS = ("joint", "targets", "starts", "seen", "unsettled")


def measurement_events(result: dict, step: int, move: int, t_s: float) -> list[Measurement]:
    """A result dict as Measurement events: a number as one ("scalar"), a list of
    numbers as one per entry ("list"), a list of rows as one per row ("rows"), a dict
    by its keys (label "key.sub"); strings are the kind's and not repeated. Pure."""
    kind = str(result["kind"])
    out: list[Measurement] = []

    def add(label: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                add(f"{label}.{k}", v)
        elif isinstance(value, (list, tuple)):
            rows = any(isinstance(v, (list, tuple)) for v in value)
            for i, v in enumerate(value):
                row = tuple(map(float, v)) if rows else (float(v),)
                out.append(Measurement(step, move, t_s, kind, label, i,
                                       "rows" if rows else "list", row))
            if not value:
                out.append(Measurement(step, move, t_s, kind, label, -1, "list", ()))
        elif isinstance(value, (bool, int, float, np.floating, np.integer)):
            out.append(Measurement(step, move, t_s, kind, label, 0, "scalar", (float(value),)))

    for key, value in result.items():
        if key != "kind":
            add(key, value)
    return out


def result_from_measurements(events: Sequence[Measurement]) -> dict:
    """The result dict :func:`measurement_events` was made from (numbers as floats, but
    the counts and the joint number). Pure."""
    if not events:
        raise UsageError("the recording holds no characterisation (no Measurement events)")
    result: dict = {"kind": events[0].kind}
    for e in events:
        *parents, leaf = e.label.split(".")
        node = result
        for p in parents:
            node = node.setdefault(p, {})
        if e.form == "scalar":
            v = e.values[0]
            # counts and joint numbers come back as ints; measured values stay floats
            node[leaf] = int(v) if leaf in _COUNT_KEYS and float(v).is_integer() else v
        else:
            entries = node.setdefault(leaf, [])
            if e.index >= 0:
                entries.append(list(e.values) if e.form == "rows" else e.values[0])
    return result


class CharacterizeExperiment:
    """`softarm characterize KIND` (the ``characterize`` experiment): one step, the
    measurement ``options["kind"]`` (with ``joint``, ``targets``, ...) on the arm; the
    result is its step's result and, as Measurement events, the recording's."""

    section = "settle"  # the plant measurements read the arm's settling (and [targets])
    prefix = "characterize"
    workcell = False
    snapshots = False

    def __init__(self, setup: Setup) -> None:
        self.setup = setup
        self.kind = setup.options.get("kind", "hysteresis")
        if self.kind not in KINDS:
            raise UsageError(f"{self.kind!r}: allowed {', '.join(KINDS)}")

    def start(self) -> bool:
        return True

    def step(self, t: int) -> dict:
        s, o = self.setup, self.setup.options
        arm, cfg, joint = s.arm, s.cfg, int(o.get("joint", 2))
        if self.kind == "workspace":
            result = characterize_workspace(arm, cfg, int(o.get("targets", 300)))
        elif self.kind == "repeatability":
            result = characterize_repeatability(arm, cfg, int(o.get("targets", 12)),
                                                int(o.get("starts", 5)), seed=s.seed,
                                                dwell_s=float(o.get("dwell_s", 0.0)))
        else:
            run = {"hysteresis": characterize_hysteresis, "relaxation": characterize_relaxation,
                   "drift": characterize_drift}[self.kind]
            result = run(arm, cfg, joint)
        for e in measurement_events(result, t, 0, arm.now()):
            s.sink.emit(e)
        return result

    def snapshot(self, t_next: int, final: bool) -> None:
        pass

    def note(self, text: str) -> None:
        pass

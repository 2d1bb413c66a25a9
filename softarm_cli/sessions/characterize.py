"""Characterisation sessions: the plant measurements of the paper's Fig. 4, 5 and 6.

Each function drives any ``Arm`` (simulated or real, through the protocol only), reads
joint angles from ``arm.ground_truth()`` and returns a plain dict of lists (JSON-ready).
Joints are numbered 1..5 as in the paper (1 = shoulder). Pressures are tube-1
pressures in psi, angles deg, times s on the arm's clock. The functions block on the
arm's clock (settle, rest); they do no I/O. ``plot_characterization`` writes a PNG.

- ``characterize_hysteresis``: Fig. 4, one joint's tube-1 pressure swept 0 -> max -> 0
  in constant increments, the other joints at their home pressures.
- ``characterize_relaxation``: Fig. 5, a pressure step, then the angle over 200 s.
- ``characterize_drift``: Fig. 6, the joint repeatedly moved away from and back to one
  pressure, the angle reached each time; then the same after a one-hour rest.
- ``characterize_workspace``: section III-C's workspace, "approximately a cube of 750
  mm per side" at "about 3 mm" per pixel: random target pressures as a training run
  draws them, the gripper's ground truth (mm) and both cameras' view of it (px), and
  why targets are lost.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from softarm_cli.arm.limits import pressure_limits
from softarm_cli.arm.protocol import Arm
from softarm_cli.config import Config
from softarm_cli.errors import UsageError
from softarm_cli.sessions.position import draw_pressures  # the training run's own draw
from softarm_cli.sessions.observe import LOSS_CAUSES, loss_cause
from softarm_cli.vision.lights import locate

KINDS = ("hysteresis", "relaxation", "drift", "workspace")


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


@contextmanager
def _figure(**kwargs):
    """A matplotlib figure (Agg, no display) that is closed however drawing ends."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(**kwargs)
    try:
        yield fig
    finally:
        plt.close(fig)


def _save(fig, path: str | Path) -> Path:
    fig.tight_layout()
    out = Path(path)
    # bbox "tight": a 3-D panel's axis labels reach past its box; nothing is cut
    fig.savefig(out, bbox_inches="tight", pad_inches=0.2)
    return out


def plot_workspace(result: dict, cfg: Config, path: str | Path) -> Path:
    """Targets in both camera images (frames drawn to scale) and in 3D (mm), as a PNG."""
    from matplotlib.patches import Rectangle

    u = np.asarray(result["u_px"], dtype=float).reshape(-1, 4)
    lost = np.asarray(result["lost_u_px"], dtype=float).reshape(-1, 4)
    g = np.asarray(result["gripper_mm"], dtype=float).reshape(-1, 3)
    with _figure(figsize=(13.0, 4.4), dpi=110) as fig:
        for c, cam in enumerate((cfg.camera1, cfg.camera2)):
            ax = fig.add_subplot(1, 3, c + 1)
            ax.add_patch(Rectangle((0, 0), cam.width_px, cam.height_px, fill=False, lw=1.0))
            ax.plot(u[:, 2 * c], u[:, 2 * c + 1], ".", ms=3, label="target (seen)")
            if len(lost):
                ax.plot(lost[:, 2 * c], lost[:, 2 * c + 1], "x", ms=4, color="C3",
                        label="lost (ground truth)")
            ex = result["extent_px"][f"camera{c + 1}"]
            ax.set_title(f"camera {c + 1}: {ex[0]:.0f} x {ex[1]:.0f} px, "
                         f"{result['mm_per_px'][f'camera{c + 1}']:.2f} mm/px", fontsize=9)
            ax.set_xlim(-10, cam.width_px + 10)
            ax.set_ylim(cam.height_px + 10, -10)  # image rows grow downwards
            ax.set_aspect("equal")
            ax.set_xlabel("x (px)")
            ax.set_ylabel("y (px)")
            ax.legend(fontsize=7, loc="lower right")
        from matplotlib.ticker import MaxNLocator

        ax3 = fig.add_subplot(1, 3, 3, projection="3d")
        ax3.scatter(g[:, 0], g[:, 1], g[:, 2], s=3, label="gripper at a target")
        for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):  # few ticks: labels that do not collide
            axis.set_major_locator(MaxNLocator(4))
        ax3.tick_params(labelsize=7)
        ax3.set_xlabel("x (mm)", labelpad=6)
        ax3.set_ylabel("y (mm)", labelpad=6)
        ax3.set_zlabel("z (mm)", labelpad=6)
        ax3.set_box_aspect(None, zoom=0.85)  # room for the labels inside the panel
        ax3.legend(fontsize=7, loc="upper left")
        e = result["extent_mm"]
        ax3.set_title(f"gripper, 2-98 %: {e['x']:.0f} x {e['y']:.0f} x {e['z']:.0f} mm; "
                      f"lost {100 * result['lost_total_fraction']:.1f} %", fontsize=9)
        return _save(fig, path)


def plot_characterization(kind: str, result: dict, path: str | Path,
                          cfg: Config | None = None) -> Path:
    """Draw one characterisation result as a PNG at ``path`` (axes in psi, deg, s; px, mm).

    ``cfg`` (the cameras' image sizes) is needed for ``workspace``."""
    if kind not in KINDS:
        raise UsageError(f"unknown characterisation {kind!r}; choose one of {', '.join(KINDS)}")
    if kind == "workspace":
        if cfg is None:
            raise UsageError("plotting the workspace needs the configuration (image sizes)")
        return plot_workspace(result, cfg, path)
    joint = result.get("joint", "?")
    with _figure(figsize=(7.0, 4.6), dpi=110) as fig:
        ax = fig.add_subplot()
        if kind == "hysteresis":
            p = result["pressure_psi"]
            ax.plot(p, result["angle_up_deg"], "o-", ms=3, label="pressure increasing")
            ax.plot(p, result["angle_down_deg"], "s-", ms=3, label="pressure decreasing")
            ax.set_xlabel("tube-1 pressure (psi)")
            ax.set_ylabel(f"joint {joint} angle (deg)")
            ax.set_title(f"Hysteresis of joint {joint} (cf. Fig. 4): widest gap "
                         f"{result['max_gap_deg']:.2f} deg = {result.get('gap_percent', 0):.1f} % "
                         f"of {result['range_deg']:.1f} deg", fontsize=10)
            ax.legend()
        elif kind == "relaxation":
            ax.plot(result["t_s"], result["angle_deg"], "o-", ms=3)
            ax.set_xlabel("time since the pressure step (s)")
            ax.set_ylabel(f"joint {joint} angle (deg)")
            step = result.get("step_psi", 0.0)
            ax.set_title(f"Relaxation of joint {joint} after a {step:+.1f} psi step (cf. Fig. 5): "
                         f"{result['change_10_200_deg']:+.2f} deg from 10 s to 200 s",
                         fontsize=10)
        else:
            ax.plot(result["cycle"], result["angle_deg"], "o-", ms=3,
                    label=f"back at {result.get('pressure_psi', 0):.1f} psi after each cycle")
            ax.axhline(result["after_rest_angle_deg"], color="C3", ls="--",
                       label=f"after a {result.get('rest_s', 3600) / 3600:.3g} h rest")
            ax.set_xlabel("cycle")
            ax.set_ylabel(f"joint {joint} angle (deg)")
            amp = result.get("amplitude_psi", 0.0)
            ax.set_title(f"Drift of joint {joint} (cf. Fig. 6): {result['shift_deg']:+.2f} deg over "
                         f"{len(result['cycle'])} cycles to +{amp:.1f} psi and back",
                         fontsize=10)
            ax.legend()
        ax.grid(True, alpha=0.3)
        return _save(fig, path)

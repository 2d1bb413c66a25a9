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
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from softarm_cli.arm.limits import pressure_limits
from softarm_cli.arm.protocol import Arm
from softarm_cli.config import Config
from softarm_cli.errors import UsageError

KINDS = ("hysteresis", "relaxation", "drift")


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


def plot_characterization(kind: str, result: dict, path: str | Path) -> Path:
    """Draw one characterisation result as a PNG at ``path`` (axes in psi, deg, s)."""
    if kind not in KINDS:
        raise UsageError(f"unknown characterisation {kind!r}; choose one of {', '.join(KINDS)}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joint = result.get("joint", "?")
    fig, ax = plt.subplots(figsize=(7.0, 4.6), dpi=110)
    try:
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
        fig.tight_layout()
        out = Path(path)
        fig.savefig(out)
    finally:
        plt.close(fig)
    return out

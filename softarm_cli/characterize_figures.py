"""The figures of `softarm characterize` recordings, drawn by `softarm report` from the
recording's Measurement events (sessions/characterize.py rebuilds the result from them):
Figs. 4 (hysteresis), 5 (relaxation), 6 (drift), the workspace (III-C) and the
approach's repeatability. Axes in psi, deg, s, px, mm. Writes PNG files (blocks)."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import numpy as np

from softarm_cli.config import Config
from softarm_cli.errors import UsageError
from softarm_cli.sessions.characterize import KINDS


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
    if kind == "repeatability":
        return plot_repeatability(result, path)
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


def plot_repeatability(result: dict, path: str | Path) -> Path:
    """The scatter of the arrivals at each target (max-norm px) against how far below
    each move came up from (psi): the mean and median over targets."""
    below = result["below_psi"]
    with _figure(figsize=(7.0, 4.6), dpi=110) as fig:
        ax = fig.add_subplot()
        ax.plot(below, result["mean_px"], "o-", label="mean over targets")
        ax.plot(below, result["median_px"], "s--", label="median over targets")
        ax.set_xlabel("each joint comes up from this far below (psi; 0: directly)")
        ax.set_ylabel("scatter of the arrivals (max-norm px)")
        dwell = float(result.get("dwell_s", 0.0))  # recordings of before held no start
        held = f", each held {dwell:g} s" if dwell > 0 else ""
        ax.set_title(f"Repeatability of a posture: {result['targets']:.0f} targets, "
                     f"{result['starts']:.0f} random starts each{held}", fontsize=10)
        ax.set_ylim(bottom=0)
        ax.legend()
        ax.grid(True, alpha=0.3)
        return _save(fig, path)

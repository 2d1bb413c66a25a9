"""Figures and summary statistics from a recording (paper Figs. 7, 8, 9, 11) and of an evaluation.

``step_table`` pulls the per-step outcome out of a recording's StepSummary events;
``windows`` summarises it over windows of 50 steps; ``draw_figures`` writes the
paper's three figures as PNG: final error per step (Fig. 7), fine moves per step
(Fig. 8) and the histogram of fine moves over the mature steps 485-1484 (Fig. 9);
for a `softarm grasp train` run also Fig. 11 (position and orientation error per
step, ``draw_fig11``) and ``grasp_stats`` over its last 100 steps.
``evaluation_stats`` turns evaluation summaries into the JSON of `softarm evaluate`.
``lost_lights`` sums the steps' lost-light counts into rates (of the targets drawn,
of the coarse and of the fine moves); ``MapUse`` finds, from the recording alone,
which neuron won each step (the one nearest the target u in the map the step ranked
it with) and so how many took part (``active_neurons``); ``draw_neural_map`` shows
the map over a recorded frame of each camera. ``compare_runs`` sets a resumed run
beside the run it came from, step by step (the paper's one-hour pause).
Errors are image pixels (max-norm unless named euclid), distances mm.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from softarm_cli.record.events import NeuralMapEvent, Observation, StepSummary, Target
from softarm_cli.sessions.observe import LOSS_CAUSES

WINDOW = 50
# "mature" means these steps of a run and nothing else: the paper's Fig. 9 range (1000
# steps of the mature network), inclusive. (Evaluation's tolerance is another thing:
# tol(t) at sessions/position.EVALUATION_TOLERANCE_STEP, i.e. eq. 13's floor.)
MATURE_FROM, MATURE_TO = 485, 1484
UNDER_PX = 1.0  # under_from_step: the final error a positioning run should stay under, px
ACTIVE_WINDOW = 500  # active_neurons: neurons that won in the last this many steps
COMPARE_STEPS = 100  # compare_runs: the steps right after the resume point
_LOST_COLUMNS = tuple(f"targets_lost_{c}" for c in LOSS_CAUSES) + (
    "coarse_lost", "fine_lost", "abandoned_fine_moves")


def step_table(summaries: Iterable[StepSummary]) -> dict[str, np.ndarray]:
    """Columns of the per-step outcome, sorted by step (a resumed step keeps its last record)."""
    by_step = {s.step: s for s in summaries}
    rows = [by_step[k] for k in sorted(by_step)]
    return {
        "step": np.array([s.step for s in rows], dtype=int),
        "final_error_px": np.array([s.final_error_px for s in rows]),
        "final_error_euclid_px": np.array([s.final_error_euclid_px for s in rows]),
        "coarse_error_px": np.array([s.coarse_error_px for s in rows]),
        "fine_moves": np.array([s.fine_moves for s in rows], dtype=int),
        "tolerance_px": np.array([s.tolerance_px for s in rows]),
        "capped": np.array([s.capped for s in rows], dtype=bool),
        "final_error_mm": np.array([np.nan if s.final_error_mm is None else s.final_error_mm
                                    for s in rows]),
        # lost lights: counted (False in recordings made before they were), then counts
        "lost_counted": np.array([s.coarse_lost is not None for s in rows], dtype=bool),
        # grasp steps (NaN for position steps): orientation errors after the last move
        "orientation_error_px": _optional_column(rows, "orientation_error_px"),
        "orientation_error_deg": _optional_column(rows, "orientation_error_deg"),
        "orientation_coarse_error_px": _optional_column(rows, "orientation_coarse_error_px"),
        "orientation_tolerance_px": _optional_column(rows, "orientation_tolerance_px"),
        **{c: np.array([getattr(s, c) or 0 for s in rows], dtype=int) for c in _LOST_COLUMNS},
    }


def _optional_column(rows: list[StepSummary], name: str) -> np.ndarray:
    return np.array([np.nan if getattr(s, name) is None else getattr(s, name) for s in rows],
                    dtype=float)


def has_orientation(table: dict[str, np.ndarray]) -> bool:
    """True when the steps are a grasp run's (they carry orientation errors)."""
    return bool(np.isfinite(table["orientation_error_px"]).any())


def lost_lights(table: dict[str, np.ndarray]) -> dict | None:
    """Lights lost over the steps of ``table`` that counted them (None when none did).

    Targets drawn = the steps + the reaches given up (each had its target) + the
    targets thrown away; coarse moves = the steps + the reaches given up; fine moves =
    the steps' fine and extra moves + those of the reaches given up. Fractions are of
    these totals; ``targets_lost`` is per cause (LOSS_CAUSES)."""
    m = table["lost_counted"]
    if not m.any():
        return None
    col = {c: int(table[c][m].sum()) for c in _LOST_COLUMNS}
    steps = int(m.sum())
    targets = {c: col[f"targets_lost_{c}"] for c in LOSS_CAUSES}
    given_up = col["coarse_lost"] + col["fine_lost"]
    drawn = steps + given_up + sum(targets.values())
    coarse = steps + given_up
    fine = int(table["fine_moves"][m].sum()) + col["abandoned_fine_moves"]

    def frac(n: int, d: int) -> float:
        return n / d if d else 0.0

    return {
        "steps": steps,
        "targets_drawn": drawn,
        "targets_lost": {**targets, "total": sum(targets.values())},
        "targets_lost_fraction": {**{c: frac(n, drawn) for c, n in targets.items()},
                                  "total": frac(sum(targets.values()), drawn)},
        "coarse_moves": coarse, "coarse_lost": col["coarse_lost"],
        "coarse_lost_fraction": frac(col["coarse_lost"], coarse),
        "fine_moves": fine, "fine_lost": col["fine_lost"],
        "fine_lost_fraction": frac(col["fine_lost"], fine),
        "moves_lost_fraction": frac(given_up, coarse + fine),
    }


def windows(table: dict[str, np.ndarray], size: int = WINDOW) -> list[dict]:
    """Statistics over consecutive windows of ``size`` steps: [start, end] inclusive (the
    last window ends at the run's last step: a 60-step run's is 50-59)."""
    out = []
    steps = table["step"]
    if steps.size == 0:
        return out
    first = (int(steps.min()) // size) * size
    for start in range(first, int(steps.max()) + 1, size):
        m = (steps >= start) & (steps < start + size)
        if not m.any():
            continue
        out.append({
            "start": start,
            "end": min(start + size - 1, int(steps.max())),
            "steps": int(m.sum()),
            "mean_fine_moves": float(table["fine_moves"][m].mean()),
            "max_fine_moves": int(table["fine_moves"][m].max()),
            "median_final_error_px": float(np.median(table["final_error_px"][m])),
            "median_coarse_error_px": float(np.median(table["coarse_error_px"][m])),
            **_window_lost(table, m),
        })
        if has_orientation(table):
            out[-1]["median_orientation_error_px"] = _nanmedian(table["orientation_error_px"][m])
            out[-1]["median_orientation_error_deg"] = _nanmedian(table["orientation_error_deg"][m])
    return out


def _nanmedian(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else None


def _window_lost(table: dict[str, np.ndarray], m: np.ndarray) -> dict:
    """Lost targets and lost moves of a window (None when its steps did not count them)."""
    if not table["lost_counted"][m].any():
        return {"lost_targets": None, "lost_moves": None}
    targets = sum(int(table[f"targets_lost_{c}"][m].sum()) for c in LOSS_CAUSES)
    moves = int(table["coarse_lost"][m].sum() + table["fine_lost"][m].sum())
    return {"lost_targets": targets, "lost_moves": moves}


def under_from_step(table: dict[str, np.ndarray], limit_px: float = UNDER_PX,
                    size: int = WINDOW) -> int | None:
    """The first step of the ``size``-step window (``windows``) from which the median
    final error of every window to the run's end is under ``limit_px`` (px, max-norm):
    how soon the run learnt to position (issue 21: "from which step its median final
    error stays under 1 px"; the paper: about step 200). None: its last window's is not."""
    start = None
    for w in windows(table, size):
        if w["median_final_error_px"] < limit_px:
            start = w["start"] if start is None else start
        else:
            start = None  # it went back over: "stays under" starts again later
    return start


def headline(table: dict[str, np.ndarray]) -> dict:
    """The paper's comparison numbers, where the run is long enough to have them. Over
    t > 250 also the fraction of the targets the coarse move alone reached (no fine move)
    and the coarse error's 90th percentile; over the run, ``under_from_step``."""
    steps, fine, err = table["step"], table["fine_moves"], table["final_error_px"]
    out: dict = {"steps": int(steps.size),
                 "final_error_under_1px_from_step": under_from_step(table)}
    late = steps > 250
    if late.any():
        out["after_250"] = {
            "steps": int(late.sum()),
            "mean_fine_moves": float(fine[late].mean()),
            "coarse_only_fraction": float(np.mean(fine[late] == 0)),
            "p90_coarse_error_px": float(np.percentile(table["coarse_error_px"][late], 90)),
            "max_final_error_px": float(err[late].max()),
            "median_final_error_px": float(np.median(err[late])),
            "median_coarse_error_px": float(np.median(table["coarse_error_px"][late])),
            "median_final_error_mm": float(np.nanmedian(table["final_error_mm"][late]))
            if np.isfinite(table["final_error_mm"][late]).any() else None,
        }
    mature = (steps >= MATURE_FROM) & (steps <= MATURE_TO)
    if mature.any():
        out["mature_485_1484"] = {"steps": int(mature.sum()),
                                  "max_fine_moves": int(fine[mature].max()),
                                  "mean_fine_moves": float(fine[mature].mean())}
    return out


def _save(fig, path: Path) -> Path:
    """Write the figure as PNG (blocks). A file that cannot be written (disk full,
    read-only, ...) raises OutputError with one line."""
    import matplotlib.pyplot as plt

    from softarm_cli import output
    from softarm_cli.errors import OutputError

    fig.tight_layout()
    try:
        output.refuse_existing(path, "a report figure", force=True)  # never a recording
        # bbox "tight": nothing drawn (a two-line title, an axis label under an
        # equal-aspect panel) is cut at the figure's edge
        fig.savefig(path, dpi=120, bbox_inches="tight", pad_inches=0.15)
    except OSError as exc:
        raise OutputError(output.os_error_line(exc, path, "a report figure")) from None
    finally:
        plt.close(fig)
    return path


save_figure = _save  # for the figures of other reports (a sweep's)


def _title(ax, head: str, title: str = "") -> None:
    """A figure's title: what it shows, and under it (smaller) the run it shows, so a
    long recording name never pushes the title off the figure."""
    ax.set_title(f"{head}\n{title}" if title else head, fontsize=10)


def draw_figures(table: dict[str, np.ndarray], out_dir: Path, title: str = "") -> list[Path]:
    """Write fig7-final-error.png, fig8-fine-moves.png, fig9-fine-move-histogram.png."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from softarm_cli import output

    output.prepare_folder(out_dir / "fig7-final-error.png", "the report figures")
    steps = table["step"]
    paths = []

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(steps, table["final_error_px"], ".", ms=2, label="final error (max-norm)")
    ax.plot(steps, table["tolerance_px"], "-", lw=1, color="tab:red", label="tolerance tol(t)")
    ax.set_yscale("log")
    ax.set_xlabel("learning step t")
    ax.set_ylabel("error between position and target [px]")
    _title(ax, "Fig. 7: final error per step", title)
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / "fig7-final-error.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(steps, table["fine_moves"], ".", ms=2, label="fine moves of one step")
    if steps.size >= WINDOW:
        k = np.ones(WINDOW) / WINDOW
        ax.plot(steps[WINDOW - 1:], np.convolve(table["fine_moves"], k, mode="valid"),
                color="tab:orange", label=f"mean over {WINDOW} steps")
    ax.legend(loc="upper right")
    ax.set_xlabel("learning step t")
    ax.set_ylabel("fine moves to reach tolerance")
    _title(ax, "Fig. 8: fine moves per step", title)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / "fig8-fine-moves.png"))

    mature = (steps >= MATURE_FROM) & (steps <= MATURE_TO)
    sel = table["fine_moves"][mature] if mature.any() else table["fine_moves"][steps > 250]
    label = (f"steps {MATURE_FROM}-{MATURE_TO}" if mature.any() else "steps > 250")
    fig, ax = plt.subplots(figsize=(6.5, 4))
    if sel.size:
        ax.hist(sel, bins=np.arange(0, sel.max() + 2) - 0.5, rwidth=0.8)
    else:  # a short run: say why the histogram is empty rather than draw bare axes
        ax.text(0.5, 0.5, f"no step after 250: the run's last step is {int(steps.max())}",
                ha="center", va="center", transform=ax.transAxes)
        ax.set_xticks([])
        ax.set_yticks([])
    ax.set_xlabel("fine moves")
    ax.set_ylabel("targets")
    _title(ax, f"Fig. 9: histogram of fine moves, {label}", title)
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / "fig9-fine-move-histogram.png"))
    return paths


GRASP_LAST_STEPS = 100  # grasp runs: statistics over the last this many steps (700-799 of 800)


def _median_max(a: np.ndarray) -> dict:
    a = a[np.isfinite(a)]
    return {"median": float(np.median(a)) if a.size else None,
            "max": float(a.max()) if a.size else None}


def grasp_stats(table: dict[str, np.ndarray], last: int = GRASP_LAST_STEPS) -> dict:
    """A grasp run's statistics over its last ``last`` steps (the paper's 700-800 of an
    800-step run): position final error (max-norm px), orientation error (px, see
    sessions/grasp.orientation_error_px) and roll error (deg, ground truth), each
    median and max; and the steps they cover."""
    steps = table["step"]
    m = steps >= int(steps.max()) - last + 1
    return {"orientation_error_px": _median_max(table["orientation_error_px"][m]),
            "orientation_error_deg": _median_max(table["orientation_error_deg"][m]),
            "grasp_final_error_px": _median_max(table["final_error_px"][m]),
            "grasp_mean_fine_moves": float(table["fine_moves"][m].mean()),
            "grasp_steps": {"from": int(steps[m].min()), "to": int(steps[m].max())}}


def draw_fig11(table: dict[str, np.ndarray], out_dir: Path, title: str = "") -> Path:
    """Fig. 11 of the paper: (a) the position error and (b) the orientation error per
    step after the last move (px, with their tolerances), and the roll error in deg
    from ground truth beside (b). Writes fig11-position-orientation-error.png."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from softarm_cli import output

    path = out_dir / "fig11-position-orientation-error.png"
    output.prepare_folder(path, "the report figures")
    steps = table["step"]
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    a.plot(steps, table["final_error_px"], ".", ms=2, label="position error (max-norm)")
    a.plot(steps, table["tolerance_px"], "-", lw=1, color="tab:red", label="tolerance")
    a.set_ylabel("position error [px]")
    _title(a, "Fig. 11 (a): positioning error", title)
    b.plot(steps, table["orientation_error_px"], ".", ms=2, label="orientation error [px]")
    b.plot(steps, table["orientation_tolerance_px"], "-", lw=1, color="tab:red",
           label="orientation tolerance [px]")
    deg = table["orientation_error_deg"]
    if np.isfinite(deg).any():
        b.plot(steps, deg, "x", ms=2, color="tab:green", alpha=0.6,
               label="roll error [deg] (ground truth)")
    b.set_ylabel("orientation error [px] / [deg]")
    b.set_xlabel("learning step t")
    b.set_title("Fig. 11 (b): orientation error", fontsize=10)
    for ax in (a, b):
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def draw_neural_map(w_px: np.ndarray, edges: np.ndarray, step: int, out_dir: Path,
                    image_size: tuple[tuple[int, int], tuple[int, int]] = ((565, 350), (565, 350)),
                    title: str = "", frames: Sequence[np.ndarray] | None = None,
                    active: np.ndarray | None = None, active_label: str = "") -> Path:
    """The neural map projected into both cameras (w_k's x1, y1 and x2, y2) with its
    competitive Hebbian edges, as the network stood at ``step``: neural-map.png.

    ``frames`` (uint8 (H, W) per camera, from the recording) are drawn beneath, so
    the neurons are seen against the images they map; ``active`` (neuron indices)
    are marked as the neurons that won (``active_label`` says over which steps)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    out_dir.mkdir(parents=True, exist_ok=True)
    w = np.asarray(w_px, dtype=float).reshape(-1, 4)
    e = np.asarray(edges, dtype=int).reshape(-1, 2)
    won = np.zeros(len(w), dtype=bool)
    if active is not None:
        won[np.asarray(active, dtype=int)] = True
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4))
    for cam, ax in enumerate(axes):
        width, height = image_size[cam]
        if frames is not None:
            ax.imshow(frames[cam], cmap="gray", vmin=0, vmax=255, extent=(0, width, height, 0))
        xy = w[:, 2 * cam:2 * cam + 2]
        if len(e):
            ax.add_collection(LineCollection(xy[e], colors="tab:cyan", linewidths=0.5,
                                             alpha=0.7, label=f"{len(e)} edges (neighbours)"))
        ax.plot(xy[~won, 0], xy[~won, 1], "o", ms=3, mfc="none", color="tab:orange",
                label=f"{int((~won).sum())} neurons" + (" that did not win" if active is not None
                                                        else ""))
        if active is not None:
            ax.plot(xy[won, 0], xy[won, 1], "o", ms=4, color="tab:red",
                    label=f"{int(won.sum())} that won {active_label}".rstrip())
        ax.set_xlim(0, width)
        ax.set_ylim(height, 0)  # image coordinates: y grows downwards
        ax.set_aspect("equal")
        ax.set_xlabel(f"x{cam + 1} [px]")
        ax.set_ylabel(f"y{cam + 1} [px]")
        ax.set_title(f"camera {cam + 1}")
        ax.legend(loc="lower right", fontsize=7)
    fig.suptitle(f"neural map at step {step}: {len(w)} neurons, {len(e)} edges"
                 + (f"\n{title}" if title else ""), fontsize=11)
    return _save(fig, out_dir / "neural-map.png")


class MapUse:
    """Which neuron won each step, from a recording's events alone (feed them in order).

    Step t ranks its target u (the last ``Target`` of the step: the one its summary
    belongs to) in the map as it stood before t learnt, i.e. the ``NeuralMapEvent`` of
    step t - 1; the winner (rank 0) is the neuron nearest u there. A step without the
    map before it (the first step of a run) has no winner here. Keeps the last target
    observation's frames (PNG bytes) for the figure."""

    def __init__(self) -> None:
        self.winners: dict[int, int] = {}  # step -> neuron
        self.last_map: NeuralMapEvent | None = None
        self.frames_png: tuple | None = None
        self._target: dict[int, np.ndarray] = {}

    def add(self, e) -> None:
        if isinstance(e, Target):
            self._target[e.step] = np.asarray(e.u, dtype=float)
        elif isinstance(e, StepSummary):
            u = self._target.pop(e.step, None)
            m = self.last_map
            if u is not None and m is not None and m.step == e.step - 1:
                d2 = np.sum((np.asarray(m.w_px, dtype=float) - u) ** 2, axis=1)
                self.winners[e.step] = int(np.argmin(d2))
        elif isinstance(e, NeuralMapEvent):
            self.last_map = e
        elif (isinstance(e, Observation) and e.purpose == "target" and e.u is not None
              and e.frames):  # a recording without camera frames has none to draw beneath
            self.frames_png = e.frames

    def active(self, window: int = ACTIVE_WINDOW) -> dict:
        """The neurons that won at least once in the last ``window`` steps."""
        if not self.winners:
            return {"active_neurons": None, "active_neurons_steps": None, "active_set": []}
        last = max(self.winners)
        steps = [t for t in self.winners if t > last - window]
        won = sorted({self.winners[t] for t in steps})
        return {"active_neurons": len(won),
                "active_neurons_steps": {"from": min(steps), "to": last, "steps": len(steps)},
                "active_set": won}


def build_report(rec, out_dir: Path) -> dict:
    """Figures and statistics of a recording (blocks on reading it): the JSON of
    `softarm report`. Raises UsageError when it holds no completed learning step."""
    from softarm_cli.config import config_from_toml
    from softarm_cli.errors import SoftarmError, UsageError
    from softarm_cli.record.codec import decode_frame

    summaries, use = [], MapUse()
    # frames stay PNG bytes: only the one drawn beneath the map is decoded
    for e in rec.events(kinds=(StepSummary, NeuralMapEvent, Target, Observation),
                        encoded_frames=True):
        if isinstance(e, StepSummary):
            summaries.append(e)
        use.add(e)
    last_map = use.last_map
    table = step_table(summaries)
    if table["step"].size == 0:
        raise UsageError(f"{rec.path}: the recording has no completed learning step")
    title = f"({Path(rec.path).name})"
    paths = draw_figures(table, out_dir, title=title)
    if last_map is not None:
        try:
            cfg = config_from_toml(rec.config_toml)
            sizes = tuple((c.width_px, c.height_px) for c in (cfg.camera1, cfg.camera2))
        except SoftarmError:  # no or foreign config: the paper's camera size
            sizes = ((565, 350), (565, 350))
        active = use.active()
        frames = (None if use.frames_png is None
                  else [decode_frame(png) for png in use.frames_png])
        span = active["active_neurons_steps"]
        label = f"in steps {span['from']}-{span['to']}" if span else ""
        paths.append(draw_neural_map(last_map.w_px, last_map.edges, last_map.step, out_dir,
                                     sizes, title=title, frames=frames,
                                     active=np.asarray(active["active_set"], dtype=int),
                                     active_label=label))
    grasp = {}
    if has_orientation(table):
        paths.append(draw_fig11(table, out_dir, title=title))
        grasp = grasp_stats(table)
    active = use.active()
    return {"recording": str(rec.path), "truncated": rec.truncated, "windows": windows(table),
            "headline": headline(table), "lost_lights": lost_lights(table),
            "active_neurons": active["active_neurons"],
            "active_neurons_steps": active["active_neurons_steps"], **grasp,
            "figures": [str(p) for p in paths]}


def _pct(x: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(x, dtype=float), q)) if len(x) else float("nan")


def evaluation_stats(summaries: Sequence[StepSummary]) -> dict:
    """The JSON of `softarm evaluate`: coarse and final errors, fine moves, failures."""
    coarse = [s.coarse_error_px for s in summaries]
    final = [s.final_error_px for s in summaries]
    fine = [s.fine_moves for s in summaries]
    mm = [s.final_error_mm for s in summaries if s.final_error_mm is not None]
    table = step_table(summaries)
    return {
        "targets": len(summaries),
        "coarse_error_px": {"median": _pct(coarse, 50), "p90": _pct(coarse, 90),
                            "max": float(max(coarse)) if coarse else float("nan")},
        "final_error_px": {"median": _pct(final, 50),
                           "max": float(max(final)) if final else float("nan")},
        "fine_moves": {"mean": float(np.mean(fine)) if fine else float("nan"),
                       "p90": _pct(fine, 90), "max": int(max(fine)) if fine else 0},
        # the targets the coarse move alone brought within tolerance (no fine move)
        "coarse_only_fraction": (float(np.mean(np.asarray(fine) == 0)) if fine
                                 else float("nan")),
        "final_error_mm": {"median": _pct(mm, 50) if mm else None},
        "failures": int(sum(1 for s in summaries if s.capped)),
        "lost_lights": lost_lights(table),
        **({"orientation_error_px": _median_max(table["orientation_error_px"]),
            "orientation_error_deg": _median_max(table["orientation_error_deg"])}
           if table["step"].size and has_orientation(table) else {}),
    }


def _run_steps(rec) -> tuple[dict[str, np.ndarray], dict[int, tuple[float, ...]]]:
    """The step table of a recording and each step's target pressures (psi; the last
    target of the step, the one its summary belongs to). Blocks on reading."""
    summaries, targets = [], {}
    for e in rec.events(kinds=(StepSummary, Target)):
        if isinstance(e, Target):
            targets[e.step] = tuple(e.pressures_psi)
        else:
            summaries.append(e)
    return step_table(summaries), targets


def moves_stats(table: dict[str, np.ndarray], m: np.ndarray) -> dict:
    """Fine moves (mean, most) and median coarse and final errors over the steps ``m``."""
    return {"mean_fine_moves": float(table["fine_moves"][m].mean()),
            "max_fine_moves": int(table["fine_moves"][m].max()),
            "median_coarse_error_px": float(np.median(table["coarse_error_px"][m])),
            "median_final_error_px": float(np.median(table["final_error_px"][m]))}


def compare_runs(rec, base, out_dir: Path, steps: int = COMPARE_STEPS) -> dict:
    """``rec`` (a run resumed from ``base``, e.g. after a rest) beside ``base`` over the
    steps both recorded: the fine moves over the first ``steps`` shared steps from the
    resume point (rec's first step), whether both reached for the same targets, and
    compare-fine-moves.png. Blocks on reading both. Raises UsageError when the two
    share no step."""
    from softarm_cli.errors import UsageError

    table, targets = _run_steps(rec)
    btable, btargets = _run_steps(base)
    if table["step"].size == 0:
        raise UsageError(f"{rec.path}: the recording has no completed learning step")
    start = int(table["step"].min())
    shared = np.intersect1d(table["step"], btable["step"])
    shared = shared[shared >= start]
    if shared.size == 0:
        raise UsageError(f"--compare {base.path}: it shares no learning step with {rec.path} "
                         f"(steps {start}-{int(table['step'].max())}); compare a resumed run "
                         "with the run it was resumed from")
    first = shared[:steps]
    mine, theirs = np.isin(table["step"], first), np.isin(btable["step"], first)
    a, b = moves_stats(table, mine), moves_stats(btable, theirs)
    same = [t for t in shared
            if np.allclose(targets.get(int(t), ()), btargets.get(int(t), (np.nan,)), atol=1e-9)]
    result = {
        "recording": str(rec.path), "compare": str(base.path),
        "resume_step": start,
        "resumed_from": rec.run_info.get("resumed_from"),
        "rest_s": float(rec.run_info["rest_s"]) if "rest_s" in rec.run_info else None,
        "shared_steps": {"from": int(shared[0]), "to": int(shared[-1]),
                         "steps": int(shared.size)},
        "same_targets_fraction": len(same) / int(shared.size),
        "first_steps": {"from": int(first[0]), "to": int(first[-1]), "steps": int(first.size),
                        "run": a, "compare": b,
                        "mean_fine_moves_ratio": (a["mean_fine_moves"] / b["mean_fine_moves"]
                                                  if b["mean_fine_moves"] > 0 else None)},
    }
    result["figure"] = str(_draw_comparison(table, btable, shared, start, out_dir,
                                            Path(rec.path).name, Path(base.path).name, steps))
    return result


def _draw_comparison(table, btable, shared, start: int, out_dir: Path, name: str,
                     base_name: str, steps: int) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(9, 4))
    k = min(10, int(shared.size))
    for tab, label, colour in ((btable, base_name, "tab:blue"), (table, name, "tab:red")):
        m = np.isin(tab["step"], shared)
        x, y = tab["step"][m], tab["fine_moves"][m]
        ax.plot(x, y, ".", ms=3, color=colour, alpha=0.5, label=f"{label}: one step")
        if k > 1:
            ax.plot(x[k - 1:], np.convolve(y, np.ones(k) / k, mode="valid"), color=colour,
                    label=f"{label}: mean over {k} steps")
    ax.axvspan(start, min(start + steps, int(shared[-1]) + 1), color="tab:gray", alpha=0.15,
               label=f"first {steps} steps after the resume point")
    ax.set_xlabel("learning step t")
    ax.set_ylabel("fine moves to reach tolerance")
    _title(ax, "fine moves per step", f"{name} resumed from {base_name}")
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return _save(fig, out_dir / "compare-fine-moves.png")


# ----------------------------------------------------------------------------- grasp demo
def agreement(trials) -> dict | None:
    """The cameras' judgement against the ground truth's over the trials that have one
    (GraspTrial events): the confusion table, the fraction that agree, and both per
    mishap. None without any ground truth (a real rig)."""
    known = [t for t in trials if t.truth_success is not None]
    if not known:
        return None

    def table(ts) -> dict:
        cells = {"cameras ok, truth ok": 0, "cameras ok, truth failed": 0,
                 "cameras failed, truth ok": 0, "cameras failed, truth failed": 0}
        for t in ts:
            cells[f"cameras {'ok' if t.success else 'failed'}, "
                  f"truth {'ok' if t.truth_success else 'failed'}"] += 1
        agree = cells["cameras ok, truth ok"] + cells["cameras failed, truth failed"]
        return {"trials": len(ts), "agree": agree, "agreement": agree / len(ts), **cells}

    by = {}
    for m in dict.fromkeys(t.mishap or "none" for t in known):
        by[m] = table([t for t in known if (t.mishap or "none") == m])
    # the trials that closed the gripper: where the judgement had something to judge
    judged = [t for t in known if t.cause not in ("cylinder not found", "target unreachable",
                                                   "lights lost", "tolerance not met")]
    return {**table(known), "judged_grasps": table(judged) if judged else None,
            "by_mishap": by}


def is_demo(rec) -> bool:
    """Whether a recording is a `softarm grasp demo` one (it has GraspTrial events)."""
    from softarm_cli.record.events import GraspTrial

    return any(True for _ in rec.events(kinds=(GraspTrial,)))


def demo_report(rec) -> dict:
    """The success table of a `softarm grasp demo` recording (blocks on reading it): one
    row per trial, the success rate (as the cameras judged, ``judged_by``), the
    failures by cause, lift and slip (mm) of the trials that held the cylinder, the
    placements redrawn, and, where the workcell had a ground truth, the confusion table
    of the cameras' judgement against it (``agreement``)."""
    from softarm_cli.record.events import GraspTrial

    trials = list(rec.events(kinds=(GraspTrial,)))

    def num(x: float) -> float | None:  # JSON has no NaN: "not measured" is null
        return float(x) if np.isfinite(x) else None

    rows = [{"trial": t.step, "seed": t.seed, "success": t.success,
             "cause": t.cause or "-", "lift_mm": num(t.lift_mm), "slip_mm": num(t.slip_mm),
             "pads_touching": list(t.pads_touching), "moves": t.moves,
             "position_error_px": num(t.position_error_px),
             "orientation_error_px": num(t.orientation_error_px),
             "detection_error_mm": num(t.detection_error_mm), "judged_by": t.judged_by,
             "mishap": t.mishap or "-", "redraws": t.redraws,
             "truth_success": t.truth_success, "truth_cause": t.truth_cause or "-",
             "truth_lift_mm": num(t.truth_lift_mm)} for t in trials]
    k, n = sum(t.success for t in trials), len(trials)
    causes: dict[str, int] = {}
    for t in trials:
        if not t.success:
            causes[t.cause] = causes.get(t.cause, 0) + 1

    def stats(values) -> dict | None:
        v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
        return None if v.size == 0 else {"median": float(np.median(v)), "max": float(v.max())}

    held = [t for t in trials if t.success]
    redraws: dict[str, int] = {}
    for t in trials:
        for c, m in t.redrawn_by_cause.items():
            redraws[c] = redraws.get(c, 0) + m
    return {"recording": str(rec.path), "truncated": rec.truncated, "trials": n,
            "successes": k, "success_rate": k / n if n else None, "failures": causes,
            "judged_by": sorted({t.judged_by for t in trials}),
            "lift_mm": stats(t.lift_mm for t in held), "slip_mm": stats(t.slip_mm for t in held),
            "detection_error_mm": stats(t.detection_error_mm for t in trials),
            "redraws": sum(t.redraws for t in trials), "redraw_causes": redraws,
            "agreement": agreement(trials),
            "table": rows}

"""Figures and summary statistics from a recording (paper Figs. 7, 8, 9) and of an evaluation.

``step_table`` pulls the per-step outcome out of a recording's StepSummary events;
``windows`` summarises it over windows of 50 steps; ``draw_figures`` writes the
paper's three figures as PNG: final error per step (Fig. 7), fine moves per step
(Fig. 8) and the histogram of fine moves over the mature steps 485-1484 (Fig. 9).
``evaluation_stats`` turns evaluation summaries into the JSON of `softarm evaluate`.
Errors are image pixels (max-norm unless named euclid), distances mm.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from softarm_cli.record.events import StepSummary

WINDOW = 50
MATURE_FROM, MATURE_TO = 485, 1484  # the paper's Fig. 9 range, inclusive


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
    }


def windows(table: dict[str, np.ndarray], size: int = WINDOW) -> list[dict]:
    """Statistics over consecutive windows of ``size`` steps: [start, end] inclusive."""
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
            "end": start + size - 1,
            "steps": int(m.sum()),
            "mean_fine_moves": float(table["fine_moves"][m].mean()),
            "max_fine_moves": int(table["fine_moves"][m].max()),
            "median_final_error_px": float(np.median(table["final_error_px"][m])),
            "median_coarse_error_px": float(np.median(table["coarse_error_px"][m])),
        })
    return out


def headline(table: dict[str, np.ndarray]) -> dict:
    """The paper's comparison numbers, where the run is long enough to have them."""
    steps, fine, err = table["step"], table["fine_moves"], table["final_error_px"]
    out: dict = {"steps": int(steps.size)}
    late = steps > 250
    if late.any():
        out["after_250"] = {
            "steps": int(late.sum()),
            "mean_fine_moves": float(fine[late].mean()),
            "max_final_error_px": float(err[late].max()),
            "median_final_error_px": float(np.median(err[late])),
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
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise OutputError(output.os_error_line(exc, path, "a report figure")) from None
    finally:
        plt.close(fig)
    return path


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
    ax.set_title(f"Fig. 7: final error per step {title}")
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / "fig7-final-error.png"))

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(steps, table["fine_moves"], ".", ms=2)
    if steps.size >= WINDOW:
        k = np.ones(WINDOW) / WINDOW
        ax.plot(steps[WINDOW - 1:], np.convolve(table["fine_moves"], k, mode="valid"),
                color="tab:orange", label=f"mean over {WINDOW} steps")
        ax.legend(loc="upper right")
    ax.set_xlabel("learning step t")
    ax.set_ylabel("fine moves to reach tolerance")
    ax.set_title(f"Fig. 8: fine moves per step {title}")
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / "fig8-fine-moves.png"))

    mature = (steps >= MATURE_FROM) & (steps <= MATURE_TO)
    sel = table["fine_moves"][mature] if mature.any() else table["fine_moves"][steps > 250]
    label = (f"steps {MATURE_FROM}-{MATURE_TO}" if mature.any() else "steps > 250")
    fig, ax = plt.subplots(figsize=(6, 4))
    if sel.size:
        ax.hist(sel, bins=np.arange(0, sel.max() + 2) - 0.5, rwidth=0.8)
    ax.set_xlabel("fine moves")
    ax.set_ylabel("targets")
    ax.set_title(f"Fig. 9: histogram of fine moves, {label} {title}")
    ax.grid(alpha=0.3)
    paths.append(_save(fig, out_dir / "fig9-fine-move-histogram.png"))
    return paths


def draw_neural_map(w_px: np.ndarray, edges: np.ndarray, step: int, out_dir: Path,
                    image_size: tuple[tuple[int, int], tuple[int, int]] = ((565, 350), (565, 350)),
                    title: str = "") -> Path:
    """The neural map projected into both cameras (w_k's x1, y1 and x2, y2) with its
    competitive Hebbian edges, as the network stood at ``step``: neural-map.png."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    out_dir.mkdir(parents=True, exist_ok=True)
    w = np.asarray(w_px, dtype=float).reshape(-1, 4)
    e = np.asarray(edges, dtype=int).reshape(-1, 2)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for cam, ax in enumerate(axes):
        xy = w[:, 2 * cam:2 * cam + 2]
        if len(e):
            ax.add_collection(LineCollection(xy[e], colors="tab:gray", linewidths=0.6))
        ax.plot(xy[:, 0], xy[:, 1], "o", ms=3, color="tab:orange")
        width, height = image_size[cam]
        ax.set_xlim(0, width)
        ax.set_ylim(height, 0)  # image coordinates: y grows downwards
        ax.set_aspect("equal")
        ax.set_xlabel(f"x{cam + 1} [px]")
        ax.set_ylabel(f"y{cam + 1} [px]")
        ax.set_title(f"camera {cam + 1}")
    fig.suptitle(f"neural map at step {step}: {len(w)} neurons, {len(e)} edges {title}")
    return _save(fig, out_dir / "neural-map.png")


def build_report(rec, out_dir: Path) -> dict:
    """Figures and statistics of a recording (blocks on reading it): the JSON of
    `softarm report`. Raises UsageError when it holds no completed learning step."""
    from softarm_cli.config import config_from_toml
    from softarm_cli.errors import SoftarmError, UsageError
    from softarm_cli.record.events import NeuralMapEvent

    summaries, last_map = [], None
    for e in rec.events(kinds=(StepSummary, NeuralMapEvent)):
        if isinstance(e, StepSummary):
            summaries.append(e)
        else:
            last_map = e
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
        paths.append(draw_neural_map(last_map.w_px, last_map.edges, last_map.step, out_dir,
                                     sizes, title=title))
    return {"recording": str(rec.path), "truncated": rec.truncated, "windows": windows(table),
            "headline": headline(table), "figures": [str(p) for p in paths]}


def _pct(x: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(x, dtype=float), q)) if len(x) else float("nan")


def evaluation_stats(summaries: Sequence[StepSummary]) -> dict:
    """The JSON of `softarm evaluate`: coarse and final errors, fine moves, failures."""
    coarse = [s.coarse_error_px for s in summaries]
    final = [s.final_error_px for s in summaries]
    fine = [s.fine_moves for s in summaries]
    mm = [s.final_error_mm for s in summaries if s.final_error_mm is not None]
    return {
        "targets": len(summaries),
        "coarse_error_px": {"median": _pct(coarse, 50), "p90": _pct(coarse, 90),
                            "max": float(max(coarse)) if coarse else float("nan")},
        "final_error_px": {"median": _pct(final, 50),
                           "max": float(max(final)) if final else float("nan")},
        "fine_moves": {"mean": float(np.mean(fine)) if fine else float("nan"),
                       "p90": _pct(fine, 90), "max": int(max(fine)) if fine else 0},
        "final_error_mm": {"median": _pct(mm, 50) if mm else None},
        "failures": int(sum(1 for s in summaries if s.capped)),
    }

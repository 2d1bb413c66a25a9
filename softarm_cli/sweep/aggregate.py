"""A sweep's numbers over seeds, read back from its recordings alone: `softarm sweep report`.

The top-level ``softarm_cli/report.py`` measures one recording; this module aggregates
those measures over a sweep folder. Each trial's measures come from report.py's
per-run rules (``step_table``, ``headline``, ``windows``, ``lost_lights``,
``evaluation_stats``), so a sweep and ``softarm report`` never disagree about one
run; only the steps per second (learning steps over the wall time the steps took, s)
are defined here. ``sweep_report`` finds the recordings of a folder by their run
information (``sweep_variant``, ``sweep_seed``, ``sweep_stage``, written by the
trial), measures every trial and gives per variant the mean and the sample standard
deviation over its seeds of each measure (None where no trial has it, sd None for one
seed), and what each variant ran (``setup_of``: its kind and approach, from its
recordings' config); ``draw_fine_moves`` (``--plot``) and ``draw_coarse_errors``
(``--coarse-plot``, the coarse-error distribution per variant) are the figures and
``markdown_table`` the docs' tables (``--table controllers|learning|evaluate|pause``;
``controllers`` is the controller table of docs/controllers.md, training, evaluate and
pause in one row per variant). Errors are image pixels (max-norm), distances mm. Every
call blocks on reading but ``aggregate`` and ``markdown_table``, which are pure.
"""

from __future__ import annotations

import functools
import inspect
import math
from pathlib import Path

import numpy as np

from softarm_cli import report
from softarm_cli.errors import SoftarmError, UsageError
from softarm_cli.record.events import StepSummary

PAUSE_WINDOW = report.WINDOW  # the pause is judged over the 50 steps either side of it
# "Back within 1.5 times the pre-rest mean within 50 steps" (the sweep issue's target):
# the mean over the last RECOVERY_WINDOW of the PAUSE_WINDOW steps after the rest, and
# the first step after the rest from which a RECOVERY_WINDOW-step mean is within
# RECOVERY_FACTOR times the mean over the PAUSE_WINDOW steps before it.
RECOVERY_WINDOW = PAUSE_WINDOW // 2
RECOVERY_FACTOR = 1.5
SMOOTH = report.WINDOW  # the figure's running mean, steps
PAUSE_SMOOTH = 10  # the pause panel's running mean, steps

# The measures of one trial, in the order the report lists them.
MEASURES = (
    "steps", "steps_per_s",
    "mean_fine_moves_after_250", "max_fine_moves_485_1484",
    "median_final_error_px_after_250", "median_final_error_mm_after_250",
    "median_coarse_error_px_after_250",
    "coarse_only_fraction_after_250", "p90_coarse_error_px_after_250",
    "final_error_under_1px_from_step",
    "last_window_mean_fine_moves", "last_window_median_final_error_px",
    "last_window_median_coarse_error_px",
    "lost_targets_fraction", "lost_moves_fraction",
    "eval_targets", "eval_mean_fine_moves", "eval_coarse_only_fraction",
    "eval_median_final_error_px",
    "eval_median_coarse_error_px", "eval_final_error_mm_median", "eval_failures",
    "pause_before_mean_fine_moves", "pause_after_mean_fine_moves", "pause_ratio",
    "no_pause_after_mean_fine_moves", "pause_late_ratio", "pause_recovery_steps",
)


def _summaries(path: Path) -> tuple[list[StepSummary], dict]:
    from softarm_cli.record.reader import open_recording

    rec = open_recording(path)
    return list(rec.events(kinds=(StepSummary,))), rec.run_info


def _mean_fine(table: dict, lo: int, hi: int) -> float | None:
    """report.moves_stats' mean fine moves over steps lo .. hi - 1 (None: no such step)."""
    m = (table["step"] >= lo) & (table["step"] < hi)
    return report.moves_stats(table, m)["mean_fine_moves"] if m.any() else None


def _train_measures(summaries: list[StepSummary]) -> dict:
    table = report.step_table(summaries)
    head = report.headline(table)
    late = head.get("after_250", {})
    mature = head.get("mature_485_1484", {})
    last = report.windows(table)[-1] if table["step"].size else {}
    lost = report.lost_lights(table)
    wall = sum(s.wall_s for s in summaries)
    return {
        "steps": head["steps"],
        "steps_per_s": len(summaries) / wall if wall > 0 else None,
        "mean_fine_moves_after_250": late.get("mean_fine_moves"),
        "max_fine_moves_485_1484": mature.get("max_fine_moves"),
        "median_final_error_px_after_250": late.get("median_final_error_px"),
        "median_final_error_mm_after_250": late.get("median_final_error_mm"),
        "median_coarse_error_px_after_250": late.get("median_coarse_error_px"),
        "coarse_only_fraction_after_250": late.get("coarse_only_fraction"),
        "p90_coarse_error_px_after_250": late.get("p90_coarse_error_px"),
        "final_error_under_1px_from_step": head["final_error_under_1px_from_step"],
        "last_window_mean_fine_moves": last.get("mean_fine_moves"),
        "last_window_median_final_error_px": last.get("median_final_error_px"),
        "last_window_median_coarse_error_px": last.get("median_coarse_error_px"),
        "lost_targets_fraction": lost["targets_lost_fraction"]["total"] if lost else None,
        "lost_moves_fraction": lost["moves_lost_fraction"] if lost else None,
    }


def _evaluate_measures(summaries: list[StepSummary], warm_up: int) -> dict:
    measured = sorted(summaries, key=lambda s: s.step)[warm_up:]
    stats = report.evaluation_stats(measured)
    return {"eval_targets": stats["targets"],
            "eval_mean_fine_moves": stats["fine_moves"]["mean"],
            "eval_coarse_only_fraction": stats["coarse_only_fraction"],
            "eval_median_final_error_px": stats["final_error_px"]["median"],
            "eval_median_coarse_error_px": stats["coarse_error_px"]["median"],
            "eval_final_error_mm_median": stats["final_error_mm"]["median"],
            "eval_failures": stats["failures"]}


def _pause_measures(train: list[StepSummary], paused: list[StepSummary], at: int) -> dict:
    """The mean fine moves over the 50 steps before the pause (the original run), over
    the 50 after it (the paused run), their ratio, and the original run's same 50 steps;
    how it comes back: ``pause_late_ratio``, the mean over steps at+25 .. at+49 over the
    mean before, and ``pause_recovery_steps``, the steps from the rest to the first
    25-step window whose mean is within 1.5 times the mean before (0: the first already is;
    None: not within the paused run's steps)."""
    table, ptable = report.step_table(train), report.step_table(paused)
    b = _mean_fine(table, at - PAUSE_WINDOW, at)
    a = _mean_fine(ptable, at, at + PAUSE_WINDOW)
    late = _mean_fine(ptable, at + PAUSE_WINDOW - RECOVERY_WINDOW, at + PAUSE_WINDOW)
    return {"pause_before_mean_fine_moves": b, "pause_after_mean_fine_moves": a,
            "pause_ratio": a / b if a is not None and b else None,
            "no_pause_after_mean_fine_moves": _mean_fine(table, at, at + PAUSE_WINDOW),
            "pause_late_ratio": late / b if late is not None and b else None,
            "pause_recovery_steps": _recovery_steps(ptable, at, b)}


def _recovery_steps(ptable: dict, at: int, before: float | None) -> int | None:
    fine = ptable["fine_moves"][ptable["step"] >= at].astype(float)
    if before is None or fine.size < RECOVERY_WINDOW:
        return None
    means = np.convolve(fine, np.ones(RECOVERY_WINDOW) / RECOVERY_WINDOW, mode="valid")
    back = np.flatnonzero(means <= RECOVERY_FACTOR * before + 1e-12)
    return int(back[0]) if back.size else None


def trial_measures(recordings: dict[str, Path], session=None) -> dict:
    """The measures (MEASURES) of one trial from its recordings, stage -> path ("train",
    and "evaluate", "pause" where run). Keys a trial does not have are None."""
    out = dict.fromkeys(MEASURES)
    train, _ = _summaries(recordings["train"])
    out.update(_train_measures(train))
    if "evaluate" in recordings:
        ev, info = _summaries(recordings["evaluate"])
        out.update(_evaluate_measures(ev, int(info.get("warm_up", "0"))))
    if "pause" in recordings:
        paused, info = _summaries(recordings["pause"])
        out.update(_pause_measures(train, paused, int(info["resumed_at_step"])))
    return out


def setup_of(config_toml: str) -> dict:
    """What a trial ran, from its training recording's config (TOML text): the
    controller ``kind`` and ``approach_below_psi``, how far below its pressures every
    move comes up from (psi; 0: the paper's direct moves). None each for a config this
    version does not read."""
    from softarm_cli.config import config_from_toml

    try:
        cfg = config_from_toml(config_toml)
    except SoftarmError:
        return {"kind": None, "approach_below_psi": None}
    # a recording made when the approach was neural-map+'s own setting reads it into
    # [approach] (config.migrate), so its value is the one it ran with
    return {"kind": cfg.controller.kind, "approach_below_psi": float(cfg.approach.below_psi)}


def trial_setup(path: Path) -> dict:
    """``setup_of`` the recording at ``path`` (blocks on reading its header)."""
    from softarm_cli.record.reader import open_recording

    return setup_of(open_recording(path).config_toml)


def _mean_sd(values: list) -> dict:
    got = [float(v) for v in values if v is not None and not
           (isinstance(v, float) and math.isnan(v))]
    if not got:
        return {"mean": None, "sd": None, "n": 0}
    return {"mean": float(np.mean(got)),
            "sd": float(np.std(got, ddof=1)) if len(got) > 1 else None, "n": len(got)}


def find_trials(folder: Path) -> tuple[dict, list[str]]:
    """{(variant, seed): {stage: path}} of the sweep recordings in ``folder`` (not in
    .incomplete/), and one warning line per .mcap that is not one or does not read."""
    from softarm_cli.record.reader import open_recording

    trials: dict = {}
    warnings = []
    for path in sorted(folder.glob("*.mcap")):
        try:
            info = open_recording(path).run_info
        except (SoftarmError, OSError) as exc:  # named and skipped: the others are reported
            warnings.append(f"skipped {path}: {exc}")
            continue
        if "sweep_variant" not in info:
            warnings.append(f"skipped {path}: not a sweep trial's recording")
            continue
        key = (info["sweep_variant"], int(info["sweep_seed"]))
        trials.setdefault(key, {})[info.get("sweep_stage", "train")] = path
    return trials, warnings


def sweep_report(folder: Path) -> dict:
    """Per variant the mean ± sd over seeds of every measure, and every trial's measures
    (the JSON of `softarm sweep report`). UsageError when the folder has no trial."""
    if folder.is_file():
        raise UsageError(f"{folder} is a file, not a sweep folder (`softarm sweep report DIR` "
                         f"takes the folder of a sweep's recordings; `softarm report {folder}` "
                         "reports one recording)")
    if not folder.is_dir():
        raise UsageError(f"{folder}: no such sweep folder")
    found, warnings = find_trials(folder)
    trials = []
    for (variant, seed), stages in sorted(found.items()):
        if "train" not in stages:
            warnings.append(f"skipped {variant} seed {seed}: no train recording")
            continue
        try:
            measures = trial_measures(stages)
        except (SoftarmError, OSError) as exc:
            warnings.append(f"skipped {variant} seed {seed}: {exc}")
            continue
        trials.append({"variant": variant, "seed": seed,
                       "recordings": {k: str(v) for k, v in stages.items()},
                       "setup": trial_setup(stages["train"]), "measures": measures})
    if not trials:
        raise UsageError(f"{folder}: holds no recording of a sweep trial (softarm sweep "
                         "SPEC --out DIR writes them)")
    return aggregate(folder, trials, warnings)


def aggregate(folder: Path, trials: list[dict], warnings: list[str]) -> dict:
    """``sweep_report``'s result from the trials' measures ({"variant", "seed",
    "recordings", "measures"} each, and "setup", ``setup_of``, where known): per variant
    the mean ± sd over its seeds, and its setup ("mixed" where its seeds' differ). Pure."""
    variants: dict = {}
    for t in trials:  # in name order; first seen first
        variants.setdefault(t["variant"], []).append(t)
    return {"folder": str(folder), "warnings": warnings, "trials": trials,
            "variants": {name: {"seeds": [t["seed"] for t in ts],
                                "setup": _shared_setup(ts),
                                "measures": {m: _mean_sd([t["measures"][m] for t in ts])
                                             for m in MEASURES}}
                         for name, ts in variants.items()}}


def _shared_setup(trials: list[dict]) -> dict:
    out = {}
    for key in ("kind", "approach_below_psi"):
        seen = {t.get("setup", {}).get(key) for t in trials}
        out[key] = seen.pop() if len(seen) == 1 else "mixed"
    return out


def _read_table(path: Path) -> tuple[dict, dict]:
    """(report.step_table of the recording's steps, its run information)."""
    summaries, info = _summaries(path)
    return report.step_table(summaries), info


def fine_moves_by_step(paths: list[Path], read=_read_table) -> tuple[np.ndarray, np.ndarray]:
    """(steps all runs share, fine moves per step with one row per run). ``read``: how a
    recording becomes its step table (the figure reads each once for both panels)."""
    tables = [read(p)[0] for p in paths]
    shared = tables[0]["step"]
    for t in tables[1:]:
        shared = np.intersect1d(shared, t["step"])
    rows = [t["fine_moves"][np.isin(t["step"], shared)] for t in tables]
    return shared, np.array(rows, dtype=float)


def _pause_rows(trials: list[dict], read=_read_table
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """For the trials with a pause stage (all resumed at the same step ``at``): the steps
    from at - PAUSE_WINDOW to the last paused step all share, the fine moves with the rest
    (the training run before ``at``, the paused run from it) and without it (the
    training run), one row per trial, and ``at``. None: no trial with a pause."""
    runs = [(read(Path(t["recordings"]["train"]))[0], *read(Path(t["recordings"]["pause"])))
            for t in trials if "pause" in t["recordings"]]
    at = {int(info["resumed_at_step"]) for _, _, info in runs}
    if len(at) != 1:
        return None  # no pause, or trials paused at different steps: no shared x axis
    at = at.pop()
    rested, straight, shared = [], [], None
    for train, after, _ in runs:
        before, later = train["step"] < at, after["step"] >= at
        steps = np.concatenate([train["step"][before], after["step"][later]])
        fine = np.concatenate([train["fine_moves"][before], after["fine_moves"][later]])
        keep = steps >= at - PAUSE_WINDOW
        rested.append(dict(zip(steps[keep], fine[keep])))
        straight.append(dict(zip(train["step"], train["fine_moves"])))
        shared = steps[keep] if shared is None else np.intersect1d(shared, steps[keep])
    shared = np.array([k for k in shared if all(k in row for row in straight)], dtype=int)
    return (shared, np.array([[r[k] for k in shared] for r in rested], dtype=float),
            np.array([[r[k] for k in shared] for r in straight], dtype=float), at)


def _band(ax, x: np.ndarray, rows: np.ndarray, k: int, **style) -> float:
    """A running mean over ``k`` steps, mean over the rows with a ± sd band (not below
    0: fine moves). Returns the line's mean."""
    smooth = np.array([np.convolve(r, np.ones(k) / k, mode="valid") for r in rows])
    mean = smooth.mean(axis=0)
    line, = ax.plot(x[k - 1:], mean, **style)
    if len(rows) > 1:
        sd = smooth.std(axis=0, ddof=1)
        ax.fill_between(x[k - 1:], np.maximum(mean - sd, 0.0), mean + sd,
                        color=line.get_color(), alpha=0.15)
    return float(mean.mean())


def _scale(ax, levels: list[float]) -> None:
    """Variants far apart (one makes 25 fine moves a target, another 1): a symmetric log
    axis, linear below 2 fine moves, so the low lines stay apart."""
    if levels and max(levels) > 5.0 * max(min(levels), 0.5):
        ax.set_yscale("symlog", linthresh=2.0)
        ax.set_ylim(bottom=0.0)
        # symlog's own ticks are 0, 1 and 10: too few to read a line at 2-5 by
        top = ax.get_ylim()[1]
        ticks = [t for t in (0, 0.5, 1, 1.5, 2, 3, 5, 10, 20, 30, 50) if t <= top]
        ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()


def fine_move_panels(result: dict) -> dict[str, list[str]]:
    """How the fine-moves figure groups the variants: {panel title: variant names, in
    the result's order}. One panel for all, unless there are more than ten variants of
    more than one controller kind (a controller table): then one panel per kind, in the
    controller table's row order (:func:`ordered_variants`), so that a panel holds a
    kind's rows with and without the approach (solid: from below; dashed: direct)."""
    names = list(dict.fromkeys(t["variant"] for t in result["trials"]))
    kinds = {n: result["variants"].get(n, {}).get("setup", {}).get("kind") for n in names}
    if len(names) <= 10 or len(set(kinds.values())) < 2 or None in kinds.values():
        return {"": names}
    panels: dict[str, list[str]] = {}
    for n in (v for v in ordered_variants(result, "controllers") if v in kinds):
        panels.setdefault(str(kinds[n]), []).append(n)
    return panels


def _from_below(setup: dict) -> bool:
    """Whether a variant's setup (``setup_of``) comes up from below on every move."""
    psi = setup.get("approach_below_psi")
    return isinstance(psi, (int, float)) and psi > 0


def draw_fine_moves(result: dict, path: Path, read=_read_table) -> Path:
    """Fine moves per step, a running mean over SMOOTH steps: one line per variant (the
    mean over its seeds) with a band of ± one sd over seeds. Where trials made the pause,
    a second panel: the steps around it, after the rest (solid) and without it (dashed,
    the training run), a running mean over PAUSE_SMOOTH steps. A controller table
    (:func:`fine_move_panels`) gets a row of these two panels per kind, with the axes
    shared. Writes the PNG (blocks)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from softarm_cli import output

    output.prepare_folder(path, "the sweep figure")
    read = functools.lru_cache(maxsize=None)(read)  # each recording once
    by_variant: dict = {}
    for t in result["trials"]:
        by_variant.setdefault(t["variant"], []).append(t)
    pauses = {name: rows for name, ts in by_variant.items()
              if (rows := _pause_rows(ts, read)) is not None and rows[0].size}
    panels = fine_move_panels(result)
    per_kind = len(panels) > 1
    cols = 2 if pauses else 1
    if per_kind:
        fig, axes = plt.subplots(len(panels), cols, squeeze=False, sharex="col",
                                 sharey="col", figsize=(7.0 * cols, 2.9 * len(panels)))
    else:
        fig, axes = plt.subplots(2 if pauses else 1, 1, squeeze=False,
                                 figsize=(9, 8.5 if pauses else 4.5))
    levels, pause_levels = [], []
    for row, (title, names) in enumerate(panels.items()):
        ax = axes[row, 0]
        colours = {}
        for name in names:
            ts = by_variant[name]
            steps, rows = fine_moves_by_step([Path(t["recordings"]["train"]) for t in ts], read)
            if not steps.size:
                continue
            k = max(1, min(SMOOTH, steps.size // 4))
            n = len(ts)
            setup = result["variants"].get(name, {}).get("setup", {})
            style = ({"linestyle": "-" if _from_below(setup) else "--"}
                     if per_kind else {})
            levels.append(_band(ax, steps, rows, k, **style,
                                label=f"{name} ({n} seed{'s' if n > 1 else ''})"))
            colours[name] = ax.get_lines()[-1].get_color()
        ax.set_ylabel(f"fine moves (running mean, up to {SMOOTH} steps)"
                      if not per_kind else "fine moves")
        ax.set_xlim(left=0)
        ax.legend(loc="upper right", fontsize=7 if per_kind else 8)
        ax.grid(alpha=0.3)
        if per_kind:
            ax.set_title(f"{title}: fine moves per step (solid: from below)", fontsize=9)
        else:
            ax.set_title("fine moves per step, mean ± sd over seeds "
                         f"({Path(result['folder']).name})")
        here = {n: pauses[n] for n in names if n in pauses}
        if not here:
            if pauses and per_kind:
                axes[row, 1].set_visible(False)
            continue
        ax = axes[row, 1] if per_kind else axes[1, 0]
        for name, (steps, rested, straight, at) in here.items():
            k = max(1, min(PAUSE_SMOOTH, steps.size // 4))
            c = colours.get(name)
            pause_levels.append(_band(ax, steps, rested, k, color=c,
                                      label=f"{name}, after the rest"))
            _band(ax, steps, straight, k, color=c, linestyle=":" if per_kind else "--",
                  label=f"{name}, no rest")
        ax.axvline(at, color="k", linewidth=0.8)
        ax.set_ylabel(f"fine moves (running mean, {PAUSE_SMOOTH} steps)"
                      if not per_kind else "fine moves")
        ax.set_title(f"{title}: around the pause at step {at} (dotted: no rest)"
                     if per_kind else "around the pause, mean ± sd over seeds",
                     fontsize=9 if per_kind else None)
        ax.legend(loc="upper right", fontsize=6 if per_kind else 7, ncol=1 if per_kind else 2)
        ax.grid(alpha=0.3)
    # the axes are shared down each column, so one scale each
    _scale(axes[0, 0], levels)
    if pauses:
        _scale(axes[0, 1] if per_kind else axes[1, 0], pause_levels)
    axes[-1 if per_kind else 0, 0].set_xlabel("learning step t")
    if pauses:
        at = next(iter(pauses.values()))[3]
        (axes[-1, 1] if per_kind else axes[1, 0]).set_xlabel(
            f"learning step t (the rest is at step {at})")
    if per_kind:
        fig.suptitle(f"fine moves per step, mean ± sd over seeds ({Path(result['folder']).name})",
                     fontsize=10)
    fig.tight_layout()
    return report.save_figure(fig, path)


# ------------------------------------------------------------- coarse-error distribution
COARSE_GOAL_PX = 1.5  # issue 21 item 5: a median coarse error over t > 250 of at most this
LATE_FROM = 250  # report.headline's "after_250": the steps t > 250


def coarse_errors(result: dict, read=_read_table) -> dict:
    """The coarse errors (px, max-norm) of every variant's training steps t > 250,
    pooled over its seeds, in the controller table's row order. When some trial has no
    step after 250 (a short sweep), every trial's last WINDOW steps instead, so that all
    variants are seen over the same part of their runs. Returns {"steps": which steps
    ("steps t > 250" or "each run's last 50 steps"), "variants": {name: {"coarse_px", "fine_moves"
    (the same steps'), "seeds"}}, "tolerance_px": the median tolerance of those steps
    over all trials}. ``read``: a recording's (step table, run info). Blocks on reading."""
    tables = {id(t): read(Path(t["recordings"]["train"]))[0] for t in result["trials"]}
    late = all((tab["step"] > LATE_FROM).any() for tab in tables.values())

    def pick(tab: dict) -> np.ndarray:
        if late:
            return tab["step"] > LATE_FROM
        m = np.zeros(tab["step"].size, dtype=bool)
        m[-report.WINDOW:] = True
        return m

    out, tolerance = {}, []
    for name in ordered_variants(result, "controllers"):
        ts = [t for t in result["trials"] if t["variant"] == name]
        coarse, fine = [], []
        for t in ts:
            tab = tables[id(t)]
            m = pick(tab)
            coarse.append(tab["coarse_error_px"][m])
            fine.append(tab["fine_moves"][m])
            tolerance.append(tab["tolerance_px"][m])
        out[name] = {"coarse_px": np.concatenate(coarse), "fine_moves": np.concatenate(fine),
                     "seeds": len(ts)}
    tol = np.concatenate(tolerance) if tolerance else np.array([])
    return {"steps": (f"steps t > {LATE_FROM}" if late
                      else f"each run's last {report.WINDOW} steps"),
            "variants": out, "tolerance_px": float(np.median(tol)) if tol.size else None}


def draw_coarse_errors(result: dict, path: Path, read=_read_table) -> Path:
    """The coarse-error distribution per variant (``coarse_errors``), one horizontal box
    per variant in the controller table's order: the box from the 25th to the 75th
    percentile, the median, whiskers from the 5th to the 95th; a log px axis with the
    tolerance of those steps (the paper's floor, 1.51 px, for t > 250) and issue 21's
    goal of a median coarse error of 1.5 px marked; beside each box its median and the
    targets the coarse move alone reached. Writes the PNG (blocks)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.transforms

    from softarm_cli import output

    output.prepare_folder(path, "the sweep figure")
    dist = coarse_errors(result, read)
    names = [n for n, v in dist["variants"].items() if v["coarse_px"].size]
    if not names:
        raise UsageError(f"{result['folder']}: no training step to draw the coarse errors of")
    fig, ax = plt.subplots(figsize=(9, 1.7 + 0.42 * len(names)))
    data = [np.maximum(dist["variants"][n]["coarse_px"], 1e-3) for n in names]  # log axis
    y = np.arange(len(names))[::-1]  # the table's first row at the top
    setups = [result["variants"][n].get("setup", {}) for n in names]
    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colour = {k: palette[i % len(palette)]
              for i, k in enumerate(dict.fromkeys(s.get("kind") for s in setups))}
    # matplotlib 3.10 named it orientation; pyproject allows 3.8, which has vert only
    flat = ({"orientation": "horizontal"} if "orientation" in
            inspect.signature(ax.boxplot).parameters else {"vert": False})
    boxes = ax.boxplot(data, positions=y, whis=(5, 95), showfliers=False, widths=0.6,
                       patch_artist=True, medianprops={"color": "k"}, **flat)
    for box, setup in zip(boxes["boxes"], setups):
        box.set(facecolor=colour[setup.get("kind")], alpha=0.55,
                hatch="//" if _from_below(setup) else None)
    ax.set_xscale("log")
    hi = max(float(np.percentile(d, 95)) for d in data)
    lo = min(float(np.percentile(d, 5)) for d in data)
    ax.set_xlim(min(1.0, lo / 1.5), max(10.0, hi * 1.5))  # the goal and floor always in
    left, right = ax.get_xlim()
    ticks = [t for t in (m * 10.0 ** e for e in range(-3, 5) for m in (1, 2, 5))
             if left <= t <= right]
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks])
    # each variant's numbers right of the panel, where no box can reach them
    beside = matplotlib.transforms.blended_transform_factory(ax.transAxes, ax.transData)
    for yi, n, d in zip(y, names, data):
        alone = float(np.mean(dist["variants"][n]["fine_moves"] == 0))
        ax.text(1.01, yi, f"median {np.median(d):.2f} px\n{100 * alone:.0f} % coarse alone",
                va="center", fontsize=7.5, transform=beside)
    # the two lines are told apart in the title, not in a legend that would cover boxes
    tol = dist["tolerance_px"]
    if tol is not None:  # wide and pale: the goal's dashes stay seen on it
        ax.axvline(tol, color="tab:red", linewidth=3, alpha=0.45)
    ax.axvline(COARSE_GOAL_PX, color="tab:green", linestyle="--", linewidth=1.2)
    ax.set_yticks(y)
    ax.set_yticklabels([f"{n} ({dist['variants'][n]['seeds']})" for n in names], fontsize=8)
    ax.set_xlabel(f"coarse error [px, max-norm], {dist['steps']}, pooled over seeds (log)")
    lines = ("" if tol is None else f"pale red: the tolerance of these steps, {tol:.2f} px "
             "(median); ") + f"green dashes: the goal, a median of {COARSE_GOAL_PX} px"
    ax.set_title("coarse-error distribution per variant: box 25-75 %, whiskers 5-95 %, "
                 f"hatched: approach from below\n{lines}\n({Path(result['folder']).name}; "
                 "in brackets: seeds)", fontsize=9)
    ax.grid(alpha=0.3, axis="x", which="major")
    fig.tight_layout()
    return report.save_figure(fig, path)


# ----------------------------------------------------------------------------- tables
# `softarm sweep report DIR --table NAME`: the docs' Markdown tables. Per table, its
# columns: (header, measure, format, scale). Every cell is the mean ± sd over the
# variant's seeds (the sample sd; no sd for one seed); "-" where no seed has it.
TABLES = {
    "learning": (
        ("fine moves, t > 250", "mean_fine_moves_after_250", "{:.2f}", 1),
        ("most, 485-1484", "max_fine_moves_485_1484", "{:.1f}", 1),
        ("coarse error px, t > 250", "median_coarse_error_px_after_250", "{:.2f}", 1),
        ("final error px", "median_final_error_px_after_250", "{:.3f}", 1),
        ("final error mm", "median_final_error_mm_after_250", "{:.2f}", 1),
        ("fine moves, last 50", "last_window_mean_fine_moves", "{:.2f}", 1),
        ("lost targets %", "lost_targets_fraction", "{:.2f}", 100),
        ("steps/s", "steps_per_s", "{:.1f}", 1),
    ),
    "evaluate": (
        ("evaluate: fine moves", "eval_mean_fine_moves", "{:.2f}", 1),
        ("evaluate: coarse px", "eval_median_coarse_error_px", "{:.2f}", 1),
        ("evaluate: final px", "eval_median_final_error_px", "{:.3f}", 1),
    ),
    "pause": (
        ("fine moves 950-999", "pause_before_mean_fine_moves", "{:.2f}", 1),
        ("1000-1049 after the rest", "pause_after_mean_fine_moves", "{:.2f}", 1),
        ("ratio", "pause_ratio", "{:.2f}", 1),
        ("ratio, 1025-1049", "pause_late_ratio", "{:.2f}", 1),
        ("steps to within 1.5 x", "pause_recovery_steps", "{:.1f}", 1),
        ("1000-1049 without the rest", "no_pause_after_mean_fine_moves", "{:.2f}", 1),
    ),
    # the controller table (issue 21): training, evaluate and pause in one row per
    # variant, after the "approach" column (markdown_table); docs/controllers.md
    "controllers": (
        ("fine moves, t > 250", "mean_fine_moves_after_250", "{:.2f}", 1),
        ("coarse alone %, t > 250", "coarse_only_fraction_after_250", "{:.0f}", 100),
        ("coarse px, t > 250", "median_coarse_error_px_after_250", "{:.2f}", 1),
        ("final px, t > 250", "median_final_error_px_after_250", "{:.2f}", 1),
        ("final < 1 px from step", "final_error_under_1px_from_step", "{:.0f}", 1),
        ("evaluate: fine moves", "eval_mean_fine_moves", "{:.2f}", 1),
        ("evaluate: coarse px", "eval_median_coarse_error_px", "{:.2f}", 1),
        ("evaluate: final px", "eval_median_final_error_px", "{:.2f}", 1),
        ("pause: ratio", "pause_ratio", "{:.2f}", 1),
        ("pause: steps to within 1.5 x", "pause_recovery_steps", "{:.1f}", 1),
    ),
}
WHAT = {"learning": "training (session.steps)", "evaluate": "an evaluate stage "
        "(session.evaluate_targets)", "pause": "a pause stage (session.pause_at_step)",
        "controllers": "any of the controller table's measures"}
# The controller table's rows: kinds in this order (then any other, by name).
KIND_ORDER = ("neural-map", "neural-map+", "broyden", "table", "mlp")


def _cell(m: dict, fmt: str, scale: float, seeds: int = 0) -> str:
    """mean ± sd; "(n of N)" after it when fewer than the row's ``seeds`` had the
    measure (e.g. a seed whose final error never stayed under 1 px), so a mean over
    the seeds that got there is not read as one over all."""
    if m["mean"] is None:
        return "-"
    text = fmt.format(m["mean"] * scale)
    if m["sd"] is not None and m["n"] > 1:
        text += " ± " + fmt.format(m["sd"] * scale)
    if m["n"] < seeds:
        text += f" ({m['n']} of {seeds})"
    return text


def _row_order(name: str) -> tuple:
    """The paper's map first, then the variants named after it, then the rest; by name."""
    return (0 if name == "neural-map" else 1 if name.startswith("neural-map") else 2, name)


def _kind_order(name: str, setup: dict) -> tuple:
    """The controller table's order: by kind (KIND_ORDER); in a kind the variant named
    after it first, then by name, a variant ``X-approach`` beside its ``X`` (direct
    moves before the approach from below); variants of unknown kind last, in
    ``_row_order``."""
    kind, psi = setup.get("kind"), setup.get("approach_below_psi")
    if kind not in KIND_ORDER:
        return (len(KIND_ORDER), str(kind)) + _row_order(name)
    # X-approach sorts beside X; X-no-approach is an ablation's own name
    base = name if name.endswith("-no-approach") else name.removesuffix("-approach")
    return (KIND_ORDER.index(kind), "", base != kind, base,
            psi != 0 if isinstance(psi, (int, float)) else True, name)


def _approach_cell(psi) -> str:
    if psi is None:
        return "?"
    if psi == "mixed":
        return "mixed"  # its seeds ran different approaches: a wrong spec, shown as such
    return "direct" if psi == 0 else f"{psi:g} psi below"


def _headers(result: dict, which: str) -> list[str]:
    """The table's column headers; the learning table's "most" names the steps it had
    (485-1099 for 1100-step trials: report.headline's Fig. 9 range, cut at the last step)."""
    heads = [c[0] for c in TABLES[which]]
    if which == "learning":
        last = max((t["measures"]["steps"] or 0) for t in result["trials"]) - 1
        if report.MATURE_FROM <= last < report.MATURE_TO:
            heads[1] = f"most, {report.MATURE_FROM}-{last}"
    return heads


def ordered_variants(result: dict, which: str = "learning") -> list[str]:
    """The variants in a table's row order: the controller table's by kind
    (``_kind_order``), the others the paper's map first (``_row_order``)."""
    variants = result["variants"]
    if which == "controllers":
        return sorted(variants, key=lambda n: _kind_order(n, variants[n].get("setup", {})))
    return sorted(variants, key=_row_order)


def markdown_table(result: dict, which: str) -> str:
    """``sweep_report``'s result as one Markdown table (TABLES[which]): a row per variant
    that has any of its measures, the paper's map first, columns "variant", "seeds" (the
    most seeds any cell has; a cell with fewer says "(n of N)") and the table's; the
    controller table has an "approach" column (from the recordings' configs) after the
    variant and its rows in ``_kind_order``. UsageError when no variant has any (e.g.
    ``evaluate`` for a sweep without an evaluate stage). Pure text work."""
    if which not in TABLES:
        raise UsageError(f"--table {which!r}: allowed {', '.join(TABLES)}")
    columns = TABLES[which]
    approach = which == "controllers"
    lines = ["| variant | " + ("approach | " if approach else "") + "seeds | "
             + " | ".join(_headers(result, which)) + " |",
             "|---" * (len(columns) + 2 + approach) + "|"]
    for name in ordered_variants(result, which):
        variant = result["variants"][name]
        measures = variant["measures"]
        seeds = max(measures[key]["n"] for _, key, _, _ in columns)
        cells = [_cell(measures[key], fmt, scale, seeds) for _, key, fmt, scale in columns]
        if all(c == "-" for c in cells):
            continue  # e.g. a variant without the pause stage, in the pause table
        how = (_approach_cell(variant.get("setup", {}).get("approach_below_psi")) + " | "
               if approach else "")
        lines.append(f"| {name} | {how}{seeds} | " + " | ".join(cells) + " |")
    if len(lines) == 2:
        raise UsageError(f"{result['folder']}: no trial has {WHAT[which]}; nothing for "
                         f"--table {which}")
    return "\n".join(lines)

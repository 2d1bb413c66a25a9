"""Terminal presentation: progress bars and summary tables (rich). No experiment logic."""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from softarm_cli.record.events import StepSummary

console = Console(stderr=True)


class StepProgress:
    """A progress bar over learning steps showing tolerance, last error, fine moves and steps/s."""

    def __init__(self, total: int, first: int = 0, label: str = "train") -> None:
        self._progress = Progress(
            TextColumn(f"[bold]{label}[/]"), BarColumn(), MofNCompleteColumn(),
            TextColumn("tol {task.fields[tol]:>6.2f} px  err {task.fields[err]:>6.2f} px  "
                       "fine {task.fields[fine]:>2}  {task.fields[rate]:>5.1f} steps/s"),
            TimeElapsedColumn(), console=console, transient=False)
        self._task = self._progress.add_task(label, total=total, completed=first, tol=0.0,
                                             err=0.0, fine=0, rate=0.0)
        self._t0 = time.perf_counter()
        self._n = 0

    def __enter__(self) -> "StepProgress":
        self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._progress.__exit__(*exc)

    def update(self, s: StepSummary) -> None:
        self._n += 1
        rate = self._n / max(time.perf_counter() - self._t0, 1e-9)
        self._progress.update(self._task, advance=1, tol=s.tolerance_px, err=s.final_error_px,
                              fine=s.fine_moves, rate=rate)


def windows_table(rows: list[dict], title: str) -> Table:
    """Per-window statistics; a grasp run's windows add the orientation's (px, deg)."""
    table = Table(title=title)
    grasp = bool(rows) and "median_orientation_error_px" in rows[0]
    cols = ["steps", "mean fine", "max fine", "median final px", "median coarse px",
            "lost targets", "lost moves"]
    if grasp:
        cols += ["median orient px", "median roll deg"]
    for col in cols:
        table.add_column(col, justify="right", no_wrap=col == "steps")

    def num(v) -> str:
        return "-" if v is None else f"{v:.2f}"

    for w in rows:
        extra = ([num(w["median_orientation_error_px"]), num(w["median_orientation_error_deg"])]
                 if grasp else [])
        table.add_row(f"{w['start']}-{w['end']}", f"{w['mean_fine_moves']:.2f}",
                      str(w["max_fine_moves"]), f"{w['median_final_error_px']:.2f}",
                      f"{w['median_coarse_error_px']:.2f}",
                      *("-" if w.get(k) is None else str(w[k])
                        for k in ("lost_targets", "lost_moves")), *extra)
    return table


def dict_table(data: dict, title: str) -> Table:
    table = Table(title=title, show_header=False)
    table.add_column("key")
    table.add_column("value", justify="right")

    def walk(prefix: str, d: dict) -> None:
        for k, v in d.items():
            if isinstance(v, dict):
                walk(f"{prefix}{k}.", v)
            else:
                table.add_row(f"{prefix}{k}", f"{v:.3f}" if isinstance(v, float) else str(v))

    walk("", data)
    return table


def _num(v, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


class TrialProgress:
    """A progress bar over a sweep's trials, shown from ``start`` (when it is known how
    many will run); each trial's outcome is printed (``say``) as it ends."""

    def __init__(self, say) -> None:
        self._say = say
        self._progress = Progress(TextColumn("[bold]sweep[/]"), BarColumn(),
                                  MofNCompleteColumn(), TimeElapsedColumn(), console=console)
        self._task = None

    def __enter__(self) -> "TrialProgress":
        return self

    def __exit__(self, *exc) -> None:
        if self._task is not None:
            self._progress.__exit__(*exc)

    def start(self, total: int, settled: list) -> None:
        for r in settled:
            self._say(trial_line(r))
        if total:
            self._progress.__enter__()
            self._task = self._progress.add_task("sweep", total=total)

    def update(self, r) -> None:
        self._say(trial_line(r))
        self._progress.update(self._task, advance=1)


def trial_line(r) -> str:
    """One line for a trial's result (sweep.trial.TrialResult)."""
    head = f"{r.variant} seed {r.seed}: {r.status}"
    if r.status == "failed":
        return f"{head}: {r.cause}"
    m = r.measures
    fine = m.get("mean_fine_moves_after_250")
    which = "t>250" if fine is not None else "last 50 steps"
    if fine is None:
        fine = m.get("last_window_mean_fine_moves")
    err = (m.get("median_final_error_px_after_250") if m.get("median_final_error_px_after_250")
           is not None else m.get("last_window_median_final_error_px"))
    line = (f"{head}: fine moves {_num(fine)} ({which}), final error {_num(err)} px, "
            f"{_num(m.get('steps_per_s'), '.1f')} steps/s")
    if m.get("eval_targets"):
        line += f", evaluate fine moves {_num(m.get('eval_mean_fine_moves'))}"
    if m.get("pause_ratio") is not None:
        line += f", after the pause x{m['pause_ratio']:.2f}"
    if r.wall_s:
        line += f" ({r.wall_s:.0f} s on {r.worker})"
    return line


def sweep_table(result: dict) -> Table:
    """The sweep report: one row per measure any trial has, one column per variant, each
    cell the mean ± sd over its seeds."""
    variants = result["variants"]
    table = Table(title=f"sweep {result['folder']}: mean ± sd over seeds")
    table.add_column("measure")
    for name, v in variants.items():
        table.add_column(f"{name} ({len(v['seeds'])})", justify="right")
    measures = next(iter(variants.values()))["measures"]
    for key in measures:
        cells = [variants[n]["measures"][key] for n in variants]
        if all(c["mean"] is None for c in cells):
            continue
        table.add_row(key, *("-" if c["mean"] is None else _short(c["mean"])
                             + ("" if c["sd"] is None else f" ± {_short(c['sd'])}")
                             for c in cells))
    return table


def _short(x: float) -> str:
    """A number to about three significant digits, never in e-notation."""
    digits = 0 if abs(x) >= 100 else 1 if abs(x) >= 10 else 2 if abs(x) >= 1 else 3
    return f"{x:.{digits}f}"

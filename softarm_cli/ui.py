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

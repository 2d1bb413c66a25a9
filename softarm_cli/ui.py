"""Terminal presentation, the same for every command: results on stdout, progress and
messages on stderr. No experiment logic.

Two streams, as git, pip and pytest keep them: :func:`out` prints a result (a
:class:`Tabular` table, a line, a figure's path) on stdout, so ``softarm report X >
file`` holds the report; :func:`say` prints a status line, :class:`StepProgress` and
:class:`TrialProgress` the progress, on stderr. On a terminal both go through rich
(a table drawn in boxes, a live progress bar); off a terminal (a pipe, a file, a CI
log) everything is plain text at its full width, never cut at 80 columns, and the
progress is one plain line every tenth of the run instead of a bar. Whether a stream
is a terminal is asked at every call, so a test's captured streams count as files.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from softarm_cli.record.events import StepSummary

# rich finds sys.stdout / sys.stderr at every print, so captured streams are honoured
result_console = Console(soft_wrap=True)
console = Console(stderr=True)  # progress and status (the name other modules use)


def _tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or odd stream
        return False


def say(text: str) -> None:
    """A status line on stderr, as it is (no markup: paths with brackets stay)."""
    if _tty(sys.stderr):
        console.print(text, markup=False, highlight=False, soft_wrap=True)
    else:
        print(text, file=sys.stderr, flush=True)


def ask(text: str) -> str | None:
    """A prompt to the person at the rig: ``text`` on stderr, then the line they type on
    stdin (blocks); None at the end of input (they closed it: treated as "stop")."""
    print(text, file=sys.stderr, flush=True)
    print("> ", end="", file=sys.stderr, flush=True)
    line = sys.stdin.readline()
    return None if line == "" else line.rstrip("\n")


# ----------------------------------------------------------------------------- tables
@dataclass
class Tabular:
    """A table independent of how it is shown: a title, column names (the first one
    left-aligned, the others right-aligned, as numbers are), rows of strings, and an
    optional note printed under it (what the numbers mean)."""

    title: str
    columns: list[str]
    rows: list[list[str]] = field(default_factory=list)
    header: bool = True
    note: str = ""

    def plain(self) -> str:
        """The table as plain text lines, every column as wide as its widest cell."""
        cells = ([self.columns] if self.header else []) + self.rows
        widths = [max(len(r[i]) for r in cells) for i in range(len(self.columns))] \
            if cells else []
        lines = [self.title] if self.title else []
        for r in cells:
            lines.append("  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                                   for i, (c, w) in enumerate(zip(r, widths))).rstrip())
        if self.note:
            lines.append(self.note)
        return "\n".join(lines)

    def rich(self) -> Table:
        table = Table(title=self.title or None, show_header=self.header,
                      caption=self.note or None, caption_justify="left")
        for i, col in enumerate(self.columns):
            table.add_column(col, justify="left" if i == 0 else "right", no_wrap=i == 0)
        for r in self.rows:
            table.add_row(*r)
        return table


def out(item) -> None:
    """A result on stdout: a :class:`Tabular` (boxes on a terminal, plain aligned text
    elsewhere) or a line of text (printed as it is)."""
    tty = _tty(sys.stdout)
    if isinstance(item, Tabular):
        if tty:
            result_console.print(item.rich())
        else:
            print(item.plain(), flush=True)
        return
    if tty:
        result_console.print(str(item), markup=False, highlight=False)
    else:
        print(str(item), flush=True)


def _num(v, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def windows_table(rows: list[dict], title: str) -> Tabular:
    """Per-window statistics; a grasp run's windows add the orientation's (px, deg)."""
    grasp = bool(rows) and "median_orientation_error_px" in rows[0]
    cols = ["steps", "mean fine", "max fine", "median final px", "median coarse px",
            "lost targets", "lost moves"]
    if grasp:
        cols += ["median orient px", "median roll deg"]
    table = Tabular(title, cols)
    for w in rows:
        extra = ([_num(w["median_orientation_error_px"]), _num(w["median_orientation_error_deg"])]
                 if grasp else [])
        table.rows.append([f"{w['start']}-{w['end']}", f"{w['mean_fine_moves']:.2f}",
                           str(w["max_fine_moves"]), f"{w['median_final_error_px']:.2f}",
                           f"{w['median_coarse_error_px']:.2f}",
                           *("-" if w.get(k) is None else str(w[k])
                             for k in ("lost_targets", "lost_moves")), *extra])
    return table


def dict_table(data: dict, title: str) -> Tabular:
    """A nested dict as key / value rows (nested keys joined by dots)."""
    table = Tabular(title, ["key", "value"], header=False)

    def walk(prefix: str, d: dict) -> None:
        for k, v in d.items():
            if isinstance(v, dict):
                walk(f"{prefix}{k}.", v)
            else:
                table.rows.append([f"{prefix}{k}",
                                   f"{v:.3f}" if isinstance(v, float) else str(v)])

    walk("", data)
    return table


# ----------------------------------------------------------------------------- progress
class StepProgress:
    """Progress over learning steps showing tolerance, last error, fine moves and
    steps/s, on stderr: a rich bar on a terminal, else one plain line every tenth of
    the steps and at the last one."""

    def __init__(self, total: int, first: int = 0, label: str = "train") -> None:
        self._label, self._total, self._done = label, total, first
        self._every = max(1, (total - first) // 10)
        self._t0 = time.perf_counter()
        self._n = 0
        self._progress = None
        if _tty(sys.stderr):
            # redirect_stdout=False: a result printed meanwhile stays on stdout
            self._progress = Progress(
                TextColumn(f"[bold]{label}[/]"), BarColumn(), MofNCompleteColumn(),
                TextColumn("tol {task.fields[tol]:>6.2f} px  err {task.fields[err]:>6.2f} px  "
                           "fine {task.fields[fine]:>2}  {task.fields[rate]:>5.1f} steps/s"),
                TimeElapsedColumn(), console=console, transient=False, redirect_stdout=False)
            self._task = self._progress.add_task(label, total=total, completed=first, tol=0.0,
                                                 err=0.0, fine=0, rate=0.0)

    def __enter__(self) -> "StepProgress":
        if self._progress is not None:
            self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def update(self, s: StepSummary) -> None:
        self._n += 1
        self._done += 1
        elapsed = time.perf_counter() - self._t0
        rate = self._n / max(elapsed, 1e-9)
        if self._progress is not None:
            self._progress.update(self._task, advance=1, tol=s.tolerance_px,
                                  err=s.final_error_px, fine=s.fine_moves, rate=rate)
        elif self._n % self._every == 0 or self._done >= self._total:
            m, sec = divmod(int(elapsed), 60)
            print(f"{self._label} {self._done}/{self._total}: tol {s.tolerance_px:.2f} px, "
                  f"err {s.final_error_px:.2f} px, fine {s.fine_moves}, {rate:.1f} steps/s, "
                  f"{m}:{sec:02d}", file=sys.stderr, flush=True)


class TrialProgress:
    """Progress over a sweep's trials, shown from ``start`` (when it is known how many
    will run); each trial's outcome is printed (``say``) as it ends. A bar on a
    terminal; off one the trial lines alone."""

    def __init__(self, say) -> None:
        self._say = say
        self._progress = None
        if _tty(sys.stderr):
            self._progress = Progress(TextColumn("[bold]sweep[/]"), BarColumn(),
                                      MofNCompleteColumn(), TimeElapsedColumn(),
                                      console=console, redirect_stdout=False)
        self._task = None

    def __enter__(self) -> "TrialProgress":
        return self

    def __exit__(self, *exc) -> None:
        if self._task is not None:
            self._progress.__exit__(*exc)

    def start(self, total: int, settled: list) -> None:
        for r in settled:
            self._say(trial_line(r))
        if total and self._progress is not None:
            self._progress.__enter__()
            self._task = self._progress.add_task("sweep", total=total)

    def update(self, r) -> None:
        self._say(trial_line(r))
        if self._task is not None:
            self._progress.update(self._task, advance=1)


# ----------------------------------------------------------------------------- grasp demo
def grasp_trial_line(r) -> str:
    """One line per demo trial (sessions.demo.GraspTrialResult): the cameras' verdict,
    the lift and slip they measured, the ground truth's verdict where there is one, and
    the placements redrawn."""
    e = r.event
    state = "ok" if r.success else f"FAILED: {r.cause}"
    line = f"trial {r.trial:3d}  {state:32s}"
    if r.lift_mm == r.lift_mm:  # NaN: never lifted
        line += f"  lift {r.lift_mm:6.1f} mm  slip {r.slip_mm:5.2f} mm"
    if e.mishap:
        line += f"  [mishap: {e.mishap}]"
    if e.truth_success is not None:
        line += "  truth: " + ("ok" if e.truth_success else e.truth_cause or "failed")
    if e.redraws:
        line += f"  (placement redrawn {e.redraws}x: {e.redraw_causes})"
    return line.rstrip()


def grasp_demo_summary(results: list, out) -> str:
    """The demo's last line: successes judged by the cameras, the ground truth's
    agreement where it has one, the placements redrawn, and the recording."""
    k, n = sum(r.success for r in results), len(results)
    line = f"grasped {k}/{n} ({100.0 * k / max(n, 1):.0f} %, judged by the cameras)"
    truth = [r for r in results if r.event.truth_success is not None]
    if truth:
        agree = sum(r.event.truth_success == r.success for r in truth)
        line += (f"; ground truth: {sum(r.event.truth_success for r in truth)}/{len(truth)} "
                 f"grasped, agrees with the cameras on {agree}/{len(truth)}")
    redrawn = sum(r.event.redraws for r in results)
    if redrawn:
        causes: dict[str, int] = {}
        for r in results:
            for c, m in r.event.redrawn_by_cause.items():
                causes[c] = causes.get(c, 0) + m
        line += (f"; {redrawn} placement{'s' if redrawn > 1 else ''} redrawn ("
                 + ", ".join(f"{c} x{m}" for c, m in causes.items()) + ")")
    else:
        line += "; no placement redrawn"
    return f"{line}; recorded to {out}"


# ----------------------------------------------------------------------------- sweeps
def _trial_numbers(m: dict) -> tuple[float | None, str, float | None]:
    """(mean fine moves, over which steps, median final error px) of a trial's measures."""
    fine = m.get("mean_fine_moves_after_250")
    which = "t>250" if fine is not None else "last 50 steps"
    if fine is None:
        fine = m.get("last_window_mean_fine_moves")
    err = (m.get("median_final_error_px_after_250") if m.get("median_final_error_px_after_250")
           is not None else m.get("last_window_median_final_error_px"))
    return fine, which, err


def trial_line(r) -> str:
    """One line for a trial's result (sweep.trial.TrialResult)."""
    head = f"{r.variant} seed {r.seed}: {r.status}"
    if r.status == "failed":
        return f"{head}: {r.cause}"
    m = r.measures
    fine, which, err = _trial_numbers(m)
    line = (f"{head}: fine moves {_num(fine)} ({which}), final error {_num(err)} px, "
            f"{_num(m.get('steps_per_s'), '.1f')} steps/s")
    if m.get("eval_targets"):
        line += (f", evaluate fine moves {_num(m.get('eval_mean_fine_moves'))}, "
                 f"final error {_num(m.get('eval_median_final_error_px'))} px")
    if m.get("pause_ratio") is not None:
        line += f", after the pause x{m['pause_ratio']:.2f}"
    if r.wall_s:
        line += f" ({r.wall_s:.0f} s on {r.worker})"
    return line


TRIALS_NOTE = (
    "fine moves: the mean number of fine moves a target needed to come within the "
    "tolerance (fewer = the map has learned more); final error: the median distance, px "
    "in the image (max-norm), between the gripper's lights and the target after the last "
    "move. 'train': over the run's last 50 learning steps (or all steps after 250), "
    "learning on; 'evaluate': fresh targets reached with the final network, learning "
    "frozen, at the final tolerance (a target that needs fine.max_moves fine moves is a "
    "failure).")


def trials_table(results: list, folder) -> Tabular:
    """The trials a sweep ran (sweep.trial.TrialResult), one row each: what `softarm
    sweep` prints on stdout at its end, with what the numbers mean."""
    table = Tabular(f"sweep {folder}: one row per trial", [
        "trial", "status", "train fine moves", "train final px", "evaluate fine moves",
        "evaluate final px", "evaluate failures", "steps/s"], note=TRIALS_NOTE)
    for r in results:
        m = r.measures or {}
        fine, which, err = _trial_numbers(m)
        failures = m.get("eval_failures")
        table.rows.append([
            f"{r.variant} seed {r.seed}", r.status if r.status != "failed" else "FAILED",
            _num(fine), _num(err), _num(m.get("eval_mean_fine_moves")),
            _num(m.get("eval_median_final_error_px")),
            "-" if failures is None else f"{failures:g}/{m.get('eval_targets') or 0:g}",
            _num(m.get("steps_per_s"), ".1f")])
    return table


SWEEP_NOTE = (
    "each cell: mean ± sd over the variant's seeds (in brackets: how many). "
    "mean_fine_moves: fine moves a target needed to come within the tolerance (fewer = "
    "learned more); coarse_only_fraction: of the targets, those the coarse move alone "
    "brought within tolerance; median_final_error_px: after the last move, px; "
    "final_error_under_1px_from_step: from this step on, every 50 steps' median final "
    "error is under 1 px; last_window_*: over "
    "the last 50 learning steps; eval_*: fresh targets, learning frozen, at the final "
    "tolerance (eval_failures: targets that hit fine.max_moves); pause_*: after the rest "
    "against before it.")


def sweep_table(result: dict) -> Tabular:
    """The sweep report: one row per measure any trial has, one column per variant, each
    cell the mean ± sd over its seeds."""
    variants = result["variants"]
    table = Tabular(f"sweep {result['folder']}: mean ± sd over seeds",
                    ["measure"] + [f"{name} ({len(v['seeds'])})" for name, v in variants.items()],
                    note=SWEEP_NOTE)
    measures = next(iter(variants.values()))["measures"]
    for key in measures:
        cells = [variants[n]["measures"][key] for n in variants]
        if all(c["mean"] is None for c in cells):
            continue
        table.rows.append([key, *("-" if c["mean"] is None else _short(c["mean"])
                                  + ("" if c["sd"] is None else f" ± {_short(c['sd'])}")
                                  for c in cells)])
    return table


def _short(x: float) -> str:
    """A number to about three significant digits, never in e-notation."""
    digits = 0 if abs(x) >= 100 else 1 if abs(x) >= 10 else 2 if abs(x) >= 1 else 3
    return f"{x:.{digits}f}"

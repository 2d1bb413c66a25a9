"""The one run loop: any experiment (sessions/experiment.py), its steps in order.

The loop knows no arm, no file and no clock: it calls the experiment's ``start``,
``step``, ``snapshot`` and ``note`` and keeps the bookkeeping every session used to
repeat: steps run in order; a void step (the lights were lost) is drawn again with a
note, and the run fails when that happens on most reaches (more than
``10 * (t - first + 1) + 50`` void steps by step t); ``on_step`` (a progress bar) sees
every result; snapshots every ``snapshot_every`` steps after the first and a final one,
also when stopped or failed; the stop flag ends the run after the current move. A
resumed run is the same loop from the snapshot's step. Blocks while the experiment does.
"""

from __future__ import annotations

from typing import Any, Callable

from softarm_cli.errors import ArmError
from softarm_cli.sessions.experiment import Experiment, Outcome, Stopped


def lost_limit(t: int, first_step: int) -> int:
    """The void steps allowed by step ``t``: beyond them the lights are lost on most
    reaches, and the run fails."""
    return 10 * (t - first_step + 1) + 50


class Loop:
    """Runs ``experiment`` from ``first_step``; :meth:`run` may be called again to go on
    (an evaluation's warm-up, then its measured targets), with one count of void steps."""

    def __init__(self, experiment: Experiment, first_step: int = 0,
                 stop: Callable[[], bool] = lambda: False,
                 on_step: Callable[[Any], None] | None = None) -> None:
        self.experiment = experiment
        self.first_step = first_step
        self.stop = stop
        self.on_step = on_step
        self.t = first_step  # the next step
        self.results: list = []
        self.lost = 0
        self.interrupted = False

    def run(self, last_step: int, after_step: Callable[[int], None] | None = None) -> None:
        """Steps up to ``last_step`` - 1 (blocks); ``after_step(t_next)`` after each."""
        exp = self.experiment
        while self.t < last_step and not self.interrupted:
            if self.stop():
                self.interrupted = True
                break
            t = self.t
            try:
                result = exp.step(t)
            except Stopped:
                self.interrupted = True
                break
            if result is None:
                self.lost += 1
                exp.note(f"step {t}: the lights were lost during the reach; "
                         "drawing a new target for the same step")
                if self.lost > lost_limit(t, self.first_step):
                    raise ArmError("the lights are lost on most reaches; check the cameras "
                                   "and the target ranges")
                continue
            self.results.append(result)
            if self.on_step is not None:
                self.on_step(result)
            self.t = t + 1
            if after_step is not None:
                after_step(self.t)
            if self.stop():
                self.interrupted = True

    def outcome(self) -> Outcome:
        return Outcome(self.first_step, self.t, self.results, self.interrupted, self.lost)


def run_experiment(experiment: Experiment, first_step: int, last_step: int, *,
                   snapshot_every: int | None = None, stop: Callable[[], bool] = lambda: False,
                   on_step: Callable[[Any], None] | None = None) -> Outcome:
    """``experiment.start()``, then steps ``first_step`` .. ``last_step`` - 1 (blocks).
    With ``snapshot_every`` (and an experiment that snapshots): a snapshot every that
    many steps after ``first_step`` (not at the last) and a final one whenever the run
    ends after a successful start, also when stopped or failed."""
    loop = Loop(experiment, first_step, stop, on_step)
    every = snapshot_every if getattr(experiment, "snapshots", False) else None

    def snapshot(t_next: int) -> None:
        if (t_next - first_step) % every == 0 and t_next < last_step:
            experiment.snapshot(t_next, final=False)

    if not experiment.start():
        return Outcome(first_step, first_step, [], True, 0)
    try:
        loop.run(last_step, snapshot if every else None)
    finally:
        if every:
            experiment.snapshot(loop.t, final=True)
    return loop.outcome()

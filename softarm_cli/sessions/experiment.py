"""What an experiment is: the protocol every session kind keeps, what it is handed, and
the one outcome of a run.

An experiment (position training, evaluation, grasp training, the grasp demo,
characterisation, or a plug-in's) is a class registered by name (softarm_cli/
experiments.py: the built-ins and the ``softarm.experiments`` entry points) with a few
class attributes and a constructor that takes a :class:`Setup`: the config, the arm
(the ``Arm`` protocol only), the event sink, the random generator, the stop flag, the
command's own options and, to restore, the snapshot arrays to start from. The one run
loop (sessions/loop.py) then calls :meth:`Experiment.start` once,
:meth:`Experiment.step` for each step (a step that returns None is void: drawn
again), :meth:`Experiment.snapshot` at the cadence the config asks for and at the end,
and :meth:`Experiment.note` to say why a step is drawn again. Everything the
experiment does reaches the recording and the live view as events through the sink.

Nothing here does I/O; an experiment blocks on the arm.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Protocol

import numpy as np

from softarm_cli.arm.protocol import Arm, Workcell
from softarm_cli.config import Config
from softarm_cli.record.events import EventSink
from softarm_cli.sessions.timing import NO_TIMING, StageTimer


@dataclass
class Setup:
    """What a run hands an experiment (the shell builds it: softarm_cli/runner.py)."""

    cfg: Config
    arm: Arm
    sink: EventSink
    rng: np.random.Generator  # the run's generator (controller start, babbling)
    seed: int  # the run's seed (targets, placements)
    stop: Callable[[], bool] = lambda: False  # true: end after the current move
    options: dict = field(default_factory=dict)  # the command's own (targets, warm_up, ...)
    restore: dict | None = None  # snapshot arrays to start from (resume, evaluate)
    history: list = field(default_factory=list)  # the arm's history up to them (resume)
    first_step: int = 0  # the step a resumed run starts at
    first_move: int = 0  # the observation index it starts at
    workcell: Workcell | None = None  # the scene, for an experiment that asks for one
    timer: StageTimer = NO_TIMING  # told the stage of everything (benchmarks)


class Experiment(Protocol):
    """One kind of session, as the run loop drives it. Class attributes declare what
    the shell must build and how the loop runs it."""

    section: ClassVar[str]  # the config section holding its own settings ("run", "grasp")
    prefix: ClassVar[str]  # a recording's default name: DATE-TIME-<prefix>.mcap
    workcell: ClassVar[bool]  # needs the scene (Setup.workcell): the grasp demo's cylinder
    snapshots: ClassVar[bool]  # the loop snapshots every run.snapshot_every and at the end

    def __init__(self, setup: Setup) -> None:
        """Build (or, with ``setup.restore``, restore) everything it learns with; no
        arm motion yet."""

    def start(self) -> bool:
        """Before the first step: babbling, rebuilding a resumed arm's state (blocks).
        False: stopped meanwhile, no step is to be made."""

    def step(self, t: int) -> Any | None:
        """Step (or trial) ``t`` (blocks); its result (e.g. a StepSummary), or None
        when it is void (the lights were lost) and is to be drawn again. Raises
        :class:`Stopped` when the stop flag ended it midway."""

    def snapshot(self, t_next: int, final: bool) -> None:
        """Emit what a run resumed at ``t_next`` needs (a NetworkSnapshot)."""

    def note(self, text: str) -> None:
        """Emit a warning Note at the current step."""


class AroundSession:
    """An experiment around one session object (``self.session``) that makes the steps,
    the snapshots and the notes itself; a subclass builds it and adds ``start``."""

    session: Any

    def start(self) -> bool:
        return True

    def step(self, t: int) -> Any | None:
        return self.session.step(t)

    def snapshot(self, t_next: int, final: bool) -> None:
        self.session.snapshot(t_next, final)

    def note(self, text: str) -> None:
        self.session.note(text)


class Stopped(Exception):
    """Raised inside a step when the stop flag was set; the step in progress is dropped."""


@dataclass
class Outcome:
    """What a run did: steps ``first_step`` .. ``next_step`` - 1 made (``next_step``:
    where a resumed run would start), their results in order, whether the stop flag
    ended it, and the void steps drawn again."""

    first_step: int
    next_step: int
    results: list
    interrupted: bool
    lost: int = 0

    @property
    def summaries(self) -> list:
        """The results (StepSummary for the stepping experiments)."""
        return self.results

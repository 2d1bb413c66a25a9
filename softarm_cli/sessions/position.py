"""Position control sessions: `softarm train` and `softarm evaluate` (paper section III).

One learning step: random target pressures -> the arm goes there -> its lights are the
target u; (optionally a random posture); the coarse move P̄(u) (eq. 6); fine moves
dP (eq. 8) until the max-norm error is under tol(t) (eq. 13), with an extra move along
the last fine move after every ``fine.extra_after`` misses and a cap; then learning
(eq. 3, 10 after the coarse move, eq. 11 after every fine move). The network never
sees the target's pressures. Evaluation runs the same reach with learning frozen.

The equations are the paper's neural map (``controller.kind = "neural-map"``); the
session itself knows only the Controller interface of control/controller.py (coarse
move, fine-move correction, learning from every move and at the end of a reach, a
snapshot), so the same steps run every kind, and only the kinds with a map record
their neurons (NeuralMapEvent).

A step is its phases, one method each: draw the target, the coarse move, the fine
loop (``sessions/fine.py``, which the grasp session shares) and learning; ``train``
and ``evaluate`` share the bookkeeping around the steps (lost lights, the stop flag).
With ``approach.below_psi`` not 0 the coarse and fine moves of every kind come up
from below (``Observer.approach``); at 0 they move directly, as the paper's map does.
Sessions get the arm (the protocol only, through an ``Observer``), the network, the
random generator, a wall clock, a stage timer and an event sink injected; they block
until done or until ``stop()`` is true, which they check after every move.

Targets are drawn from a generator of their own per step, seeded by (``targets_seed``,
step) (:func:`target_generator`): the target pressures of step t (and its random start
posture) are the same in every run with that seed, whatever happened before t. A run
resumed from a snapshot, with or without a rest, so reaches for the same targets as
the run it came from, even where the two lost a light at different steps (one
generator for the whole run, restored from the snapshot, would draw the same sequence
only up to the first such difference). The session's ``rng`` draws the rest: the
network's random start and the babbling before learning.

Lost lights (sessions/observe.py counts them by purpose and cause) go into each step's
summary: the targets thrown away while drawing it and the reaches given up.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from softarm_cli.arm.protocol import Arm, GroundTruth
from softarm_cli.config import Config
from softarm_cli import controllers
from softarm_cli.control.controller import Controller, Reach
from softarm_cli.control.network import NeuralMap, tolerance_px
from softarm_cli.control.neural import MapController
from softarm_cli.control.schedules import error_euclid_px, error_max_px
from softarm_cli.errors import ArmError
from softarm_cli.record.events import EventSink, Move, NeuralMapEvent
from softarm_cli.record.events import NetworkSnapshot, StepSummary, Target
from softarm_cli.sessions.experiment import AroundSession, Outcome, Setup, Stopped
from softarm_cli.sessions.fine import FineOutcome, fine_loop
from softarm_cli.sessions.loop import Loop, run_experiment
from softarm_cli.sessions.observe import LOSS_CAUSES, Observer
from softarm_cli.sessions.resume import resume_at
from softarm_cli.sessions.timing import NO_TIMING, StageTimer
from softarm_cli.vision.lights import Sighting

MAX_TARGET_ATTEMPTS = 20  # targets whose lights cannot be seen are drawn again
POSITION_JOINTS = (0, 1, 2)  # position control moves joints 1-3 (paper III)
# evaluation's tolerance (and the grasp demo's): tol(t) at this step, far beyond the
# schedule, i.e. eq. 13's floor. Not "mature": that word means report.py's window of a
# run's steps (MATURE_FROM..MATURE_TO, the paper's Fig. 9), what a report averages over.
EVALUATION_TOLERANCE_STEP = 10_000


def _errors(u: np.ndarray, seen: Sighting) -> tuple[float, float]:
    return error_max_px(u, seen.u), error_euclid_px(u, seen.u)


def draw_pressures(cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """Random target pressures of joints 1-3 from the configured range, psi."""
    lo = np.asarray(cfg.targets.pressure_min_psi)
    hi = np.asarray(cfg.targets.pressure_max_psi)
    return rng.uniform(lo, hi)


def target_generator(seed: int, step: int) -> np.random.Generator:
    """The generator that draws step ``step``'s targets (and random start postures) in a
    run whose targets seed is ``seed``."""
    return np.random.default_rng([int(seed), int(step)])


@dataclass(frozen=True)
class DrawnTarget:
    """A target of one step: the lights' position u (px) at random pressures."""

    u: np.ndarray  # (4,) px
    truth: GroundTruth | None  # the simulator's ground truth there (None on a real arm)


@dataclass(frozen=True)
class CoarseOutcome:
    """The coarse move of eq. (6): what was sent, where the arm went, how far off."""

    reach: Reach  # the controller's reach for this target, used by the fine moves too
    sent_psi: np.ndarray  # (3,) the pressures actually sent (clipped, quantised)
    seen: Sighting
    error_px: float
    error_euclid_px: float


@dataclass(frozen=True)
class PositionTarget:
    """The position session's :class:`~softarm_cli.sessions.fine.FineTarget`: the
    target u (px), reached when the max-norm error is under tol(t) (eq. 13); fine
    moves from the controller's reach (eq. 8 for the map), which learns from every
    move (eq. 11 for the map) when ``learn_jacobians``."""

    reach: Reach
    u: np.ndarray
    tolerance_px: float
    learn_jacobians: bool
    joints: tuple[int, ...] = POSITION_JOINTS
    approach_psi: float = 0.0  # fine moves come up from this far below ([approach])
    approach_s: float = 0.0

    def errors(self, seen: Sighting) -> tuple[float, float]:
        return _errors(self.u, seen)

    def correction(self, seen: Sighting) -> np.ndarray:
        return self.reach.correction(np.asarray(seen.u, dtype=float))

    def learn(self, dp_psi: np.ndarray, before: Sighting, after: Sighting) -> bool:
        return self.reach.moved(dp_psi, np.asarray(before.u, dtype=float),
                                np.asarray(after.u, dtype=float), self.learn_jacobians)


@dataclass
class PositionSession:
    """Drives the arm towards targets with a controller (control/controller.py; a bare
    NeuralMap is the paper's); learns unless ``learn`` is False.

    One step has the phases of the paper: :meth:`draw_target`, :meth:`coarse_move`,
    the fine loop (:func:`~softarm_cli.sessions.fine.fine_loop`) and
    :meth:`learn_position`. ``timer`` is told the stage of everything it does.
    :class:`TrainExperiment` and :class:`EvaluateExperiment` are the commands'
    experiments around it (sessions/experiment.py)."""

    arm: Arm
    net: Controller | NeuralMap
    cfg: Config
    sink: EventSink
    rng: np.random.Generator
    learn: bool = True
    start: str = "target"  # "target" (paper) or "random"
    stop: Callable[[], bool] = lambda: False
    wall: Callable[[], float] = time.perf_counter
    timer: StageTimer = NO_TIMING
    targets_seed: int | None = None  # seeds target_generator(); None: cfg.run.seed
    tolerance_step: int | None = None  # tol() of this step for every step (evaluation)
    observer: Observer = field(init=False)
    controller: Controller = field(init=False)
    _draws: tuple[int, np.random.Generator] | None = field(init=False, default=None)
    _abandoned_fine: int = field(init=False, default=0)  # fine moves of reaches given up

    def __post_init__(self) -> None:
        self.observer = Observer(self.arm, self.cfg, self.sink, self.timer)
        self.use(self.net)
        if self.targets_seed is None:
            self.targets_seed = self.cfg.run.seed

    def use(self, controller: Controller | NeuralMap) -> None:
        """Learn and reach with ``controller`` from now on (a NeuralMap: the paper's)."""
        self.net = controller
        self.controller = (MapController(self.cfg, controller)
                           if isinstance(controller, NeuralMap) else controller)

    def _target_rng(self) -> np.random.Generator:
        """This step's target generator; every reach of the step draws on from it."""
        t = self.observer.step
        if self._draws is None or self._draws[0] != t:
            self._draws = (t, target_generator(self.targets_seed, t))
        return self._draws[1]

    # ------------------------------------------------------------------ one step
    def _check_stop(self) -> None:
        if self.stop():
            raise Stopped()

    def acquire_target(self) -> tuple[np.ndarray, Sighting]:
        """Send the arm to random pressures and take its lights as the target (blocks).
        Returns the pressures sent (joints 1-3, psi, quantised) and the sighting there."""
        rng = self._target_rng()
        for _ in range(MAX_TARGET_ATTEMPTS):
            sent = self.observer.send_joints(POSITION_JOINTS, draw_pressures(self.cfg, rng))
            sighting = self.observer.look("target")
            self._check_stop()
            if sighting.ok:
                return sent, sighting
        raise ArmError(f"no target with both lights visible in {MAX_TARGET_ATTEMPTS} tries; "
                       "check the cameras, lights and targets.pressure_* ranges")

    def observe_targets(self, k: int) -> np.ndarray:
        """Babbling before learning: k random target postures, their u (k, 4) px (blocks).

        Recorded as ordinary target observations (purpose "babble") of step 0."""
        seen = []
        while len(seen) < k:
            self.observer.send_joints(POSITION_JOINTS, draw_pressures(self.cfg, self.rng))
            s = self.observer.look("babble")  # short: not interrupted by the stop flag
            if s.ok:
                seen.append(s.u)
        self.observer.take_lost()  # babbling is no step's: its lost lights are not counted
        return np.asarray(seen, dtype=float)

    def draw_target(self) -> DrawnTarget:
        """Phase 1: a random target, emitted as a Target; then, with ``start`` "random",
        a random posture to start the reach from (blocks)."""
        obs = self.observer
        p_target, sighting = self.acquire_target()
        truth = obs.last_truth
        obs.emit(Target(obs.step, obs.move - 1, self.arm.now(), tuple(map(float, p_target)),
                        tuple(map(float, sighting.u)), tuple(sighting.orientation)))
        if self.start == "random":
            obs.send_joints(POSITION_JOINTS, draw_pressures(self.cfg, self._target_rng()))
            obs.settle()
        return DrawnTarget(np.asarray(sighting.u, dtype=float), truth)

    def coarse_move(self, u: np.ndarray, tol: float) -> CoarseOutcome | None:
        """Phase 2: the coarse move P_bar(u) of eq. (6), observed and emitted as a Move;
        None when the lights were lost (blocks)."""
        obs = self.observer
        with self.timer("learning"):
            reach = self.controller.coarse(u)
        before = obs.commanded_joints(POSITION_JOINTS)  # the target's or the random posture's
        way = self.cfg.approach
        sent = obs.approach(POSITION_JOINTS, reach.pressures_psi, way.below_psi, way.hold_s,
                            every_joint=True)
        seen = obs.look("coarse")
        self._check_stop()
        if not seen.ok:
            return None
        with self.timer("learning"):
            reach.started(sent, np.asarray(seen.u, dtype=float), self.learn)
        err, euc = _errors(u, seen)
        obs.emit(Move(obs.step, obs.move - 1, self.arm.now(), "coarse", 0,
                      tuple(map(float, sent)), tuple(map(float, sent - before)),
                      tuple(map(float, seen.u)), err, euc, tol, err <= tol))
        return CoarseOutcome(reach, sent, seen, err, euc)

    def learn_position(self, t: int, coarse: CoarseOutcome) -> float:
        """Phase 4: the end of the reach: for the map eq. (10) and (3) from the coarse
        move, and the topology; returns the mean |dw| (px), 0 when not learning."""
        with self.timer("learning"):
            return self.controller.finish(coarse.reach, t, self.learn)

    def note(self, text: str) -> None:
        self.observer.note(text)

    def step(self, t: int, tolerance_step: int | None = None) -> StepSummary | None:
        """One learning (or evaluation) step at time t; None when the lights were lost.

        ``tolerance_step`` (or the session's) picks tol() at another step (evaluation
        uses EVALUATION_TOLERANCE_STEP)."""
        obs, cfg = self.observer, self.cfg
        obs.step = t
        wall0 = self.wall()
        if tolerance_step is None:
            tolerance_step = self.tolerance_step
        tol = tolerance_px(t if tolerance_step is None else tolerance_step, cfg.tolerance)
        target = self.draw_target()
        coarse = self.coarse_move(target.u, tol)
        if coarse is None:
            return None
        reach = PositionTarget(coarse.reach, target.u, tol, self.learn,
                               approach_psi=cfg.approach.below_psi,
                               approach_s=cfg.approach.hold_s)
        fine = fine_loop(obs, cfg.fine, reach, coarse.seen, self._check_stop)
        if fine.lost:
            self._abandoned_fine += fine.moves
            return None
        mean_dw = self.learn_position(t, coarse)
        summary = self._summary(t, tol, target, coarse, fine, mean_dw, self.wall() - wall0)
        obs.emit(summary)
        state = self.controller.map_state() if self.learn else None
        if state is not None:  # only the maps have one to show
            obs.emit(NeuralMapEvent(t, obs.move - 1, self.arm.now(), *state))
        return summary

    def _summary(self, t: int, tol: float, target: DrawnTarget, coarse: CoarseOutcome,
                 fine: FineOutcome, mean_dw: float, wall_s: float) -> StepSummary:
        err_mm = None
        truth_final = self.observer.last_truth
        if target.truth is not None and truth_final is not None:
            err_mm = float(np.linalg.norm(np.subtract(truth_final.gripper_mm,
                                                      target.truth.gripper_mm)))
        lost = self.observer.take_lost()
        abandoned, self._abandoned_fine = self._abandoned_fine, 0
        return StepSummary(
            step=t, move=self.observer.move - 1, t_s=self.arm.now(), tolerance_px=tol,
            coarse_error_px=coarse.error_px, final_error_px=fine.error_px,
            final_error_euclid_px=fine.error_euclid_px, final_error_mm=err_mm,
            fine_moves=fine.moves, extra_moves=fine.extra_moves, capped=fine.capped,
            learning_rate=self.controller.learning_rate(t) if self.learn else 0.0,
            jacobian_updates=fine.updates, mean_dw_px=mean_dw, wall_s=wall_s,
            **lost_fields(lost), abandoned_fine_moves=abandoned)

    # ------------------------------------------------------------------ snapshots
    def snapshot(self, t_next: int, final: bool) -> None:
        """Emit the network and the session's random state so a run can resume at t_next."""
        arrays = dict(self.controller.to_arrays())
        arrays["session_next_step"] = np.array(t_next)
        arrays["session_rng_state"] = np.array(rng_state_json(self.rng))
        self.observer.emit(NetworkSnapshot(t_next - 1, self.observer.move, self.arm.now(),
                                           arrays, final))


def lost_fields(lost: Counter[tuple[str, str]]) -> dict[str, int]:
    """StepSummary's lost-light fields from the observer's (purpose, cause) counts."""
    out = {f"targets_lost_{c}": lost["target", c] for c in LOSS_CAUSES}
    out["coarse_lost"] = sum(n for (purpose, _), n in lost.items() if purpose == "coarse")
    out["fine_lost"] = sum(n for (purpose, _), n in lost.items() if purpose in ("fine", "extra"))
    return out


def rng_state_json(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def rng_from_snapshot(arrays: dict) -> np.random.Generator:
    """The session's random generator exactly as it was at the snapshot."""
    state = json.loads(str(arrays["session_rng_state"]))
    bitgen = getattr(np.random, state["bit_generator"])()
    bitgen.state = state
    return np.random.Generator(bitgen)


def train(session: PositionSession, first_step: int, last_step: int,
          on_step: Callable[[StepSummary], None] | None = None) -> Outcome:
    """Run learning steps first_step .. last_step - 1 of ``session`` (already built, no
    babbling) through the run loop (blocks). Snapshots every run.snapshot_every steps
    and a final one, also when stopped."""
    return run_experiment(TrainExperiment.around(session), first_step, last_step,
                          snapshot_every=session.cfg.run.snapshot_every, stop=session.stop,
                          on_step=on_step)


class TrainExperiment(AroundSession):
    """`softarm train` (the ``train`` experiment): position learning from a fresh
    controller of ``controller.kind`` (after babbling, when the kind asks for it), or
    from a snapshot (``setup.restore``: a resumed run, on an arm first brought to the
    state it had there, ``setup.options["rest_s"]`` of rest after)."""

    section = "run"
    prefix = "train"
    workcell = False
    snapshots = True

    def __init__(self, setup: Setup) -> None:
        cfg = self.cfg = setup.cfg
        self.setup = setup
        self.fresh = setup.restore is None
        if self.fresh:
            net = controllers.new_controller(cfg, setup.rng)
        else:
            net = controllers.controller_from_arrays(cfg, setup.restore)
        self.session = PositionSession(setup.arm, net, cfg, setup.sink, setup.rng, learn=True,
                                       start=cfg.targets.start, stop=setup.stop,
                                       timer=setup.timer)

    @classmethod
    def around(cls, session: PositionSession) -> "TrainExperiment":
        """Training of a ``session`` already built (its controller as it is: no
        babbling, no resume)."""
        exp = cls.__new__(cls)
        exp.cfg, exp.session, exp.setup, exp.fresh = session.cfg, session, None, False
        return exp

    def start(self) -> bool:
        s, setup = self.session, self.setup
        if setup is None:
            return True
        if self.fresh:
            k = controllers.babble_targets(self.cfg)
            if k > 0:
                s.use(controllers.new_controller(self.cfg, setup.rng, s.observe_targets(k)))
            return True
        return resume_at(s.observer, setup.history, setup.first_step, setup.first_move,
                         float(setup.options.get("rest_s", 0.0)),
                         str(setup.options.get("resumed_from", "the run")), setup.stop)


class EvaluateExperiment:
    """`softarm evaluate` of a position run (the ``evaluate`` experiment): fresh targets
    (seeded by ``setup.seed``) reached with the recorded controller, learning frozen, at
    the evaluation tolerance (tol at EVALUATION_TOLERANCE_STEP). ``options``: ``start``
    ("target" or "random"), ``warm_up`` targets reached first and not counted (the tubes
    warm with use, as they did during training), then ``rest_s`` s of rest (the paper's
    one-hour pause: the tubes cool and creep) before step ``warm_up``. Steps are
    numbered on from the warm-up, so the recorded events stay in order."""

    section = "run"
    prefix = "evaluate"
    workcell = False
    snapshots = False

    def __init__(self, setup: Setup) -> None:
        o = setup.options
        net = controllers.controller_from_arrays(setup.cfg, setup.restore)
        self._around(PositionSession(setup.arm, net, setup.cfg, setup.sink, setup.rng,
                                     learn=False, start=o.get("start", "target"),
                                     stop=setup.stop, targets_seed=setup.seed,
                                     timer=setup.timer),
                     int(o.get("warm_up", 0)), float(o.get("rest_s", 0.0)))

    def _around(self, session: PositionSession, warm_up: int, rest_s: float) -> None:
        session.tolerance_step = EVALUATION_TOLERANCE_STEP
        self.session, self.warm_up, self.rest_s = session, warm_up, rest_s
        self._rested = False

    @classmethod
    def around(cls, session: PositionSession, warm_up: int = 0,
               rest_s: float = 0.0) -> "EvaluateExperiment":
        """The evaluation of a frozen ``session`` already built."""
        exp = cls.__new__(cls)
        exp._around(session, warm_up, rest_s)
        return exp

    def start(self) -> bool:
        return True

    def step(self, t: int) -> StepSummary | None:
        obs = self.session.observer
        if t == self.warm_up and self.rest_s > 0 and not self._rested:
            self._rested = True
            obs.step = t  # the pause belongs to the first measured step
            obs.note(f"resting {self.rest_s:g} s before the measured targets", "info")
            obs.rest(self.rest_s)
        return self.session.step(t)

    def snapshot(self, t_next: int, final: bool) -> None:
        pass

    def note(self, text: str) -> None:
        self.session.note(text)


def evaluate(session: PositionSession, targets: int,
             on_step: Callable[[StepSummary], None] | None = None,
             warm_up: int = 0, rest_s: float = 0.0) -> list[StepSummary]:
    """Reach ``targets`` fresh targets with learning frozen through the run loop
    (blocks); returns their summaries (:class:`EvaluateExperiment` around ``session``,
    whose tolerance step is set to EVALUATION_TOLERANCE_STEP)."""
    assert not session.learn
    loop = Loop(EvaluateExperiment.around(session, warm_up, rest_s), 0, session.stop, on_step)
    loop.run(warm_up + targets)
    return loop.results[warm_up:]

"""The grasping task of section IV: position and orientation reached together.

Two networks share the work (paper IV-B): the position network (``NeuralMap``, joints
1-3, over u, px) and the orientation network (``OrientationMap``, joint 4, over the
orientation o, the unit 4-vector between the two lights in both cameras). Each is
ranked separately over its own input. Joint 5 always gets the opposite change of
joint 4, so P4 + P5 (the wrist's pitch, Fig. 10) stays where it was and only the
roll about bb' changes.

One reach (:func:`reach`): the coarse move of both networks (eq. 6 on each), then
fine moves of both (eq. 8 on each, in one command of joints 1-5) until both
tolerances are met, through the shared fine loop (``sessions/fine.py``); after every
move both Jacobians may learn (eq. 11 on each). One learning step of `softarm grasp
train` (:class:`GraspSession`): random pressures on joints 1-4, joint 5 compensating
joint 4 (the paper's targets), the reach, then eq. (10) and (3) on both networks
(the orientation one with the learning rate e^{-t/T}, T = grasp.rate_time_scale, IV-C).

Errors:
- position: max-norm |u_target - v| over the four image coordinates, px (eq. 13).
- orientation, px (:func:`orientation_error_px`): max_i |o_target,i - o_i| times
  the target's light separation s (px, the 4-norm of light 2 - light 1 over both
  cameras): the error of the vector between the lights, o scaled back to the
  target's length, in px of its worst coordinate (on this plant ~1 px per degree of
  roll).
- orientation, deg (:func:`orientation_error_deg`): the angle between the lights'
  line at the target and now, from the simulator's ground truth (world frame); at
  equal position this is the roll error about bb'.

Sessions get the arm through an ``Observer`` (the protocol only); everything blocks
on the arm. No clock other than the injected wall clock.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from softarm_cli.arm.protocol import Arm, GroundTruth
from softarm_cli.config import Config, ToleranceConfig
from softarm_cli.control.network import (NeuralMap, OrientationMap, OrientationNetworkConfig,
                                         Ranking, orientation_config, tolerance_px)
from softarm_cli.control.neural import build_map
from softarm_cli.control.schedules import error_euclid_px, error_max_px, learning_rate
from softarm_cli.errors import ArmError, ControllerError
from softarm_cli.record.events import EventSink, Move, NetworkSnapshot, NeuralMapEvent
from softarm_cli.record.events import StepSummary, Target
from softarm_cli.sessions.experiment import AroundSession, Setup, Stopped
from softarm_cli.sessions.fine import FineOutcome, fine_loop
from softarm_cli.sessions.observe import Observer
from softarm_cli.sessions.position import (EVALUATION_TOLERANCE_STEP, MAX_TARGET_ATTEMPTS,
                                           draw_pressures, lost_fields, rng_state_json,
                                           target_generator)
from softarm_cli.sessions.timing import NO_TIMING, StageTimer
from softarm_cli.vision.lights import Sighting

GRASP_JOINTS = (0, 1, 2, 3, 4)  # a grasp reach commands all five joints
ORIENTATION_JOINT = 3  # joint 4: the orientation network's output
COMPENSATING_JOINT = 4  # joint 5: the opposite change of joint 4 (a pure roll)
ORIENTATION_PREFIX = "orientation_"  # snapshot arrays of the orientation network


# ----------------------------------------------------------------------------- measures
def light_separation_px(seen: Sighting) -> float:
    """|light 2 - light 1| over both cameras (the 4-norm of the vector the orientation
    normalises), px. NaN when the sighting has no lights."""
    if not seen.ok:
        return math.nan
    d = [b - a for det in seen.detections
         for a, b in zip(det.lights_px[0], det.lights_px[1])]
    return float(math.sqrt(sum(v * v for v in d)))


def orientation_error_px(o_target, o, separation_px: float) -> float:
    """Orientation error, px: max_i |o_target,i - o_i| * separation_px.

    ``o_target``, ``o``: unit 4-vectors between the lights; ``separation_px``: the
    target's light separation (:func:`light_separation_px`). o times the separation
    is the vector from light 1 to light 2 in both cameras (px), so this is that
    vector's error at the target's length, in px of its worst coordinate. Pure."""
    return float(separation_px) * error_max_px(o_target, o)


def orientation_error_deg(target: GroundTruth | None, now: GroundTruth | None) -> float | None:
    """The angle between the lights' line (world frame, ground truth) at the target and
    now, deg, 0..90 (the lights look alike, so the line has no sign); None without
    ground truth. At equal position it is the roll error about bb'."""
    if target is None or now is None or len(target.lights_mm) < 2 or len(now.lights_mm) < 2:
        return None
    a = np.subtract(target.lights_mm[1], target.lights_mm[0])
    b = np.subtract(now.lights_mm[1], now.lights_mm[0])
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na == 0.0 or nb == 0.0:
        return None
    c = min(1.0, abs(float(a @ b)) / (na * nb))
    return math.degrees(math.acos(c))


def pitch_sum_psi(cfg: Config) -> float:
    """P4 + P5 that the grasp reaches keep: the home posture's (the wrist's pitch), psi."""
    return float(cfg.arm.home_pressure_psi[ORIENTATION_JOINT]
                 + cfg.arm.home_pressure_psi[COMPENSATING_JOINT])


def roll_pressure_range(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of joint 4's grasp-target pressure, psi, as 1-element arrays: its home
    pressure -/+ grasp.roll_span_psi (the config checks that both joints stay allowed)."""
    home = float(cfg.arm.home_pressure_psi[ORIENTATION_JOINT])
    span = float(cfg.grasp.roll_span_psi)
    return np.array([home - span]), np.array([home + span])


def _draw_roll(cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """Random joint-4 pressure of a grasp target and joint 5's compensation, psi (2,)."""
    lo, hi = roll_pressure_range(cfg)
    p4 = float(rng.uniform(lo[0], hi[0]))
    return np.array([p4, pitch_sum_psi(cfg) - p4])


def orientation_tolerance(cfg: Config) -> ToleranceConfig:
    """The orientation tolerance schedule (same form as eq. 13), px, from [grasp]."""
    g = cfg.grasp
    return ToleranceConfig(floor_px=g.tolerance_floor_px, amplitude_px=g.tolerance_amplitude_px,
                           time_scale=g.tolerance_time_scale)


def orientation_network_config(cfg: Config) -> OrientationNetworkConfig:
    """The orientation network's config: [network]'s neurons and averaging, with
    [grasp]'s rate_time_scale, sigma, epsilon, min_dv and initial Jacobian scale."""
    g = cfg.grasp
    base = orientation_config(cfg.network, rate_time_scale=g.rate_time_scale, min_dv=g.min_dv)
    return dataclasses.replace(base, sigma=g.sigma, epsilon=g.epsilon,
                               jacobian_init_scale=g.jacobian_init_scale)


# ----------------------------------------------------------------------------- networks
@dataclass
class GraspNetworks:
    """The two networks of section IV: position (joints 1-3, over u in px) and
    orientation (joint 4, over the unit 4-vector o)."""

    position: NeuralMap
    orientation: OrientationMap

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Both networks as one snapshot: the position network's arrays under their own
        names (so position tools read a grasp snapshot as a position one), the
        orientation network's with the prefix ``orientation_``."""
        out = dict(self.position.to_arrays())
        for k, v in self.orientation.to_arrays().items():
            out[ORIENTATION_PREFIX + k] = v
        return out

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict) -> "GraspNetworks":
        """The networks of a grasp snapshot; ControllerError when it has no orientation
        network (a `softarm train` recording) or does not fit ``cfg``."""
        orient = {k[len(ORIENTATION_PREFIX):]: v for k, v in arrays.items()
                  if k.startswith(ORIENTATION_PREFIX)}
        if not orient:
            raise ControllerError("the network snapshot has no orientation network; it is "
                                  "not from `softarm grasp train`")
        return cls(NeuralMap.from_arrays(cfg.network, arrays),
                   OrientationMap.from_arrays(orientation_network_config(cfg), orient))


def build_orientation_map(cfg: Config, rng: np.random.Generator,
                          home_orientation) -> OrientationMap:
    """A fresh orientation network (its one factory, as control.neural.build_map is the
    position map's): w uniform within grasp.init_spread of the home orientation (unit
    4-vector components), P uniform over the joint-4 target range (psi), A random of
    the order of that pressure range over the orientation range."""
    g = cfg.grasp
    o = np.asarray(home_orientation, dtype=float)
    return OrientationMap.uniform(orientation_network_config(cfg), rng,
                                  o - g.init_spread, o + g.init_spread,
                                  *roll_pressure_range(cfg))


# ----------------------------------------------------------------------------- one reach
@dataclass(frozen=True)
class GraspGoal:
    """What a reach aims for: the lights' midpoint ``u`` (x1, y1, x2, y2) px and the
    orientation ``orientation``, the unit 4-vector (dx1, dy1, dx2, dy2) between the
    lights (light 2 minus light 1, ordered by x in each camera, as vision gives it).
    ``separation_px``: the lights' separation at the goal (4-norm over both cameras,
    px), which turns the orientation error into px; None: take the separation seen
    after the coarse move."""

    u: np.ndarray
    orientation: np.ndarray
    separation_px: float | None = None


@dataclass(frozen=True)
class ReachResult:
    """What one :func:`reach` did. Errors are those after the last move (the coarse
    move's when no fine move was needed); px as defined in this module's docstring."""

    reached: bool  # both tolerances met
    position_error_px: float  # max-norm |u_target - v|
    position_error_euclid_px: float
    orientation_error_px: float
    coarse_position_error_px: float
    coarse_orientation_error_px: float
    moves: int  # fine and extra moves after the coarse move
    extra_moves: int
    capped: bool  # stopped at fine.max_moves without meeting both tolerances
    lost: bool  # the lights were lost after a move: the reach is void
    seen: Sighting  # the last sighting with both lights
    pressures_psi: tuple[float, ...]  # the five pressures commanded last, psi
    position_tolerance_px: float
    orientation_tolerance_px: float
    separation_px: float  # the light separation the orientation error used, px
    jacobian_updates: int  # moves either network learnt from
    # for the learning step: the coarse move's rankings, what it sent and saw
    coarse_sent_psi: np.ndarray = field(repr=False, default=None)
    coarse_seen: Sighting | None = field(repr=False, default=None)
    rank_u: Ranking | None = field(repr=False, default=None)
    rank_o: Ranking | None = field(repr=False, default=None)


@dataclass(frozen=True)
class GraspFineTarget:
    """The grasp session's :class:`~softarm_cli.sessions.fine.FineTarget`: joints 1-5,
    reached when the position error is under ``tolerance_px`` and the orientation error
    under ``orientation_tolerance_px``. ``errors`` gives the fine loop the larger of the
    position error and the orientation error scaled to the position tolerance, so the
    loop runs until both are met; ``move_fields`` records the true errors."""

    nets: GraspNetworks
    goal_u: np.ndarray
    goal_o: np.ndarray
    rank_u: Ranking
    rank_o: Ranking
    tolerance_px: float
    orientation_tolerance_px: float
    separation_px: float
    learn_jacobians: bool
    joints: tuple[int, ...] = GRASP_JOINTS
    approach_psi: float = 0.0  # the grasp networks move directly (the paper's)
    approach_s: float = 0.0

    def _orientation_error(self, seen: Sighting) -> float:
        return orientation_error_px(self.goal_o, seen.orientation, self.separation_px)

    def errors(self, seen: Sighting) -> tuple[float, float]:
        pos = error_max_px(self.goal_u, seen.u)
        ori = self._orientation_error(seen) * self.tolerance_px / self.orientation_tolerance_px
        return max(pos, ori), error_euclid_px(self.goal_u, seen.u)

    def correction(self, seen: Sighting) -> np.ndarray:
        dp_pos = self.nets.position.fine(self.goal_u, np.asarray(seen.u, float), self.rank_u)
        dp4 = float(self.nets.orientation.fine(self.goal_o, np.asarray(seen.orientation, float),
                                               self.rank_o)[0])
        return np.r_[dp_pos, dp4, -dp4]

    def learn(self, dp_psi: np.ndarray, before: Sighting, after: Sighting) -> bool:
        if not self.learn_jacobians:
            return False
        du = np.subtract(after.u, before.u)
        do = np.subtract(after.orientation, before.orientation)
        a = self.nets.position.learn_jacobian(self.rank_u, np.asarray(dp_psi[:3]), du)
        b = self.nets.orientation.learn_jacobian(self.rank_o,
                                                 np.asarray(dp_psi[ORIENTATION_JOINT:4]), do)
        return a or b

    def move_fields(self, seen: Sighting) -> dict:
        pos = error_max_px(self.goal_u, seen.u)
        ori = self._orientation_error(seen)
        return {"error_px": pos, "orientation": tuple(map(float, seen.orientation)),
                "orientation_error_px": ori,
                "orientation_tolerance_px": self.orientation_tolerance_px,
                "reached": pos <= self.tolerance_px and ori <= self.orientation_tolerance_px}


def reach(observer: Observer, nets: GraspNetworks, cfg: Config, goal: GraspGoal, *,
          step: int | None = None, learn: bool = False,
          check_stop: Callable[[], None] = lambda: None) -> ReachResult:
    """Reach ``goal`` (position u px and orientation o, see :class:`GraspGoal`) with both
    networks: the coarse move of both (joints 1-3 from the position network, joint 4
    from the orientation network, joint 5 = P4 + P5 of the home posture minus joint 4),
    then fine moves of both until the position error is under tol(step) (eq. 13) and the
    orientation error under the [grasp] tolerance at ``step``, at most
    ``fine.max_moves`` moves. ``step`` None: the evaluation tolerances, at
    EVALUATION_TOLERANCE_STEP (what evaluation and the grasp demo use). ``learn``: the
    Jacobians learn from every move (eq. 11); eq. (10)/(3) are the caller's
    (:meth:`GraspSession.step`). Every move is emitted as a Move (kind "coarse", "fine",
    "extra") with its orientation fields, at the observer's current step. Blocks on the
    arm; ``check_stop`` is called after every move and may raise to abandon the reach.
    Never raises for lost lights: the result says ``lost``."""
    t = EVALUATION_TOLERANCE_STEP if step is None else step
    tol_u = tolerance_px(t, cfg.tolerance)
    tol_o = tolerance_px(t, orientation_tolerance(cfg))
    u = np.asarray(goal.u, dtype=float)
    o = np.asarray(goal.orientation, dtype=float)
    timer = observer.timer
    with timer("learning"):
        rank_u = nets.position.ranking(u)
        rank_o = nets.orientation.ranking(o)
        p_pos = nets.position.coarse(u, rank_u)
        p4 = float(nets.orientation.coarse(o, rank_o)[0])
    before = observer.commanded_joints(GRASP_JOINTS)
    sent = observer.send_joints(GRASP_JOINTS, np.r_[p_pos, p4, pitch_sum_psi(cfg) - p4])
    seen = observer.look("coarse")
    check_stop()
    sep = goal.separation_px
    if not seen.ok:
        return _void(observer, seen, tol_u, tol_o, sep)
    if sep is None:
        sep = light_separation_px(seen)
    c_pos = error_max_px(u, seen.u)
    c_ori = orientation_error_px(o, seen.orientation, sep)
    target = GraspFineTarget(nets, u, o, rank_u, rank_o, tol_u, tol_o, sep, learn)
    _, c_euc = target.errors(seen)
    observer.emit(Move(observer.step, observer.move - 1, observer.arm.now(), "coarse", 0,
                       tuple(map(float, sent)), tuple(map(float, sent - before)),
                       tuple(map(float, seen.u)), c_pos, c_euc, tol_u,
                       c_pos <= tol_u and c_ori <= tol_o, tuple(map(float, seen.orientation)),
                       c_ori, tol_o))
    fine: FineOutcome = fine_loop(observer, cfg.fine, target, seen, check_stop)
    last = fine.seen
    pos = error_max_px(u, last.u)
    ori = orientation_error_px(o, last.orientation, sep)
    return ReachResult(
        reached=(not fine.lost) and pos <= tol_u and ori <= tol_o,
        position_error_px=pos, position_error_euclid_px=error_euclid_px(u, last.u),
        orientation_error_px=ori, coarse_position_error_px=c_pos,
        coarse_orientation_error_px=c_ori, moves=fine.moves, extra_moves=fine.extra_moves,
        capped=fine.capped, lost=fine.lost, seen=last, pressures_psi=tuple(observer.commanded),
        position_tolerance_px=tol_u, orientation_tolerance_px=tol_o, separation_px=sep,
        jacobian_updates=fine.updates, coarse_sent_psi=sent, coarse_seen=seen,
        rank_u=rank_u, rank_o=rank_o)


def _void(observer: Observer, seen: Sighting, tol_u: float, tol_o: float,
          sep: float | None) -> ReachResult:
    nan = math.nan
    return ReachResult(False, nan, nan, nan, nan, nan, 0, 0, False, True, seen,
                       tuple(observer.commanded), tol_u, tol_o,
                       nan if sep is None else sep, 0)


# ----------------------------------------------------------------------------- training
@dataclass(frozen=True)
class GraspTargetDrawn:
    """A grasp target: the lights' u (px) and o (unit 4-vector) at random pressures."""

    goal: GraspGoal
    pressures_psi: np.ndarray  # (5,) sent, psi
    truth: GroundTruth | None


@dataclass
class GraspSession:
    """`softarm grasp train`: learning steps of section IV on both networks (blocks).

    ``nets`` may be None until :meth:`start`, which observes the home posture once and
    builds fresh networks from it. Targets are drawn per step from
    ``target_generator(targets_seed, t)`` like the position session's. With ``learn``
    False and ``evaluation_tolerances`` True it evaluates (:func:`evaluate`)."""

    arm: Arm
    nets: GraspNetworks | None
    cfg: Config
    sink: EventSink
    rng: np.random.Generator
    learn: bool = True
    stop: Callable[[], bool] = lambda: False
    wall: Callable[[], float] = time.perf_counter
    timer: StageTimer = NO_TIMING
    targets_seed: int | None = None  # seeds target_generator(); None: cfg.run.seed
    evaluation_tolerances: bool = False  # tolerances of EVALUATION_TOLERANCE_STEP at every step
    observer: Observer = field(init=False)
    _abandoned_fine: int = field(init=False, default=0)
    _draws: tuple[int, np.random.Generator] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.observer = Observer(self.arm, self.cfg, self.sink, self.timer)
        if self.targets_seed is None:
            self.targets_seed = self.cfg.run.seed

    def _check_stop(self) -> None:
        if self.stop():
            raise Stopped()

    snapshots = True  # the loop snapshots it (when it is given a cadence)

    def start(self) -> bool:
        """Before the first step: the networks (:meth:`networks`). Blocks."""
        self.networks()
        return True

    def note(self, text: str) -> None:
        self.observer.note(text)

    def networks(self) -> GraspNetworks:
        """Fresh networks when there are none: the position one as `softarm train`'s,
        the orientation one around the home posture's orientation (one observation,
        purpose "babble", of step 0). Blocks."""
        if self.nets is not None:
            return self.nets
        pos = build_map(self.cfg, self.rng)
        for _ in range(MAX_TARGET_ATTEMPTS):
            self.observer.send(self.cfg.arm.home_pressure_psi)
            seen = self.observer.look("babble")
            if seen.ok:
                break
        else:
            raise ArmError("the lights are not seen at the home posture; check the cameras")
        self.observer.take_lost()
        self.nets = GraspNetworks(pos, build_orientation_map(self.cfg, self.rng,
                                                                   seen.orientation))
        return self.nets

    def draw_target(self, t: int) -> GraspTargetDrawn:
        """Random pressures on joints 1-3 (targets range) and joint 4 (grasp range), joint
        5 = P4 + P5 of home minus joint 4 (a pure roll, paper IV-B); the lights there
        are the target, emitted as a Target (blocks)."""
        obs = self.observer
        if self._draws is None or self._draws[0] != t:  # a redrawn step draws on
            self._draws = (t, target_generator(self.targets_seed, t))
        rng = self._draws[1]
        for _ in range(MAX_TARGET_ATTEMPTS):
            p = np.r_[draw_pressures(self.cfg, rng), _draw_roll(self.cfg, rng)]
            sent = obs.send_joints(GRASP_JOINTS, p)
            seen = obs.look("target")
            self._check_stop()
            if seen.ok:
                obs.emit(Target(t, obs.move - 1, self.arm.now(), tuple(map(float, sent)),
                                tuple(map(float, seen.u)), tuple(map(float, seen.orientation))))
                goal = GraspGoal(np.asarray(seen.u, float), np.asarray(seen.orientation, float),
                                 light_separation_px(seen))
                return GraspTargetDrawn(goal, sent, obs.last_truth)
        raise ArmError(f"no grasp target with both lights visible in {MAX_TARGET_ATTEMPTS} "
                       "tries; check the cameras and the targets/grasp pressure ranges")

    def step(self, t: int) -> StepSummary | None:
        """One learning step at time t; None when the lights were lost (blocks)."""
        obs, cfg, nets = self.observer, self.cfg, self.networks()
        obs.step = t
        wall0 = self.wall()
        drawn = self.draw_target(t)
        if cfg.targets.start == "random":
            rng = self._draws[1]  # the step's own draws, as the position session's
            obs.send_joints(GRASP_JOINTS, np.r_[draw_pressures(cfg, rng), _draw_roll(cfg, rng)])
            obs.settle()
        r = reach(obs, nets, cfg, drawn.goal, step=None if self.evaluation_tolerances else t,
                  learn=self.learn, check_stop=self._check_stop)
        if r.lost:
            self._abandoned_fine += r.moves
            return None
        lr_u = lr_o = 0.0
        mean_dw = 0.0
        if self.learn:
            with self.timer("learning"):
                g = drawn.goal
                # the pressures actually sent (clipped, quantised) produced what was seen
                stats = nets.position.learn_position(
                    g.u, np.asarray(r.coarse_seen.u, float), r.coarse_sent_psi[:3], r.rank_u, t)
                nets.orientation.learn_position(
                    g.orientation, np.asarray(r.coarse_seen.orientation, float),
                    r.coarse_sent_psi[ORIENTATION_JOINT:4], r.rank_o, t)
                nets.position.update_topology(r.rank_u)
                nets.orientation.update_topology(r.rank_o)
            mean_dw = stats.mean_dw_px
            lr_u = learning_rate(t, cfg.network.gamma)
            lr_o = nets.orientation.time_factor(t)
        summary = self._summary(t, drawn, r, mean_dw, lr_u, lr_o, self.wall() - wall0)
        obs.emit(summary)
        if self.learn:
            obs.emit(NeuralMapEvent(t, obs.move - 1, self.arm.now(),
                                    nets.position.w.astype(np.float32).copy(),
                                    nets.position.edges()))
        return summary

    def _summary(self, t: int, drawn: GraspTargetDrawn, r: ReachResult, mean_dw: float,
                 lr_u: float, lr_o: float, wall_s: float) -> StepSummary:
        truth = self.observer.last_truth
        err_mm = None
        if drawn.truth is not None and truth is not None:
            err_mm = float(np.linalg.norm(np.subtract(truth.gripper_mm, drawn.truth.gripper_mm)))
        lost = self.observer.take_lost()
        abandoned, self._abandoned_fine = self._abandoned_fine, 0
        return StepSummary(
            step=t, move=self.observer.move - 1, t_s=self.arm.now(),
            tolerance_px=r.position_tolerance_px, coarse_error_px=r.coarse_position_error_px,
            final_error_px=r.position_error_px, final_error_euclid_px=r.position_error_euclid_px,
            final_error_mm=err_mm, fine_moves=r.moves, extra_moves=r.extra_moves,
            capped=r.capped, learning_rate=lr_u, jacobian_updates=r.jacobian_updates,
            mean_dw_px=mean_dw, wall_s=wall_s, **lost_fields(lost),
            abandoned_fine_moves=abandoned,
            orientation_tolerance_px=r.orientation_tolerance_px,
            orientation_coarse_error_px=r.coarse_orientation_error_px,
            orientation_error_px=r.orientation_error_px,
            orientation_error_deg=orientation_error_deg(drawn.truth, truth),
            orientation_learning_rate=lr_o)

    def snapshot(self, t_next: int, final: bool) -> None:
        """Emit both networks and the session's random state (resumable at t_next)."""
        arrays = self.networks().to_arrays()
        arrays["session_next_step"] = np.array(t_next)
        arrays["session_rng_state"] = np.array(rng_state_json(self.rng))
        self.observer.emit(NetworkSnapshot(t_next - 1, self.observer.move, self.arm.now(),
                                           arrays, final))


class GraspTrainExperiment(AroundSession):
    """`softarm grasp train` (the ``grasp-train`` experiment): section IV's learning steps
    on fresh position and orientation networks, for ``grasp.steps`` steps."""

    section = "grasp"
    prefix = "grasp"
    workcell = False
    snapshots = True

    def __init__(self, setup: Setup) -> None:
        self.session = GraspSession(setup.arm, None, setup.cfg, setup.sink, setup.rng,
                                    learn=True, stop=setup.stop, timer=setup.timer)

    def start(self) -> bool:
        return self.session.start()


class GraspEvaluateExperiment(GraspTrainExperiment):
    """`softarm evaluate` of a grasp run (the ``grasp-evaluate`` experiment): fresh grasp
    targets (seeded by ``setup.seed``) with the recorded networks, learning frozen, the
    evaluation tolerances."""

    prefix = "evaluate"
    snapshots = False

    def __init__(self, setup: Setup) -> None:
        nets = GraspNetworks.from_arrays(setup.cfg, setup.restore)
        self.session = GraspSession(setup.arm, nets, setup.cfg, setup.sink, setup.rng,
                                    learn=False, stop=setup.stop, targets_seed=setup.seed,
                                    evaluation_tolerances=True, timer=setup.timer)

    def snapshot(self, t_next: int, final: bool) -> None:
        pass

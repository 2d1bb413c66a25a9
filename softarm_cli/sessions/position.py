"""Position control sessions: `softarm train` and `softarm evaluate` (paper section III).

One learning step: random target pressures -> the arm goes there -> its lights are the
target u; (optionally a random posture); the coarse move P̄(u) (eq. 6); fine moves
dP (eq. 8) until the max-norm error is under tol(t) (eq. 13), with an extra move along
the last fine move after every ``fine.extra_after`` misses and a cap; then learning
(eq. 3, 10 after the coarse move, eq. 11 after every fine move). The network never
sees the target's pressures. Evaluation runs the same reach with learning frozen.

Sessions get the arm (the protocol only), the network, the random generator, a wall
clock and an event sink injected; they block until done or until ``stop()`` is true,
which they check after every move.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from softarm_cli.arm.protocol import Arm
from softarm_cli.config import Config
from softarm_cli.control.network import NeuralMap, learning_rate, tolerance_px
from softarm_cli.control.schedules import extra_move, move_kind
from softarm_cli.errors import ArmError
from softarm_cli.record.events import EventSink, Move, NeuralMapEvent
from softarm_cli.record.events import NetworkSnapshot, StepSummary, Target
from softarm_cli.sessions.observe import Eye

MAX_TARGET_ATTEMPTS = 20  # targets whose lights cannot be seen are drawn again


class Stopped(Exception):
    """Raised inside a step when the stop flag was set; the step in progress is dropped."""


@dataclass
class Reach:
    """The outcome of one reach towards a target (coarse move + fine moves)."""

    coarse_error_px: float
    final_error_px: float
    final_error_euclid_px: float
    final_error_mm: float | None
    fine_moves: int
    extra_moves: int
    capped: bool
    jacobian_updates: int
    mean_dw_px: float = 0.0
    failed: bool = False  # the lights were lost during the reach


def _err(u: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    d = u - v
    return float(np.max(np.abs(d))), float(np.linalg.norm(d))


def draw_pressures(cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """Random target pressures of joints 1-3 from the configured range, psi."""
    lo = np.asarray(cfg.targets.pressure_min_psi)
    hi = np.asarray(cfg.targets.pressure_max_psi)
    return rng.uniform(lo, hi)


def initial_network(cfg: Config, rng: np.random.Generator,
                    seen_px: np.ndarray | None = None) -> NeuralMap:
    """A fresh network, P uniform over the target pressure range (psi).

    Without ``seen_px``, w is uniform over the central half of each camera image; with
    target positions already observed ((K, 4) px), w starts at randomly chosen ones
    plus ``network.init_spread_px`` of noise, and the Jacobians' scale follows their
    spread. Only visual positions are used: the network still never sees a pressure."""
    p_lo = np.asarray(cfg.targets.pressure_min_psi)
    p_hi = np.asarray(cfg.targets.pressure_max_psi)
    if seen_px is None:
        w, h = cfg.camera1.width_px, cfg.camera1.height_px
        w2, h2 = cfg.camera2.width_px, cfg.camera2.height_px
        vis_lo = np.array([0.25 * w, 0.25 * h, 0.25 * w2, 0.25 * h2])
        vis_hi = np.array([0.75 * w, 0.75 * h, 0.75 * w2, 0.75 * h2])
        return NeuralMap.initial(cfg.network, rng, vis_lo, vis_hi, p_lo, p_hi)
    seen = np.asarray(seen_px, dtype=float).reshape(-1, 4)
    vis_lo, vis_hi = seen.min(axis=0), seen.max(axis=0)
    vis_hi = np.maximum(vis_hi, vis_lo + 1.0)  # a degenerate sample still gives a box
    net = NeuralMap.initial(cfg.network, rng, vis_lo, vis_hi, p_lo, p_hi)
    pick = rng.integers(len(seen), size=len(net.w))
    net.w[:] = seen[pick] + rng.normal(0.0, cfg.network.init_spread_px, size=net.w.shape)
    return net


@dataclass
class PositionSession:
    """Drives the arm towards targets with a NeuralMap; learns unless ``learn`` is False."""

    arm: Arm
    net: NeuralMap
    cfg: Config
    sink: EventSink
    rng: np.random.Generator
    learn: bool = True
    start: str = "target"  # "target" (paper) or "random"
    stop: Callable[[], bool] = lambda: False
    wall: Callable[[], float] = time.perf_counter
    eye: Eye = field(init=False)

    def __post_init__(self) -> None:
        self.eye = Eye(self.arm, self.cfg, self.sink)

    # ------------------------------------------------------------------ one step
    def _check_stop(self) -> None:
        if self.stop():
            raise Stopped()

    def acquire_target(self) -> tuple[np.ndarray, np.ndarray, object]:
        """Send the arm to random pressures and take its lights as the target (blocks)."""
        for _ in range(MAX_TARGET_ATTEMPTS):
            p_target = draw_pressures(self.cfg, self.rng)
            sent = np.asarray(self.eye.send_position(p_target))
            sighting = self.eye.look("target")
            self._check_stop()
            if sighting.ok:
                return sent, np.asarray(sighting.u, dtype=float), sighting
        raise ArmError(f"no target with both lights visible in {MAX_TARGET_ATTEMPTS} tries; "
                       "check the cameras, lights and targets.pressure_* ranges")

    def observe_targets(self, k: int) -> np.ndarray:
        """Babbling before learning: k random target postures, their u (k, 4) px (blocks).

        Recorded as ordinary target observations (purpose "babble") of step 0."""
        seen = []
        while len(seen) < k:
            self.eye.send_position(draw_pressures(self.cfg, self.rng))
            s = self.eye.look("babble")  # short: not interrupted by the stop flag
            if s.ok:
                seen.append(s.u)
        return np.asarray(seen, dtype=float)

    def step(self, t: int, tolerance_step: int | None = None) -> StepSummary | None:
        """One learning (or evaluation) step at time t; None when the lights were lost.

        ``tolerance_step`` picks tol() at another step (evaluation uses a mature one)."""
        eye, net, cfg = self.eye, self.net, self.cfg
        eye.step = t
        wall0 = self.wall()
        tol = tolerance_px(t if tolerance_step is None else tolerance_step, cfg.tolerance)
        p_target, u, sighting = self.acquire_target()
        truth_target = eye.last_truth
        self.sink.emit(Target(t, eye.move - 1, self.arm.now(), tuple(map(float, p_target)),
                              tuple(map(float, u)), tuple(sighting.orientation)))
        if self.start == "random":
            eye.send_position(draw_pressures(cfg, self.rng))
            self.arm.settle()

        ranking = net.ranking(u)
        p_bar = net.coarse(u, ranking)
        before = np.asarray(eye.commanded[:3])  # the target's or the random posture's
        sent = np.asarray(eye.send_position(p_bar))
        p_coarse = sent.copy()
        s = eye.look("coarse")
        self._check_stop()
        if not s.ok:
            return None
        v = np.asarray(s.u, dtype=float)
        v_coarse = v.copy()
        coarse_err, coarse_euc = _err(u, v)
        self.sink.emit(Move(t, eye.move - 1, self.arm.now(), "coarse", 0, tuple(map(float, sent)),
                            tuple(map(float, sent - before)), tuple(map(float, v)),
                            coarse_err, coarse_euc, tol, coarse_err <= tol))
        err, euc = coarse_err, coarse_euc
        n_fine = n_extra = n_updates = 0
        last_dp = np.zeros(3)
        capped = False
        while err > tol:
            if n_fine >= cfg.fine.max_moves:
                capped = True
                break
            kind = move_kind(n_fine + 1, cfg.fine)
            if kind == "extra":
                dp = extra_move(last_dp, cfg.fine.extra_scale)
                n_extra += 1
            else:
                dp = net.fine(u, v, ranking)
            prev_sent = np.asarray(eye.commanded[:3])
            sent = np.asarray(eye.send_position(prev_sent + dp))
            dp_actual = sent - prev_sent
            s = eye.look(kind)
            n_fine += 1
            if not s.ok:
                self._check_stop()
                return None
            v_new = np.asarray(s.u, dtype=float)
            if self.learn and net.learn_jacobian(ranking, dp_actual, v_new - v):
                n_updates += 1
            if np.any(dp_actual != 0):
                last_dp = dp_actual
            v = v_new
            err, euc = _err(u, v)
            self.sink.emit(Move(t, eye.move - 1, self.arm.now(), kind, n_fine,
                                tuple(map(float, sent)), tuple(map(float, dp_actual)),
                                tuple(map(float, v)), err, euc, tol, err <= tol))
            self._check_stop()

        mean_dw = 0.0
        if self.learn:
            # the pressures actually sent (clipped, quantised) produced v_coarse
            stats = net.learn_position(u, v_coarse, p_coarse, ranking, t)
            mean_dw = stats.mean_dw_px
            net.update_topology(ranking)
        err_mm = None
        truth_final = self.eye.last_truth
        if truth_target is not None and truth_final is not None:
            err_mm = float(np.linalg.norm(np.subtract(truth_final.gripper_mm,
                                                      truth_target.gripper_mm)))
        summary = StepSummary(
            step=t, move=eye.move - 1, t_s=self.arm.now(), tolerance_px=tol,
            coarse_error_px=coarse_err, final_error_px=err, final_error_euclid_px=euc,
            final_error_mm=err_mm, fine_moves=n_fine, extra_moves=n_extra, capped=capped,
            learning_rate=learning_rate(t, cfg.network.gamma) if self.learn else 0.0,
            jacobian_updates=n_updates, mean_dw_px=mean_dw, wall_s=self.wall() - wall0)
        self.sink.emit(summary)
        if self.learn:
            self.sink.emit(NeuralMapEvent(t, eye.move - 1, self.arm.now(),
                                          net.w.astype(np.float32).copy(), net.edges()))
        return summary

    # ------------------------------------------------------------------ snapshots
    def snapshot(self, t_next: int, final: bool) -> None:
        """Emit the network and the session's random state so a run can resume at t_next."""
        arrays = dict(self.net.to_arrays())
        arrays["session_next_step"] = np.array(t_next)
        arrays["session_rng_state"] = np.array(_rng_state_json(self.rng))
        self.sink.emit(NetworkSnapshot(t_next - 1, self.eye.move, self.arm.now(), arrays, final))


def _rng_state_json(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def rng_from_snapshot(arrays: dict) -> np.random.Generator:
    """The session's random generator exactly as it was at the snapshot."""
    state = json.loads(str(arrays["session_rng_state"]))
    bitgen = getattr(np.random, state["bit_generator"])()
    bitgen.state = state
    return np.random.Generator(bitgen)


@dataclass
class TrainOutcome:
    first_step: int
    next_step: int  # the step a resume would start at
    summaries: list[StepSummary]
    interrupted: bool
    lost: int  # steps abandoned because the lights were lost


def train(session: PositionSession, first_step: int, last_step: int,
          on_step: Callable[[StepSummary], None] | None = None) -> TrainOutcome:
    """Run learning steps first_step .. last_step - 1 (blocks). Snapshots every
    run.snapshot_every steps and a final one, also when stopped."""
    cfg = session.cfg
    summaries: list[StepSummary] = []
    t = first_step
    lost = 0
    interrupted = False
    try:
        while t < last_step:
            try:
                s = session.step(t)
            except Stopped:
                interrupted = True
                break
            if s is None:
                lost += 1
                session.eye.note(f"step {t}: the lights were lost during the reach; "
                                 "drawing a new target for the same step")
                if lost > 10 * (t - first_step + 1) + 50:
                    raise ArmError("the lights are lost on most reaches; check the cameras "
                                   "and the target range")
                continue
            summaries.append(s)
            if on_step is not None:
                on_step(s)
            t += 1
            if (t - first_step) % cfg.run.snapshot_every == 0 and t < last_step:
                session.snapshot(t, final=False)
            if session.stop():
                interrupted = True
                break
    finally:
        session.snapshot(t, final=True)
    return TrainOutcome(first_step, t, summaries, interrupted, lost)


def evaluate(session: PositionSession, targets: int,
             on_step: Callable[[StepSummary], None] | None = None,
             warm_up: int = 0, rest_s: float = 0.0) -> list[StepSummary]:
    """Reach ``targets`` fresh targets with learning frozen (blocks); returns their summaries.

    The tolerance is that of a mature network (tol at a step far beyond the schedule).
    ``warm_up`` targets are reached first and not counted (the tubes warm with use, as
    they did during training); then the arm holds its pressures for ``rest_s`` seconds
    (the paper's one-hour pause: the tubes cool and creep). Steps are numbered on from
    the warm-up, so the recorded events stay in order."""
    assert not session.learn
    mature = 10_000
    lost = 0
    done: list[StepSummary] = []
    total = warm_up + targets
    while len(done) < total:
        if len(done) == warm_up and rest_s > 0:
            session.eye.step = len(done)  # the pause belongs to the first measured step
            session.eye.note(f"resting {rest_s:g} s before the measured targets", "info")
            session.arm.rest(rest_s)
            rest_s = 0.0
        try:
            s = session.step(len(done), tolerance_step=mature)
        except Stopped:
            break
        if s is None:
            lost += 1
            if lost > 10 * total + 50:
                raise ArmError("the lights are lost on most reaches; check the cameras")
            continue
        done.append(s)
        if on_step is not None:
            on_step(s)
        if session.stop():
            break
    return done[warm_up:]

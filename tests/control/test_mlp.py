"""The mlp kind (direct inverse modelling, the paper's section III-C): its fine-move
Jacobian is the network's own derivative, its snapshot carries Adam's state so a resumed
run learns on bit for bit, it keeps the pure checks of `softarm check controller`, it
learns on the real simulated arm, and what it is trained on never holds a target's
pressures (a test that fails when they are handed to it)."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_cli import check
from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config
from softarm_cli.control.controller import limit_step, within_box
from softarm_cli.control.mlp import MLPController
from softarm_cli.controllers import controller_from_arrays, new_controller
from softarm_cli.errors import ControllerError
from softarm_cli.record.events import ListSink, Target
from softarm_cli.sessions.position import PositionSession, train


def _cfg(*sets: str):
    return load_config(None, ["controller.kind=mlp", *sets])


def _taught(cfg, pairs: int = 30, seed: int = 3) -> MLPController:
    """An mlp controller after ``pairs`` pairs of a smooth made-up plant."""
    ctrl = new_controller(cfg, np.random.default_rng(seed))
    g = np.random.default_rng(11)
    for _ in range(pairs):
        P = g.uniform(5.0, 25.0, 3)
        ctrl.learn(np.array([200.0, 150.0, 220.0, 160.0]) + 8.0 * np.r_[P, P[0]], P)
    return ctrl


@pytest.mark.parametrize("activation", ["tanh", "relu", "logistic"])
def test_the_fine_move_jacobian_is_the_networks_own_derivative(activation):
    cfg = _cfg(f'controller.settings.activation="{activation}"', "controller.settings.layers=2",
               "controller.settings.hidden=8")
    ctrl = _taught(cfg, 10)
    u = np.array([310.0, 230.0, 300.0, 250.0])
    P, J = ctrl.predict(u)
    # the forward pass is MLPRegressor's own (the network maps normalised u to normalised P)
    x = ((u - ctrl._u_half) / ctrl._u_half)[None, :]
    np.testing.assert_allclose(P, ctrl._p_mid + ctrl._p_half * ctrl.net.predict(x)[0],
                               rtol=1e-12, atol=1e-12)
    h = 1e-4  # central differences, px
    numeric = np.stack([(ctrl.predict(u + h * e)[0] - ctrl.predict(u - h * e)[0]) / (2 * h)
                        for e in np.eye(4)], axis=1)
    np.testing.assert_allclose(J, numeric, rtol=1e-5, atol=1e-9)
    # the fine move is gain * J(v) (u - v) at the lights seen, inside the trust region
    reach = ctrl.coarse(u)
    v = u + np.array([0.5, -0.3, 0.2, 0.1])
    reach.started(reach.pressures_psi, v, learn=False)
    step = reach.correction(v)
    expected = within_box(cfg, reach.pressures_psi,
                          limit_step(ctrl.gain * ctrl.predict(v)[1] @ (u - v),
                                     ctrl.max_step))
    np.testing.assert_allclose(step, expected, rtol=1e-12, atol=1e-12)
    assert np.any(step != 0)


def test_the_snapshot_keeps_adams_state_and_the_resumed_controller_learns_the_same():
    cfg = _cfg()
    ctrl = _taught(cfg)
    again = controller_from_arrays(cfg, {k: np.copy(v) for k, v in ctrl.to_arrays().items()})
    assert again.net._optimizer.t == ctrl.net._optimizer.t > 0
    g = np.random.default_rng(5)
    for _ in range(10):
        u, P = g.uniform(150, 450, 4), g.uniform(5, 25, 3)
        ctrl.learn(u, P)
        again.learn(u, P)
    a, b = ctrl.to_arrays(), again.to_arrays()
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # another size of network, or another kind's snapshot, is refused in one line
    with pytest.raises(ControllerError, match="does not fit"):
        controller_from_arrays(_cfg("controller.settings.hidden=16"), a)
    with pytest.raises(ControllerError, match="lacks"):
        controller_from_arrays(cfg, {"J": np.zeros((3, 4))})


def test_mlp_passes_the_pure_checks():
    kind, cfg = MLPController, _cfg("tolerance.amplitude_px=0", "tolerance.floor_px=3.0")
    for line in (check.check_determinism(kind, cfg), check.check_snapshot(kind, cfg),
                 check.check_no_io(kind, cfg)):
        assert line.ok, (line.name, line.detail)


def _trained_on(ctrl: MLPController) -> list[np.ndarray]:
    """Spy on partial_fit: every batch's pressures (psi) the network is trained on."""
    seen: list[np.ndarray] = []
    fit = ctrl.net.partial_fit

    def spy(X, Y):
        seen.append(ctrl._p_mid + ctrl._p_half * np.asarray(Y))
        return fit(X, Y)

    ctrl.net.partial_fit = spy
    return seen


def _leaks(trained: list[np.ndarray], targets: list[np.ndarray]) -> int:
    rows = np.concatenate(trained) if trained else np.zeros((0, 3))
    return sum(int(np.any(np.all(np.abs(rows - p) < 1e-9, axis=1))) for p in targets)


class _LeakySession(PositionSession):
    """A session that breaks the paper's rule: it tells the controller the coarse move
    sent the target's own pressures."""

    def step(self, t):
        inner = self.controller.coarse

        def coarse(u):
            reach = inner(u)
            target = [e for e in self.sink.events if isinstance(e, Target)][-1]
            started = reach.started
            reach.started = lambda sent, v, learn: started(
                np.asarray(target.pressures_psi[:3], dtype=float), v, learn)
            return reach

        self.controller.coarse = coarse
        try:
            return super().step(t)
        finally:
            del self.controller.coarse


@pytest.mark.slow
@pytest.mark.parametrize("session_cls", [PositionSession, _LeakySession])
def test_the_network_is_never_trained_on_a_targets_pressures(session_cls):
    # a short real run with fine moves; the pairs of every partial_fit against the
    # targets' pressures: none for the real session, and the check sees a leaky one
    cfg = _cfg("tolerance.amplitude_px=0", "tolerance.floor_px=3.0", "fine.max_moves=3")
    rng = np.random.default_rng(2)
    arm = SimArm(cfg, seed=2)
    sink = ListSink()
    ctrl = new_controller(cfg, rng)
    trained = _trained_on(ctrl)
    try:
        train(session_cls(arm, ctrl, cfg, sink, rng), 0, 6)
    finally:
        arm.close()
    targets = [np.asarray(e.pressures_psi[:3], dtype=float) for e in sink.events
               if isinstance(e, Target)]
    assert len(targets) >= 6 and len(trained) > 12  # coarse and fine pairs were learnt
    if session_cls is PositionSession:
        assert _leaks(trained, targets) == 0
    else:
        assert _leaks(trained, targets) >= 5


@pytest.mark.slow
def test_mlp_learns_the_coarse_move_on_the_simulated_arm():
    # the paper's tolerance schedule (no fine moves this early), 50 learning steps, then
    # the same targets of steps 30-49 (targets are drawn per step) reached by the same
    # fresh controller with learning off: the coarse error learning bought
    cfg = _cfg()

    def coarse_errors(learn: bool, steps: range) -> list[float]:
        rng = np.random.default_rng(4)
        arm = SimArm(cfg, seed=4)
        try:
            session = PositionSession(arm, new_controller(cfg, rng), cfg, ListSink(), rng,
                                      learn=learn)
            if learn:
                done = train(session, 0, steps.stop).summaries
            else:
                done = [s for s in (session.step(t) for t in steps) if s is not None]
        finally:
            arm.close()
        return [s.coarse_error_px for s in done if s.step in steps]

    learnt = coarse_errors(True, range(30, 50))
    never = coarse_errors(False, range(30, 50))
    assert len(learnt) >= 18 and len(never) >= 18  # a reach that lost the lights has none
    # measured at seed 4: 11.6 px against 79.5 px
    assert np.median(learnt) < 0.5 * np.median(never), (np.median(learnt), np.median(never))

"""The learning rules of the controllers behind controller.kind, on small hand-computed
cases: Broyden's rule, the broyden controller's first coarse move (the rest of broyden's
rules: test_broyden.py), the table's locally weighted fit and its capped memory, and neural-map+'s learning-rate
floor, annealed neighbourhood and secant fine moves."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm_cli.config import load_config
from softarm_cli.control.controller import secant_update
from softarm_cli.controllers import new_controller
from softarm_cli.control.neural import MapController, PlusMap
from softarm_cli.control.table import MIN_PAIRS, TableController
from softarm_cli.errors import ConfigError


def _cfg(*sets: str):
    return load_config(None, list(sets))


# ------------------------------------------------------------------ Broyden's rule
def test_broyden_rule_makes_the_jacobian_map_the_observed_change():
    J = np.zeros((3, 4))
    # dv along the first coordinate: only that column learns, dP / |dv|
    assert secant_update(J, np.array([1.0, 2.0, 3.0]), np.array([2.0, 0, 0, 0]), 1.0, 0.3)
    np.testing.assert_allclose(J[:, 0], [0.5, 1.0, 1.5])
    np.testing.assert_allclose(J[:, 1:], 0.0)
    # a second step along another direction keeps what the first taught (orthogonal dv)
    dv = np.array([0.0, 0.0, 4.0, 0.0])
    assert secant_update(J, np.array([4.0, 0.0, -4.0]), dv, 1.0, 0.3)
    np.testing.assert_allclose(J @ dv, [4.0, 0.0, -4.0])
    np.testing.assert_allclose(J[:, 0], [0.5, 1.0, 1.5])


def test_broyden_rule_rate_and_skips():
    J = np.ones((3, 4))
    dv = np.array([1.0, 1.0, 0.0, 0.0])  # J dv = 2 in every row; |dv|^2 = 2
    assert secant_update(J, np.array([4.0, 2.0, 0.0]), dv, 0.5, 0.3)
    # J += 0.5 (dP - J dv) dv^T / 2: rows change by 0.5, 0, -0.5 in columns 0 and 1
    np.testing.assert_allclose(J[:, 0], [1.5, 1.0, 0.5])
    np.testing.assert_allclose(J[:, 2:], 1.0)
    before = J.copy()
    assert not secant_update(J, np.ones(3), np.array([0.1, 0, 0, 0]), 1.0, 0.3)  # |dv| < min
    assert not secant_update(J, np.array([np.nan, 0, 0]), np.ones(4), 1.0, 0.3)
    np.testing.assert_array_equal(J, before)


# broyden's own rules (probes, trust region, reset, regions): tests/control/test_broyden.py
def test_a_fresh_broyden_controller_first_sends_the_middle_of_the_target_range():
    cfg = _cfg("controller.kind=broyden")
    ctrl = new_controller(cfg, np.random.default_rng(0))
    mid = 0.5 * (np.array(cfg.targets.pressure_min_psi) + np.array(cfg.targets.pressure_max_psi))
    np.testing.assert_allclose(ctrl.coarse(np.array([300.0, 200, 300, 200])).pressures_psi, mid)


# ------------------------------------------------------------------ table (LWR)
B_TRUE = np.array([[0.1, 0.0, 0.2, 0.0], [0.0, -0.3, 0.0, 0.1], [0.05, 0.05, 0.05, 0.05]])


def _linear(u: np.ndarray) -> np.ndarray:
    return np.array([20.0, 30.0, 40.0]) + B_TRUE @ u


def test_table_fit_recovers_a_linear_plant_exactly():
    cfg = _cfg("controller.kind=table", "controller.settings.ridge=0",
               "controller.settings.neighbours=12")
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    rng = np.random.default_rng(2)
    for u in rng.uniform(100, 140, size=(30, 4)):
        assert ctrl.store(u, _linear(u))
    target = np.array([120.0, 118, 125, 121])
    a, B = ctrl.fit(target)
    np.testing.assert_allclose(a, _linear(target), atol=1e-6)
    np.testing.assert_allclose(B, B_TRUE, atol=1e-6)


def test_table_ridge_pulls_a_thin_fit_towards_the_prior_jacobian():
    cfg = _cfg("controller.kind=table", "controller.settings.ridge=1e6")
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    # too few pairs: the middle of the target range and the prior
    a, B = ctrl.fit(np.zeros(4))
    np.testing.assert_allclose(a, 0.5 * (np.array(cfg.targets.pressure_min_psi)
                                         + np.array(cfg.targets.pressure_max_psi)))
    np.testing.assert_array_equal(B, ctrl.prior)
    # all pairs at one posture (collinear): the slope is the prior's, the level theirs
    for i in range(MIN_PAIRS + 2):
        ctrl.store(np.array([100.0, 100, 100, 100]) + 1e-3 * i, np.array([30.0, 35, 50]))
    a, B = ctrl.fit(np.array([100.0, 100, 100, 100]))
    np.testing.assert_allclose(B, ctrl.prior, rtol=1e-3)
    np.testing.assert_allclose(a, [30.0, 35, 50], atol=1e-2)


def test_table_memory_is_capped_and_overwrites_the_oldest():
    cfg = _cfg("controller.kind=table", "controller.settings.memory=10")
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    for i in range(12):
        ctrl.store(np.full(4, float(i)), np.full(3, float(i)))
    assert ctrl.size == 10 and ctrl.next_slot == 2
    assert sorted(ctrl.mem_u[:, 0].tolist()) == [float(i) for i in range(2, 12)]
    assert not ctrl.store(np.full(4, np.nan), np.zeros(3))
    again = TableController.from_arrays(cfg, ctrl.to_arrays())
    np.testing.assert_array_equal(again.mem_u, ctrl.mem_u)
    assert again.next_slot == 2


def test_table_stores_the_pressures_the_reach_sent():
    cfg = _cfg("controller.kind=table")
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    reach = ctrl.coarse(np.array([300.0, 200, 300, 200]))
    reach.started(np.array([30.0, 40, 50]), np.array([310.0, 205, 290, 200]), learn=True)
    reach.moved(np.array([1.0, -2, 0.5]), np.array([310.0, 205, 290, 200]),
                np.array([305.0, 203, 295, 200]), learn=True)
    assert ctrl.size == 2
    np.testing.assert_allclose(ctrl.mem_P[:2], [[30.0, 40, 50], [31.0, 38, 50.5]])
    np.testing.assert_allclose(ctrl.mem_u[1], [305.0, 203, 295, 200])
    reach.moved(np.array([1.0, 0, 0]), np.array([305.0, 203, 295, 200]),
                np.array([306.0, 203, 295, 200]), learn=False)
    assert ctrl.size == 2  # frozen: nothing stored


# ------------------------------------------------------------------ neural-map+
def test_plus_rate_floor_and_annealed_scales():
    cfg = _cfg("controller.kind=neural-map+", "controller.settings.rate_floor=0.05",
               "controller.settings.anneal_from=0", "controller.settings.anneal_steps=400",
               "controller.settings.sigma_end=1.25")
    ctrl = new_controller(cfg, np.random.default_rng(0))
    net = ctrl.net
    assert isinstance(net, PlusMap)
    assert net.time_factor(0) == 1.0
    assert net.time_factor(1500) == 0.05  # e^{-sqrt(1500)/9} = 0.013 is below the floor
    assert net.time_factor(100) == pytest.approx(math.exp(-10 / 9))
    # sigma 5 -> 1.25 geometrically: sqrt(5 * 1.25) = 2.5 halfway, 1.25 from step 400 on
    for t, sigma in ((0, 5.0), (200, 2.5), (400, 1.25), (900, 1.25)):
        net.anneal(t)
        assert net._neigh[1] / net._neigh[0] == pytest.approx(math.exp(-1 / sigma))
        # the averaging scale (alpha_scale = 5 = sigma) shrinks by the same factor
        assert net._alpha[1] / net._alpha[0] == pytest.approx(math.exp(-1 / sigma))
    # a late start: the paper's scale until plus_anneal_from, then the same schedule
    late = new_controller(_cfg("controller.kind=neural-map+",
                                   "controller.settings.anneal_from=300",
                                   "controller.settings.anneal_steps=400",
                                   "controller.settings.sigma_end=1.25"), np.random.default_rng(0))
    for t, sigma in ((300, 5.0), (500, 2.5), (700, 1.25)):
        late.net.anneal(t)
        assert late.net._neigh[1] / late.net._neigh[0] == pytest.approx(math.exp(-1 / sigma))
    # the annealed step survives a snapshot
    again = type(ctrl).from_arrays(cfg, ctrl.to_arrays())
    assert again.net.annealed_to == 900 and again.net.n_update == net.n_update


def test_plus_secant_fine_moves_follow_what_the_last_move_did():
    cfg = _cfg("controller.kind=neural-map+", "controller.settings.secant=true")
    ctrl = new_controller(cfg, np.random.default_rng(0))
    u = ctrl.net.w[0].copy()
    reach = ctrl.coarse(u)
    np.testing.assert_allclose(reach.jacobian, ctrl.net.mean_jacobian(reach.ranking))
    dP, dv = np.array([1.0, -0.5, 0.25]), np.array([3.0, -1.0, 2.0, 0.5])
    reach.moved(dP, u, u + dv, learn=False)
    np.testing.assert_allclose(reach.jacobian @ dv, dP)  # the secant through the move
    v = u + np.array([1.0, 2.0, -1.0, 0.0])
    np.testing.assert_allclose(reach.correction(v), reach.jacobian @ (u - v))
    # off: eq. (8) over the map
    off = _cfg("controller.kind=neural-map+", "controller.settings.secant=false")
    ctrl2 = new_controller(off, np.random.default_rng(0))
    reach2 = ctrl2.coarse(u)
    assert reach2.jacobian is None
    np.testing.assert_allclose(reach2.correction(v), ctrl2.net.fine(u, v, reach2.ranking))


def test_neural_map_kind_is_the_papers_map_unchanged():
    cfg = _cfg()
    ctrl = new_controller(cfg, np.random.default_rng(0))
    assert type(ctrl.net).__name__ == "NeuralMap" and not ctrl.secant
    assert ctrl.learning_rate(1500) == pytest.approx(math.exp(-math.sqrt(1500) / 9))
    u = ctrl.net.w[3] + 2.0
    reach = ctrl.coarse(u)
    np.testing.assert_array_equal(reach.pressures_psi, ctrl.net.coarse(u, reach.ranking))
    assert "plus_annealed_to" not in ctrl.to_arrays()


def test_eq_11s_epsilon_is_one_key_for_both_maps_and_the_old_one_is_migrated():
    dP, dv = np.array([1.0, -0.5, 0.25]), np.array([3.0, -1.0, 2.0, 0.5])
    changes = {}
    cases = {("neural-map", "new 0.3"): ["network.epsilon=0.3"],
             ("neural-map+", "new 0.3"): ["network.epsilon=0.3"],
             # a config of before: neural-map+ had its own key, 0 meaning network.epsilon
             ("neural-map+", "old 0.3"): ["controller.plus_jacobian_rate=0.3"],
             ("neural-map+", "old 0"): ["controller.plus_jacobian_rate=0"],
             ("neural-map", "old 0.3"): ["controller.plus_jacobian_rate=0.3"]}
    for (kind, case), sets in cases.items():
        cfg = _cfg(f"controller.kind={kind}", *sets)
        ctrl = new_controller(cfg, np.random.default_rng(0))
        u = ctrl.net.w[0].copy()
        reach = ctrl.coarse(u)
        A0 = ctrl.net.A[reach.ranking.indices[0]].copy()
        assert reach.moved(dP, u, u + dv, learn=True)
        A1 = ctrl.net.A[reach.ranking.indices[0]]
        # the winner (neighbourhood weight 1): A += eps (dP - A dv) dv^T / |dv|^2, by hand
        for eps in (0.1, 0.3):
            if np.allclose(A1, A0 + eps * np.outer(dP - A0 @ dv, dv) / (dv @ dv)):
                changes[kind, case] = eps
    # the old key served neural-map+ only: the paper's map ignored it (it is dropped)
    assert changes == {("neural-map", "new 0.3"): 0.3, ("neural-map+", "new 0.3"): 0.3,
                       ("neural-map+", "old 0.3"): 0.3, ("neural-map+", "old 0"): 0.1,
                       ("neural-map", "old 0.3"): 0.1}


def test_neural_map_plus_old_approach_keys_become_the_moves():
    # the approach was neural-map+'s own setting; it is [approach] now, for every kind
    from softarm_cli.config import migrate

    data = {"controller": {"kind": "neural-map+",
                           "settings": {"approach_psi": 12.0, "approach_s": 0.3,
                                        "rate_floor": 0.1}}}
    notes = migrate(data)
    assert data == {"controller": {"kind": "neural-map+", "settings": {"rate_floor": 0.1}},
                    "approach": {"below_psi": 12.0, "hold_s": 0.3}}
    assert notes == ["controller.settings.approach_psi is now approach.below_psi",
                     "controller.settings.approach_s is now approach.hold_s"]
    cfg = _cfg("controller.kind=neural-map+", "controller.settings.approach_psi=12")
    assert cfg.approach.below_psi == 12.0 and cfg.approach.hold_s == 0.25
    # the new form, given too, wins
    both = {"controller": {"kind": "neural-map+", "settings": {"approach_psi": 12.0}},
            "approach": {"below_psi": 4.0}}
    assert migrate(both) == ["controller.settings.approach_psi is dropped "
                             "(approach.below_psi is given)"]
    assert both["approach"] == {"below_psi": 4.0}
    # another kind never had the key: it stays an unknown setting
    with pytest.raises(ConfigError, match="approach_psi"):
        _cfg("controller.kind=table", "controller.settings.approach_psi=12")


# ------------------------------------------- neural-map+: eq. (10) from the last posture
def _reach_and_learn(learn_from: str):
    """One reach (coarse move and two fine moves, Jacobians frozen) of neural-map+ with
    ``learn_from``, then eq. (10); returns its map and the map eq. (10) makes by hand
    from the coarse and from the last posture."""
    cfg = _cfg("controller.kind=neural-map+", f"controller.settings.learn_from={learn_from}")
    ctrl = new_controller(cfg, np.random.default_rng(4))
    by_hand = {k: PlusMap.from_arrays(cfg.network, ctrl.to_arrays()) for k in ("coarse", "final")}
    u = ctrl.net.w[0] + 3.0
    reach = ctrl.coarse(u)
    sent, v0 = reach.pressures_psi + 0.5, u + np.array([4.0, -2.0, 1.0, 3.0])
    reach.started(sent, v0, learn=False)
    dP1, dP2 = np.array([1.0, -0.5, 0.25]), np.array([-0.25, 0.0, 0.5])
    v1, v2 = u + 1.5, u + 0.4
    reach.moved(dP1, v0, v1, learn=False)
    reach.moved(dP2, v1, v2, learn=False)
    ctrl.finish(reach, 10, learn=True)
    anchors = {"coarse": (v0, sent), "final": (v2, sent + dP1 + dP2)}
    for k, net in by_hand.items():
        net.learn_position(u, *anchors[k], net.ranking(u), 10)
    return ctrl.net, by_hand


def test_eq10_learns_from_the_posture_learn_from_names():
    """With learn_from = "final" eq. (10) takes the reach's last posture (the pressures
    sent, the lights seen) in place of the coarse move's: the same rule, another
    (v, P_bar); the default is the paper's."""
    assert _cfg("controller.kind=neural-map+").controller.settings.learn_from == "coarse"
    for learn_from in ("coarse", "final"):
        net, by_hand = _reach_and_learn(learn_from)
        np.testing.assert_allclose(net.P, by_hand[learn_from].P)
        np.testing.assert_allclose(net.w, by_hand[learn_from].w)
    assert not np.allclose(by_hand["coarse"].P, by_hand["final"].P)  # the anchors differ

"""broyden's rules on hand-computed cases (a known linear plant, no arm): the exploratory
initialisation, the trust region, the reset after error-growing moves, the regions'
lookup and the snapshot."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_cli import check
from softarm_cli.config import load_config
from softarm_cli.errors import ControllerError
from softarm_cli.control.broyden import (ESTIMATED, REESTIMATE, UNVISITED, BroydenController,
                                         adapt_trust, forward_update, region_of)

# a forward Jacobian (px/psi) with orthogonal columns, so its pseudo-inverse is by hand:
# row j of pinv(M) is column j / |column j|^2
M_TRUE = np.array([[2.0, 0.0, 0.0],
                   [0.0, 1.0, 0.0],
                   [0.0, 0.0, 4.0],
                   [0.0, 1.0, 0.0]])
J_TRUE = np.array([[0.5, 0.0, 0.0, 0.0],     # (2, 0, 0, 0) / 4
                   [0.0, 0.5, 0.0, 0.5],     # (0, 1, 0, 1) / 2
                   [0.0, 0.0, 0.25, 0.0]])   # (0, 0, 4, 0) / 16
V0 = np.array([300.0, 250.0, 320.0, 240.0])
P0 = np.array([46.0, 30.0, 50.0])  # joint 1 is 1 psi under its box top (47): probed down


def _cfg(*sets: str):
    return load_config(None, ["controller.kind=broyden", *sets])


def _plant(p: np.ndarray) -> np.ndarray:
    return V0 + M_TRUE @ (np.asarray(p, dtype=float) - P0)


def _explored(cfg, u):
    """A fresh controller and a reach for ``u`` that has made its three probes on the
    linear plant from P0; returns (controller, reach, p, v, probes)."""
    ctrl = BroydenController.initial(cfg, np.random.default_rng(0))
    reach = ctrl.coarse(u)
    p, v = P0.copy(), _plant(P0)
    reach.started(p, v, learn=True)
    probes = []
    for _ in range(3):
        dP = reach.correction(v)
        probes.append(dP)
        v2 = _plant(p + dP)
        assert reach.moved(dP, v, v2, learn=True)  # each probe learnt (a column of M)
        p, v = p + dP, v2
    return ctrl, reach, p, v, probes


def test_the_jacobian_is_first_estimated_by_one_probe_per_joint():
    cfg = _cfg("controller.settings.explore_psi=2")
    # the probes take the lights to V0 + M (-2, 2, 2) = V0 + (-4, 2, 8, 2); u is (3, 1, 2, 1)
    # beyond, one step of J (3, 1, 2, 1) = (1.5, 1, 0.5) psi away
    u = V0 + np.array([-1.0, 3.0, 10.0, 3.0])
    ctrl, reach, p, v, probes = _explored(cfg, u)
    # orthogonal probes, one joint each, explore_psi psi; joint 1 down (up would leave
    # the target box at 47 psi), joints 2 and 3 up
    np.testing.assert_array_equal(np.array(probes), [[-2.0, 0, 0], [0, 2.0, 0], [0, 0, 2.0]])
    lo, hi = cfg.targets.pressure_min_psi, cfg.targets.pressure_max_psi
    for k in range(1, 4):
        q = P0 + np.sum(probes[:k], axis=0)
        assert np.all(q >= lo) and np.all(q <= hi)
    # they count: three probes, the cell estimated, its M the plant's, J its pseudo-inverse
    assert ctrl.probes == 3 and ctrl.updates == 0
    assert ctrl.cell_state[0] == ESTIMATED
    np.testing.assert_allclose(ctrl.M[0], M_TRUE)
    np.testing.assert_allclose(np.linalg.pinv(ctrl.M[0]), J_TRUE)
    # the next correction is the least-squares step J (u - v), within the trust radius
    step = reach.correction(v)
    np.testing.assert_allclose(step, [1.5, 1.0, 0.5])
    assert np.max(np.abs(step)) <= cfg.controller.settings.trust_psi
    np.testing.assert_allclose(_plant(p + step), u)  # the plant is linear: it lands


def test_a_probe_whose_lights_did_not_move_is_made_again_the_same_way():
    cfg = _cfg("controller.settings.explore_psi=2")
    ctrl = BroydenController.initial(cfg, np.random.default_rng(0))
    reach = ctrl.coarse(V0)
    p = np.array([45.5, 30.0, 50.0])  # joint 1: up does not fit (47.5 > 47): down
    reach.started(p, V0, learn=True)
    dP = reach.correction(V0 + 9.0)
    np.testing.assert_array_equal(dP, [-2.0, 0, 0])
    assert not reach.moved(dP, V0, V0 + 0.1, learn=True)  # the play took it up
    p = p + dP  # 43.5: up would fit now, but the probe goes on down through the play
    np.testing.assert_array_equal(reach.correction(V0 + 9.0), [-2.0, 0, 0])
    assert ctrl.probes == 1 and ctrl.probe_next == 0


def test_without_exploration_it_starts_from_a_random_jacobian_and_never_probes():
    cfg = _cfg("controller.settings.explore=false")
    a = BroydenController.initial(cfg, np.random.default_rng(3))
    b = BroydenController.initial(cfg, np.random.default_rng(4))
    assert a.cell_state[0] == ESTIMATED and not np.array_equal(a.M, b.M)
    assert a.probe_joint(P0) is None
    fresh = BroydenController.initial(_cfg(), np.random.default_rng(3))
    assert fresh.cell_state[0] == UNVISITED and fresh.probe_joint(P0) == 0
    np.testing.assert_array_equal(fresh.M, 0.0)


@pytest.mark.parametrize("radius, before, after, want", [
    (3.0, 10.0, 8.0, 4.5),    # error fell: x 1.5
    (8.0, 10.0, 8.0, 10.0),   # 12 capped at the max, 10
    (3.0, 8.0, 10.0, 1.5),    # error grew: x 0.5
    (0.4, 8.0, 10.0, 0.25),   # 0.2 held at the min, 0.25
    (3.0, 8.0, 8.0, 3.0),     # unchanged
    (3.0, 8.0, np.nan, 3.0),  # nothing to judge
])
def test_trust_region_rule(radius, before, after, want):
    assert adapt_trust(radius, before, after, 1.5, 0.5, 0.25, 10.0) == pytest.approx(want)


def test_the_trust_radius_follows_the_fine_moves_errors():
    cfg = _cfg("controller.settings.trust_psi=1", "controller.settings.trust_grow=2",
               "controller.settings.trust_shrink=0.5", "controller.settings.reset_after=0")
    u = V0 + np.array([30.0, 10.0, 20.0, 10.0])  # far: steps are cut to the radius
    ctrl, reach, p, v, _ = _explored(cfg, u)
    assert ctrl.trust == 1.0
    dP = reach.correction(v)
    assert np.max(np.abs(dP)) == pytest.approx(1.0)
    reach.moved(dP, v, _plant(p + dP), learn=True)  # closer: grows to 2
    p, v = p + dP, _plant(p + dP)
    assert ctrl.trust == 2.0
    dP = reach.correction(v)
    assert np.max(np.abs(dP)) == pytest.approx(2.0)
    reach.moved(dP, v, v - 5.0, learn=True)  # the lights went further off: back to 1
    assert ctrl.trust == 1.0
    # an extra move (moved() with no correction before it) leaves the radius alone
    reach.moved(np.array([0.1, 0, 0]), v, v - 50.0, learn=True)
    assert ctrl.trust == 1.0


def test_reset_after_exactly_reset_after_growing_moves():
    cfg = _cfg("controller.settings.reset_after=3")
    u = V0 + np.array([3.0, 1.0, 2.0, 1.0])
    ctrl, reach, p, v, _ = _explored(cfg, u)

    def growing_move():
        nonlocal v
        dP = reach.correction(v)
        worse = v - 1.0 - np.max(np.abs(u - v))  # every light 1 px further than before
        reach.moved(dP, v, worse, learn=True)
        v = worse

    growing_move()
    growing_move()
    # a move that reduces the error starts the count again
    dP = reach.correction(v)
    better = v + 0.5 * (u - v)
    reach.moved(dP, v, better, learn=True)
    v = better
    assert ctrl.growing == 0 and ctrl.resets == 0
    growing_move()
    growing_move()
    assert ctrl.resets == 0 and ctrl.cell_state[0] == ESTIMATED and ctrl.growing == 2
    growing_move()  # the third in a row
    assert ctrl.resets == 1 and ctrl.cell_state[0] == REESTIMATE and ctrl.growing == 0
    assert ctrl.trust == cfg.controller.settings.trust_psi
    # the next fine move is a probe again, joint 1 first
    dP = reach.correction(v)
    assert np.count_nonzero(dP) == 1 and abs(dP[0]) == cfg.controller.settings.explore_psi


def test_frozen_it_neither_probes_nor_resets():
    cfg = _cfg("controller.settings.reset_after=1")
    ctrl = BroydenController.initial(cfg, np.random.default_rng(0))
    reach = ctrl.coarse(V0)
    reach.started(P0, V0, learn=False)
    np.testing.assert_array_equal(reach.correction(V0 + 5.0), 0.0)  # M = 0: no move
    assert ctrl.probes == 0
    ctrl2, reach2, p, v, _ = _explored(cfg, V0 + 3.0)
    reach2.moved(reach2.correction(v), v, v - 10.0, learn=False)
    assert ctrl2.resets == 0 and ctrl2.cell_state[0] == ESTIMATED


def test_region_lookup():
    lo, hi = np.array([13.0, 22.0, 46.0]), np.array([47.0, 56.0, 54.0])
    assert region_of(lo, lo, hi, 3) == 0
    assert region_of(hi, lo, hi, 3) == 26  # the top edge belongs to the last cell
    # (30 - 13) / 34 = 0.5 -> cell 1; 22 -> 0; 54 -> 2: 1 * 9 + 0 * 3 + 2
    assert region_of(np.array([30.0, 22.0, 54.0]), lo, hi, 3) == 11
    assert region_of(np.array([0.0, 99.0, 50.0]), lo, hi, 3) == 0 * 9 + 2 * 3 + 1  # clipped
    assert region_of(np.array([30.0, 40.0, 50.0]), lo, hi, 1) == 0


def test_an_unvisited_region_moves_with_the_nearest_estimated_one_and_learns_its_own():
    cfg = _cfg("controller.settings.regions=3")
    ctrl = BroydenController.initial(cfg, np.random.default_rng(0))
    assert ctrl.M.shape == (27, 4, 3)
    near, far = np.array([14.0, 23.0, 47.0]), np.array([46.0, 55.0, 53.0])  # cells 0, 26
    A, B = M_TRUE, 2.0 * M_TRUE
    ctrl.M[0], ctrl.cell_state[0] = A, ESTIMATED
    ctrl.M[13], ctrl.cell_state[13] = B, ESTIMATED  # the middle cell (1, 1, 1)
    # cell 26 (2, 2, 2) is nearer the middle (1, 1, 1) than cell 0
    np.testing.assert_array_equal(ctrl.jacobian_at(far), B)
    np.testing.assert_array_equal(ctrl.jacobian_at(near), A)
    assert ctrl.probe_joint(far) is None  # borrowed: no probes
    # its first move learns: it takes the borrowed M, corrected by Broyden's rule
    dP, dv = np.array([1.0, 0.0, 0.0]), np.array([5.0, 0.0, 0.0, 0.0])
    assert ctrl.update(far, dP, dv)
    want = B.copy()
    assert forward_update(want, dP, dv, 1.0, 0.3)
    np.testing.assert_allclose(ctrl.M[26], want)
    assert ctrl.cell_state[26] == ESTIMATED
    np.testing.assert_array_equal(ctrl.M[13], B)  # the lender is unchanged


def test_the_coarse_move_starts_from_the_seen_posture_nearest_the_target():
    cfg = _cfg("controller.settings.regions=2", "controller.settings.max_step_psi=40")
    ctrl = BroydenController.initial(cfg, np.random.default_rng(0))
    mid = 0.5 * (np.array(cfg.targets.pressure_min_psi) + np.array(cfg.targets.pressure_max_psi))
    np.testing.assert_array_equal(ctrl.coarse(V0).pressures_psi, mid)  # nothing seen yet
    a, b = np.array([15.0, 25.0, 47.0]), np.array([45.0, 50.0, 53.0])
    ctrl.at(a, V0)
    ctrl.at(b, V0 + 100.0)
    for p in (a, b):
        r = ctrl.region(p)
        ctrl.M[r], ctrl.cell_state[r] = M_TRUE, ESTIMATED
    u = V0 + 100.0 + np.array([-2.0, 1.0, 4.0, 1.0])  # near b's lights
    np.testing.assert_allclose(ctrl.coarse(u).pressures_psi,
                               b + J_TRUE @ (u - (V0 + 100.0)))


def test_forward_broyden_rule():
    M = np.zeros((4, 3))
    assert forward_update(M, np.array([2.0, 0, 0]), np.array([4.0, 0, 2.0, 0]), 1.0, 0.3)
    np.testing.assert_allclose(M[:, 0], [2.0, 0, 1.0, 0])  # dv / dP_1
    np.testing.assert_allclose(M[:, 1:], 0.0)
    assert forward_update(M, np.array([0.0, 1.0, 0]), np.array([0, 3.0, 0, 0]), 0.5, 0.3)
    np.testing.assert_allclose(M[:, 1], [0, 1.5, 0, 0])  # half the secant step
    before = M.copy()
    assert not forward_update(M, np.zeros(3), np.ones(4), 1.0, 0.3)  # no move
    assert not forward_update(M, np.ones(3), np.full(4, 0.1), 1.0, 0.3)  # |dv| 0.2 < 0.3
    np.testing.assert_array_equal(M, before)


@pytest.mark.parametrize("sets", [[], ["controller.settings.regions=3"],
                                  ["controller.settings.explore=false"]])
def test_snapshot_round_trip_and_the_pure_checks(sets):
    cfg = load_config(None, ["controller.kind=broyden", "tolerance.amplitude_px=0",
                             "tolerance.floor_px=3.0", "fine.max_moves=10", *sets])
    for line in (check.check_determinism(BroydenController, cfg),
                 check.check_snapshot(BroydenController, cfg),
                 check.check_no_io(BroydenController, cfg)):
        assert line.ok, (line.name, line.detail)
    # mid-exploration too: the probes made so far survive
    ctrl = BroydenController.initial(cfg, np.random.default_rng(0))
    reach = ctrl.coarse(V0)
    reach.started(P0, V0, learn=True)
    dP = reach.correction(V0 + 5.0)
    reach.moved(dP, V0, _plant(P0 + dP), learn=True)
    again = BroydenController.from_arrays(cfg, ctrl.to_arrays())
    for k, a in ctrl.to_arrays().items():
        b = again.to_arrays()[k]
        assert np.array_equal(a, b) and a.dtype == b.dtype, k
    assert again.probe_joint(P0 + dP) == ctrl.probe_joint(P0 + dP)


def test_the_coarse_move_is_not_learnt_from_but_is_the_next_start():
    cfg = _cfg()
    ctrl, _, p, v, _ = _explored(cfg, V0)
    M = ctrl.M.copy()
    reach = ctrl.coarse(V0 + 1.0)
    sent, seen = p + np.array([1.0, 0, 0]), v + 7.0
    reach.started(sent, seen, learn=True)
    np.testing.assert_array_equal(ctrl.M, M)  # from the target's posture: not learnt
    np.testing.assert_array_equal(ctrl.p_last[0], sent)
    np.testing.assert_array_equal(ctrl.v_last[0], seen)


@pytest.mark.slow
def test_the_region_variant_passes_every_check_on_the_simulated_arm():
    # the default (one region) runs the check's real run with the other built-in kinds
    # (tests/sessions/test_controllers.py)
    cfg = load_config(None, ["controller.kind=broyden", "controller.settings.regions=3",
                             "tolerance.amplitude_px=0", "tolerance.floor_px=3.0",
                             "fine.max_moves=10", "record.frames=none"])
    lines = check.check_controller("broyden", cfg, steps=24)
    assert [line.name for line in lines] == [
        "same seed, same moves", "snapshot round-trips", "no I/O, no clock",
        "target pressures never handed to it", "learns on the simulated arm"]
    assert all(line.ok for line in lines), [(line.name, line.detail) for line in lines]


def test_a_snapshot_of_the_broyden_before_is_refused_in_one_line():
    # before issue 21 broyden kept one inverse Jacobian J, P_last and v_last
    cfg = _cfg()
    old = {"J": np.zeros((3, 4)), "p_last": P0.copy(), "v_last": V0.copy(),
           "updates": np.array(3, dtype=np.int64)}
    with pytest.raises(ControllerError, match="before issue 21") as err:
        BroydenController.from_arrays(cfg, old)
    assert "\n" not in str(err.value) and "softarm report" in str(err.value)

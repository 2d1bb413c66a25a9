"""The table's fine-move Jacobian on hand-computed cases (control/table.py): on a linear
plant u = c + A P (4 image coordinates of 3 pressures, so the lights lie on a 3-D
surface) the forward fit and the data prior recover B = A^+ exactly, the random prior
decides the old fit's slope across the surface, B's own neighbourhood takes exactly its
nearest pairs, and the refit rule and the secant correct B with the right pairs."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_cli.config import config_from_toml, dump_toml, load_config
from softarm_cli.control.table import TableController

A_TRUE = np.array([[4.0, 0.0, 1.0], [0.0, -3.0, 1.0], [3.0, 1.0, 0.0], [0.0, 2.0, -4.0]])
C_TRUE = np.array([300.0, 200.0, 300.0, 200.0])
B_TRUE = np.linalg.pinv(A_TRUE)  # psi/px: the least-squares fine move, 0 across the surface
# the direction of image space no pressure reaches: A^T n = 0
NORMAL = np.linalg.svd(A_TRUE)[0][:, 3]


def _plant(P: np.ndarray, A: np.ndarray = A_TRUE) -> np.ndarray:
    return C_TRUE + P @ A.T


def _table(*sets: str, pairs: int = 80, seed: int = 2) -> TableController:
    cfg = load_config(None, ["controller.kind=table", *sets])
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    for P in np.random.default_rng(seed).uniform(20.0, 50.0, size=(pairs, 3)):
        assert ctrl.store(_plant(P), P)
    return ctrl


TARGET_P = np.array([33.0, 38.0, 41.0])
TARGET_U = _plant(TARGET_P)


def test_the_surface_normal_is_one_no_pressure_reaches():
    np.testing.assert_allclose(A_TRUE.T @ NORMAL, 0.0, atol=1e-12)
    np.testing.assert_allclose(B_TRUE @ NORMAL, 0.0, atol=1e-12)


def test_the_defaults_are_the_data_prior_and_the_secant():
    s = load_config(None, ["controller.kind=table"]).controller.settings
    assert (s.prior, s.secant, s.jacobian, s.refit, s.jacobian_neighbours) == (
        "data", 1.0, "inverse", "coarse", 0)


def test_a_recording_of_before_keeps_the_rule_it_learnt_with():
    # a recorded config is a complete dump; one without the keys was made before them
    cfg = load_config(None, ["controller.kind=table"])
    text = dump_toml(cfg)
    assert config_from_toml(text) == cfg
    before = "\n".join(line for line in text.splitlines()
                       if not line.startswith(("prior ", "secant ")))
    assert before != text
    s = config_from_toml(before).controller.settings
    assert (s.prior, s.secant) == ("random", 0.0)
    s = config_from_toml(before, overrides=["controller.settings.secant=0.5"]).controller.settings
    assert (s.prior, s.secant) == ("random", 0.5)


def test_data_prior_is_the_plants_slope():
    ctrl = _table("controller.settings.prior=data")
    np.testing.assert_allclose(ctrl.data_prior(), A_TRUE, atol=1e-9)
    B, A = ctrl.priors()
    np.testing.assert_allclose(B, B_TRUE, atol=1e-9)
    # too few pairs, or pressures along one line only: no data prior, the random one
    few = TableController.initial(ctrl.cfg, np.random.default_rng(1))
    for i in range(8):
        few.store(_plant(np.full(3, 30.0 + i)), np.full(3, 30.0 + i))
    assert few.data_prior() is None
    np.testing.assert_array_equal(few.priors()[0], few.prior)


@pytest.mark.parametrize("jacobian", ["inverse", "forward"])
def test_with_the_data_prior_the_fit_recovers_the_plant_exactly(jacobian):
    ctrl = _table("controller.settings.prior=data", f"controller.settings.jacobian={jacobian}",
                  "controller.settings.ridge=1")
    a, B = ctrl.fit(TARGET_U)
    np.testing.assert_allclose(a, TARGET_P, atol=1e-6)
    np.testing.assert_allclose(B, B_TRUE, atol=1e-8)


def test_the_random_prior_biases_the_old_fit_and_decides_its_slope_across_the_surface():
    ctrl = _table("controller.settings.ridge=1", "controller.settings.prior=random")  # the old rule
    a, B = ctrl.fit(TARGET_U)
    # across the surface there are no data: B's slope there is the prior's, whatever
    # the ridge; along it the ridge pulls B (and with it the coarse move) off the plant
    np.testing.assert_allclose(B @ NORMAL, ctrl.prior @ NORMAL, atol=1e-6)
    assert np.abs(ctrl.prior @ NORMAL).max() > 0.01  # so B is not A^+
    assert np.abs(B @ A_TRUE - np.eye(3)).max() > 0.05
    assert np.abs(a - TARGET_P).max() > 0.5  # psi
    # a ridge a million times lighter: right along the surface, still the prior across it
    light = _table("controller.settings.ridge=1e-6", "controller.settings.prior=random")
    a, B = light.fit(TARGET_U)
    np.testing.assert_allclose(a, TARGET_P, atol=1e-4)
    np.testing.assert_allclose(B @ A_TRUE, np.eye(3), atol=1e-5)
    np.testing.assert_allclose(B @ NORMAL, light.prior @ NORMAL, atol=1e-6)
    # the forward fit with a random prior is biased too (towards its pseudo-inverse)
    fwd = _table("controller.settings.ridge=1", "controller.settings.jacobian=forward",
                 "controller.settings.prior=random")
    assert np.abs(fwd.fit(TARGET_U)[1] - B_TRUE).max() > 1e-3
    # without a ridge it is exact whatever the prior
    exact = _table("controller.settings.ridge=0", "controller.settings.jacobian=forward",
                   "controller.settings.prior=random")
    np.testing.assert_allclose(exact.fit(TARGET_U)[1], B_TRUE, atol=1e-8)


def test_the_jacobians_neighbourhood_takes_exactly_its_nearest_pairs():
    # near the target the plant is A_TRUE, far from it another slope: a fit over the 20
    # nearest pairs is exact, one over more is not, and the coarse move keeps its own 20
    near_A = A_TRUE
    far_A = A_TRUE * np.array([1.5, 0.5, 1.0])
    cfg_sets = ["controller.settings.ridge=0", "controller.settings.neighbours=20",
                "controller.settings.jacobian=forward"]
    rng = np.random.default_rng(3)
    near_P = TARGET_P + rng.uniform(-1.0, 1.0, size=(20, 3))
    far_P = TARGET_P + rng.choice([-1.0, 1.0], size=(40, 3)) * rng.uniform(8.0, 12.0, (40, 3))
    # far pairs continue the near plant's level at the target, with another slope
    far_u = TARGET_U + (far_P - TARGET_P) @ far_A.T

    def build(*extra):
        cfg = load_config(None, ["controller.kind=table", *cfg_sets, *extra])
        ctrl = TableController.initial(cfg, np.random.default_rng(1))
        for P in near_P:
            ctrl.store(TARGET_U + (P - TARGET_P) @ near_A.T, P)
        for P, u in zip(far_P, far_u):
            ctrl.store(u, P)
        return ctrl

    narrow = build()
    a20, B20 = narrow.fit(TARGET_U)
    np.testing.assert_allclose(B20, B_TRUE, atol=1e-8)
    np.testing.assert_allclose(a20, TARGET_P, atol=1e-6)
    wide = build("controller.settings.jacobian_neighbours=60")
    a60, B60 = wide.fit(TARGET_U)
    np.testing.assert_array_equal(a60, a20)  # the coarse move's neighbourhood is its own
    assert np.abs(B60 - B_TRUE).max() > 1e-3
    same = build("controller.settings.jacobian_neighbours=20")
    np.testing.assert_array_equal(same.fit(TARGET_U)[1], B20)
    # below the fit's minimum it is raised to 6 pairs
    assert build("controller.settings.jacobian_neighbours=2").k_jacobian == 6


def _noisy(*sets: str) -> TableController:
    """A memory of a linear plant seen with 2 px of scatter: every new pair moves the fit."""
    cfg = load_config(None, ["controller.kind=table", "controller.settings.neighbours=30",
                             *sets])
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    rng = np.random.default_rng(4)
    for P in rng.uniform(25.0, 45.0, size=(60, 3)):
        ctrl.store(_plant(P) + rng.normal(0.0, 2.0, 4), P)
    return ctrl


SENT = np.array([32.0, 39.0, 40.0])
SEEN = TARGET_U + np.array([3.0, -2.0, 1.0, 2.5])
DP = np.array([0.6, -0.4, 0.3])
AFTER = SEEN + np.array([-2.0, 1.5, -0.5, -2.0])


@pytest.mark.parametrize("refit", ["none", "coarse", "every"])
def test_the_refit_rule_fits_with_the_right_pairs(refit):
    ctrl = _noisy(f"controller.settings.refit={refit}", "controller.settings.secant=0")
    at_target = ctrl.fit(TARGET_U)[1]
    reach = ctrl.coarse(TARGET_U)
    np.testing.assert_array_equal(reach.jacobian, at_target)
    reach.started(SENT, SEEN, learn=True)
    with_coarse = ctrl.fit(TARGET_U)[1]  # the memory now holds the coarse move's pair
    assert np.abs(with_coarse - at_target).max() > 1e-6
    np.testing.assert_array_equal(reach.jacobian, at_target if refit == "none" else with_coarse)
    assert reach.moved(DP, SEEN, AFTER, learn=True)
    with_fine = ctrl.fit(TARGET_U)[1]
    np.testing.assert_allclose(ctrl.mem_P[ctrl.next_slot - 1], SENT + DP)
    want = {"none": at_target, "coarse": with_coarse, "every": with_fine}[refit]
    np.testing.assert_array_equal(reach.jacobian, want)
    # frozen: nothing stored, nothing refitted (the fit is the memory's)
    frozen = _noisy(f"controller.settings.refit={refit}", "controller.settings.secant=0")
    r = frozen.coarse(TARGET_U)
    r.started(SENT, SEEN, learn=False)
    assert not r.moved(DP, SEEN, AFTER, learn=False)
    np.testing.assert_array_equal(r.jacobian, frozen.fit(TARGET_U)[1])


@pytest.mark.parametrize("learn", [True, False])
def test_the_secant_makes_b_map_what_the_move_did(learn):
    ctrl = _noisy()  # the defaults: secant 1, refit once the coarse pair is stored
    reach = ctrl.coarse(TARGET_U)
    reach.started(SENT, SEEN, learn=learn)
    before = reach.jacobian.copy()
    reach.moved(DP, SEEN, AFTER, learn=learn)
    np.testing.assert_allclose(reach.jacobian @ (AFTER - SEEN), DP, atol=1e-12)
    dv = AFTER - SEEN
    np.testing.assert_allclose(reach.jacobian, before + np.outer(DP - before @ dv, dv) / (dv @ dv))
    # half the rate: half the correction; a move under 1 px teaches nothing
    half = _noisy("controller.settings.secant=0.5")
    r = half.coarse(TARGET_U)
    r.started(SENT, SEEN, learn=learn)
    b0 = r.jacobian.copy()
    r.moved(DP, SEEN, AFTER, learn=learn)
    np.testing.assert_allclose(r.jacobian, b0 + 0.5 * np.outer(DP - b0 @ dv, dv) / (dv @ dv))
    b1 = r.jacobian.copy()
    r.moved(DP, AFTER, AFTER + 0.3, learn=learn)
    np.testing.assert_array_equal(r.jacobian, b1)
    # off: the reach's B stays the fit's
    off = _noisy("controller.settings.secant=0")
    r = off.coarse(TARGET_U)
    r.started(SENT, SEEN, learn=learn)
    b0 = r.jacobian.copy()
    r.moved(DP, SEEN, AFTER, learn=learn)
    np.testing.assert_array_equal(r.jacobian, b0)


def test_the_gain_scales_the_fine_move_before_its_step_limit():
    """gain * B (u* - v), then the trust region: on the linear plant's exact fit the step
    at gain 1 is B e; at gain 2 twice it; a far error is cut to max_step_psi on its
    largest joint, direction kept (the fine move a direct move's hysteresis shortens)."""
    e = TARGET_U - SEEN  # a few px: both steps inside the 5 psi limit
    sent = np.array([30.0, 39.0, 50.0])  # inside the target pressure box, 4 psi from its edges
    steps = {}
    for gain in (1.0, 2.0):
        ctrl = _table("controller.settings.prior=data", "controller.settings.ridge=1e-6",
                      f"controller.settings.gain={gain}")
        reach = ctrl.coarse(TARGET_U)
        reach.started(sent, SEEN, learn=False)
        steps[gain] = reach.correction(SEEN)
        np.testing.assert_allclose(steps[gain], gain * (B_TRUE @ e), atol=1e-6)
        far = reach.correction(SEEN - 40.0 * e)
        assert np.abs(far).max() == pytest.approx(ctrl.max_step)
        np.testing.assert_allclose(far / np.abs(far).max(), steps[gain] / np.abs(steps[gain]).max(),
                                   atol=1e-6)
    assert np.abs(steps[1.0]).max() < 5.0 / 2
    assert load_config(None, ["controller.kind=table"]).controller.settings.gain == 1.0


def _curved_table(*sets: str, pairs: int = 200) -> tuple[TableController, callable]:
    """A table over a plant whose pressures are quadratic in the lights: P = F(u) with
    F(u) = B_TRUE (u - c) + 0.002 * (the squares of (u - c)'s first three coordinates)."""
    def F(u):
        d = np.asarray(u) - C_TRUE
        return B_TRUE @ d + 0.002 * d[:3] ** 2

    cfg = load_config(None, ["controller.kind=table", "controller.settings.ridge=1e-6", *sets])
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    for P in np.random.default_rng(5).uniform(20.0, 50.0, size=(pairs, 3)):
        u = _plant(P)
        assert ctrl.store(u, F(u))
    return ctrl, F


def test_the_quadratic_terms_follow_the_maps_curvature_exactly():
    ctrl, F = _curved_table("controller.settings.terms=quadratic")
    np.testing.assert_allclose(ctrl.fit(TARGET_U)[0], F(TARGET_U), atol=1e-4)
    linear, _ = _curved_table()
    assert np.abs(linear.fit(TARGET_U)[0] - F(TARGET_U)).max() > 0.01  # psi: the curvature


def test_a_tighter_kernel_follows_the_curvature_closer():
    wide, F = _curved_table("controller.settings.neighbours=150")
    tight, _ = _curved_table("controller.settings.neighbours=150",
                             "controller.settings.bandwidth=0.1")
    miss = [np.abs(c.fit(TARGET_U)[0] - F(TARGET_U)).max() for c in (wide, tight)]
    assert miss[1] < 0.6 * miss[0]  # psi; measured 0.65 against 1.42

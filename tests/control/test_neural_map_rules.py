"""The learning rules of section III-B against small cases computed by hand."""

import dataclasses
import math

import numpy as np
import pytest

from softarm_cli.config import load_config
from softarm_cli.control.network import NeuralMap

NET = load_config(None).network
E1, E2 = math.exp(-1.0), math.exp(-2.0)


def three_neurons(**over) -> NeuralMap:
    """Three neurons with round numbers: sigma = alpha_scale = 1, all ranks averaged."""
    cfg = dataclasses.replace(NET, neurons=3, sigma=1.0, alpha_scale=1.0, average_ranks=2,
                              weight_cutoff=1e-3, **over)
    w = [[0, 0, 0, 0], [10, 0, 0, 0], [0, 20, 0, 0]]
    P = [[10, 20, 30], [12, 22, 32], [5, 5, 5]]
    A = np.zeros((3, 3, 4))
    A[0, 0, 0] = 0.5
    A[1, 1, 0] = 1.0
    A[2] = 0.1
    return NeuralMap(cfg, w, P, A)


U = np.array([2.0, 0.0, 0.0, 0.0])


def test_ranking_of_three_neurons():
    m = three_neurons()
    r = m.ranking(U)
    assert r.indices.tolist() == [0, 1, 2]
    assert r.winner == 0
    np.testing.assert_allclose(r.distances_px, [2.0, 8.0, math.sqrt(4 + 400)])
    r2 = m.ranking([9.0, 1.0, 0.0, 0.0])
    assert r2.indices.tolist() == [1, 0, 2]


def test_coarse_move_eq6_normalised():
    m = three_neurons()
    z = 1 + E1 + E2
    # P_k + A_k (u - w_k) per neuron, by hand:
    pred0 = np.array([10 + 0.5 * 2, 20, 30])  # [11, 20, 30]
    pred1 = np.array([12, 22 + 1.0 * (2 - 10), 32])  # [12, 14, 32]
    pred2 = np.array([5, 5, 5]) + 0.1 * ((2 - 0) + (0 - 20))  # 3.2 each
    expected = (1 * pred0 + E1 * pred1 + E2 * pred2) / z
    np.testing.assert_allclose(m.coarse(U, m.ranking(U)), expected, rtol=1e-12)
    # with S = 1 only ranks 0 and 1 are averaged
    m_s1 = NeuralMap(dataclasses.replace(m.cfg, average_ranks=1), m.w, m.P, m.A)
    np.testing.assert_allclose(m_s1.coarse(U, m_s1.ranking(U)), (pred0 + E1 * pred1) / (1 + E1))


def test_fine_move_eq8_normalised():
    m = three_neurons()
    v = np.array([1.0, 1.0, 0.0, 0.0])  # u - v = (1, -1, 0, 0)
    z = 1 + E1 + E2
    a0 = np.array([0.5 * 1, 0, 0])
    a1 = np.array([0, 1.0 * 1, 0])
    a2 = np.array([0.1 * (1 - 1)] * 3)  # zero
    np.testing.assert_allclose(m.fine(U, v, m.ranking(U)), (a0 + E1 * a1 + E2 * a2) / z,
                               rtol=1e-12, atol=1e-15)
    assert np.all(m.fine(U, U, m.ranking(U)) == 0.0)


def test_position_learning_eq10_then_eq3():
    # cutoff 0.2: ranks 0 (weight 1) and 1 (e^-1) learn, rank 2 (e^-2 = 0.135) does not
    m = three_neurons(gamma=9.0)
    m = NeuralMap(dataclasses.replace(m.cfg, weight_cutoff=0.2), m.w, m.P, m.A)
    before = {k: v.copy() for k, v in m.to_arrays().items()}
    r = m.ranking(U)
    t = 4
    lr = math.exp(-2 / 9)  # e^{-sqrt(4)/9}
    h0, h1 = lr, E1 * lr
    v_coarse = np.array([3.0, 1.0, 0.0, 0.0])  # u - v = (-1, -1, 0, 0)
    p_bar = np.array([20.0, 20.0, 20.0])
    stats = m.learn_position(U, v_coarse, p_bar, r, t)
    # neuron 0: P(u) = [11, 20, 30], A0 (u - v) = [-0.5, 0, 0]
    corr0 = np.array([20 - 11 - 0.5, 20 - 20 - 0, 20 - 30 - 0])
    # neuron 1: P(u) = [12, 14, 32], A1 (u - v) = [0, -1, 0]
    corr1 = np.array([20 - 12 - 0, 20 - 14 - 1, 20 - 32 - 0])
    np.testing.assert_allclose(m.P[0], np.array([10, 20, 30]) + h0 * corr0, rtol=1e-12)
    np.testing.assert_allclose(m.P[1], np.array([12, 22, 32]) + h1 * corr1, rtol=1e-12)
    np.testing.assert_array_equal(m.P[2], before["P"][2])
    np.testing.assert_allclose(m.w[0], [0 + h0 * 2, 0, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(m.w[1], [10 + h1 * (2 - 10), 0, 0, 0], rtol=1e-12)
    np.testing.assert_array_equal(m.w[2], before["w"][2])
    np.testing.assert_array_equal(m.A, before["A"])  # eq. (10) and (3) leave A alone
    assert stats.neurons_updated == 2
    assert stats.learning_rate == pytest.approx(lr)
    assert stats.mean_dw_px == pytest.approx((2 * h0 + 8 * h1) / 2)


def test_jacobian_learning_eq11_two_neurons():
    cfg = dataclasses.replace(NET, neurons=2, sigma=1.0, epsilon=0.5, min_dv_px=0.1,
                              average_ranks=1)
    A = np.zeros((2, 3, 4))
    A[1, 1, 0] = 1.0
    m = NeuralMap(cfg, [[0, 0, 0, 0], [5, 0, 0, 0]], np.zeros((2, 3)), A)
    r = m.ranking([1.0, 0, 0, 0])
    assert r.indices.tolist() == [0, 1]
    dP = np.array([1.0, 0.0, -1.0])
    dv = np.array([2.0, 0.0, 0.0, 1.0])  # |dv|^2 = 5
    assert m.learn_jacobian(r, dP, dv) is True
    # neuron 0: A0 dv = 0, residual [1, 0, -1], factor 0.5 / 5 = 0.1
    expect0 = np.array([[0.2, 0, 0, 0.1], [0, 0, 0, 0], [-0.2, 0, 0, -0.1]])
    # neuron 1: A1 dv = [0, 2, 0], residual [1, -2, -1], factor 0.5 e^-1 / 5 = 0.1 e^-1
    c = 0.1 * E1
    expect1 = np.array([[2 * c, 0, 0, 1 * c],
                        [1 - 4 * c, 0, 0, -2 * c],
                        [-2 * c, 0, 0, -1 * c]])
    np.testing.assert_allclose(m.A[0], expect0, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.A[1], expect1, rtol=1e-12, atol=1e-15)
    assert m.counters["jacobian_updates"] == 1


def test_full_rate_jacobian_update_satisfies_eq12():
    cfg = dataclasses.replace(NET, neurons=5, epsilon=1.0)
    m = NeuralMap.uniform(cfg, np.random.default_rng(3), [0] * 4, [100] * 4, [0] * 3, [10] * 3)
    r = m.ranking([50.0, 50, 50, 50])
    dP, dv = np.array([0.3, -0.7, 0.2]), np.array([4.0, -1.0, 2.5, 0.5])
    assert m.learn_jacobian(r, dP, dv)
    np.testing.assert_allclose(m.A[r.winner] @ dv, dP, rtol=1e-12)  # A_new dv = dP
    assert not np.allclose(m.A[r.indices[1]] @ dv, dP)  # rank 1 learns only e^{-1/sigma}


def test_ranking_equals_full_argsort():
    rng = np.random.default_rng(7)
    for n, s, expect_k in ((200, 50, 70), (200, 100, 101), (30, 50, 30), (500, 10, 70)):
        cfg = dataclasses.replace(NET, neurons=n, average_ranks=s)
        m = NeuralMap.uniform(cfg, rng, [0, 0, 0, 0], [565, 350, 565, 350], [0] * 3, [60] * 3)
        assert m.n_ranks == expect_k
        for _ in range(40):
            u = rng.uniform([0, 0, 0, 0], [565, 350, 565, 350])
            d = np.linalg.norm(m.w - u, axis=1)
            full = np.argsort(d)[:expect_k]
            r = m.ranking(u)
            assert r.indices.tolist() == full.tolist()
            np.testing.assert_allclose(r.distances_px, d[full], rtol=1e-12)


def test_weight_cutoff_sets_the_updated_ranks():
    m = NeuralMap.uniform(NET, np.random.default_rng(0), [0] * 4, [1] * 4, [0] * 3, [1] * 3)
    # e^{-r/5} >= 1e-6  <=>  r <= 5 ln 1e6 = 69.08
    assert m.n_update == 70 and m.n_average == 51
    m0 = NeuralMap.uniform(dataclasses.replace(NET, weight_cutoff=0.0), np.random.default_rng(0),
                           [0] * 4, [1] * 4, [0] * 3, [1] * 3)
    assert m0.n_update == 200 and m0.n_ranks == 200


def test_tiny_dv_is_skipped_and_changes_nothing():
    m = NeuralMap.uniform(NET, np.random.default_rng(1), [0] * 4, [100] * 4, [0] * 3, [10] * 3)
    r = m.ranking([50.0, 50, 50, 50])
    before = m.A.copy()
    assert m.learn_jacobian(r, np.array([1.0, 0, 0]), np.array([0.2, 0.2, 0.0, 0.0])) is False
    assert m.learn_jacobian(r, np.array([1.0, 0, 0]), np.zeros(4)) is False
    np.testing.assert_array_equal(m.A, before)
    assert m.counters["jacobian_skips"] == 2
    assert m.learn_jacobian(r, np.array([1.0, 0, 0]), np.array([0.3, 0.0, 0.0, 0.0])) is True
    assert not np.array_equal(m.A, before)


def test_no_nan_or_inf_from_degenerate_or_huge_inputs():
    cfg = dataclasses.replace(NET, min_dv_px=0.0)
    m = NeuralMap.uniform(cfg, np.random.default_rng(2), [0] * 4, [100] * 4, [0] * 3, [10] * 3)
    u = np.array([50.0, 50, 50, 50])
    r = m.ranking(u)
    bad = [
        (np.ones(3), np.zeros(4)),                    # dv = 0 even with min_dv_px = 0
        (np.ones(3), np.full(4, 1e-170)),             # |dv|^2 underflows to 0
        (np.ones(3), np.full(4, 1e200)),              # |dv|^2 overflows
        (np.array([np.nan, 0, 0]), np.ones(4)),
        (np.ones(3), np.array([np.inf, 0, 0, 0])),
        (np.full(3, 1e308), np.full(4, 1e-150)),      # finite inputs, infinite result
    ]
    for dP, dv in bad:
        assert m.learn_jacobian(r, dP, dv) is False
        assert np.all(np.isfinite(m.A))
    # unit Jacobians make A (u - v) overflow for a finite but absurd observation
    m = NeuralMap(cfg, m.w, m.P, np.ones_like(m.A))
    r = m.ranking(u)
    p_bar = m.coarse(u, r)
    before = m.to_arrays()
    for v, pb in ((np.array([np.nan, 0, 0, 0]), p_bar), (u, np.array([np.inf, 0, 0])),
                  (np.full(4, -1e308), p_bar)):
        stats = m.learn_position(u, v, pb, r, 3)
        assert stats.neurons_updated == 0
    after = m.to_arrays()
    for k in ("w", "P", "A"):
        np.testing.assert_array_equal(after[k], before[k])
    with pytest.raises(ValueError):
        m.ranking([np.nan, 0, 0, 0])
    with pytest.raises(ValueError):
        m.fine(u, [np.inf, 0, 0, 0], r)


def test_a_ranking_for_another_input_is_refused():
    m = NeuralMap.uniform(NET, np.random.default_rng(2), [0] * 4, [100] * 4, [0] * 3, [10] * 3)
    r = m.ranking([50.0, 50, 50, 50])
    with pytest.raises(ValueError, match="another input"):
        m.coarse([51.0, 50, 50, 50], r)


def test_a_uniform_network_is_deterministic_and_of_the_right_magnitude():
    lo, hi = np.array([0, 0, 0, 0.0]), np.array([565, 350, 565, 350.0])
    plo, phi = np.array([18, 34, 36.0]), np.array([42, 50, 52.0])
    a = NeuralMap.uniform(NET, np.random.default_rng(11), lo, hi, plo, phi)
    b = NeuralMap.uniform(NET, np.random.default_rng(11), lo, hi, plo, phi)
    c = NeuralMap.uniform(NET, np.random.default_rng(12), lo, hi, plo, phi)
    for k in ("w", "P", "A"):
        np.testing.assert_array_equal(a.to_arrays()[k], b.to_arrays()[k])
        assert not np.array_equal(a.to_arrays()[k], c.to_arrays()[k])
    assert np.all((a.w >= lo) & (a.w <= hi)) and np.all((a.P >= plo) & (a.P <= phi))
    ratio = NET.jacobian_init_scale * (phi - plo)[:, None] / (hi - lo)[None, :]
    rel = np.abs(a.A) / ratio[None]
    assert rel.min() >= 0.5 and rel.max() <= 1.5
    assert 0.4 < np.mean(a.A > 0) < 0.6  # random signs

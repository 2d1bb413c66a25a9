"""The orientation network of section IV against small cases computed by hand: two
neurons over the 4-D orientation input, a 1x4 Jacobian each for joint 4, learning rate
e^{-t/T} (T = grasp.rate_time_scale, the paper's gamma of IV-C); and the grasp session's
error measures."""

import dataclasses
import math

import numpy as np
import pytest

from softarm_cli.arm.protocol import GroundTruth
from softarm_cli.config import load_config
from softarm_cli.control.network import OrientationMap
from softarm_cli.sessions.grasp import (GraspFineTarget, GraspNetworks, orientation_error_deg,
                                        orientation_error_px, orientation_network_config)
from softarm_cli.vision.lights import FrameDetection, Sighting

CFG = load_config(None)
E1 = math.exp(-1.0)


def two_neurons() -> OrientationMap:
    """w at two unit-ish orientations, P4 = 30 and 40 psi, A = dP4/do; sigma = alpha = 1."""
    net = dataclasses.replace(orientation_network_config(CFG), neurons=2, sigma=1.0,
                              alpha_scale=1.0, average_ranks=1, weight_cutoff=1e-3,
                              min_dv_px=0.001)
    w = [[0.6, 0.0, 0.8, 0.0], [0.0, 0.6, 0.0, 0.8]]
    P = [[30.0], [40.0]]
    A = np.zeros((2, 1, 4))
    A[0, 0, 1] = 50.0  # psi per unit of o_2 (dy of camera 1)
    A[1, 0, 0] = -20.0
    return OrientationMap(net, w, P, A)


O = np.array([0.6, 0.1, 0.8, 0.0])  # nearer neuron 0: distance 0.1 against sqrt(0.36+0.25+0.64+0.64)


def test_the_config_takes_the_papers_orientation_parameters():
    net = orientation_network_config(CFG)
    assert (net.rate_time_scale, net.sigma, net.epsilon) == (100.0, 5.0, 0.1)
    assert net.neurons == CFG.network.neurons  # the same 200 neurons as position (IV-C)
    assert net.min_dv_px == CFG.grasp.min_dv  # in unit-vector units, not px


def test_coarse_and_fine_moves_of_joint_4():
    m = two_neurons()
    r = m.ranking(O)
    assert r.indices.tolist() == [0, 1]
    # eq. (6): P_k + A_k (o - w_k), weights 1 and e^-1, normalised
    pred0 = 30.0 + 50.0 * 0.1  # 35
    pred1 = 40.0 + (-20.0) * (0.6 - 0.0)  # 28
    np.testing.assert_allclose(m.coarse(O, r), [(pred0 + E1 * pred1) / (1 + E1)])
    # eq. (8): the averaged 1x4 Jacobian times (o - v)
    v = np.array([0.5, 0.0, 0.8, 0.0])  # o - v = (0.1, 0.1, 0, 0)
    expected = (50.0 * 0.1 + E1 * (-20.0 * 0.1)) / (1 + E1)
    np.testing.assert_allclose(m.fine(O, v, r), [expected])


def test_jacobian_rule_eq11_on_a_1x4_jacobian():
    m = two_neurons()
    r = m.ranking(O)
    A0 = m.A.copy()
    dP = np.array([2.0])
    dv = np.array([0.0, 0.02, 0.0, 0.0])
    assert m.learn_jacobian(r, dP, dv)
    # A_k += eps e^{-r} (dP - A_k dv) dv^T / |dv|^2
    for k, rank in ((0, 0), (1, 1)):
        resid = dP - A0[k] @ dv
        np.testing.assert_allclose(m.A[k], A0[k] + 0.1 * math.exp(-rank) * np.outer(resid, dv)
                                   / (dv @ dv))
    # neuron 0 by hand: dP - A dv = 2 - 50 * 0.02 = 1; + 0.1 * 1 * 0.02 / 0.0004 = +5 on o_2
    assert m.A[0, 0, 1] == pytest.approx(55.0)
    # below min_dv nothing changes
    before = m.A.copy()
    assert not m.learn_jacobian(r, dP, np.array([0.0, 0.0005, 0.0, 0.0]))
    np.testing.assert_array_equal(m.A, before)


def test_position_rules_use_the_rate_e_to_the_minus_t_over_T():
    m = two_neurons()
    t = 50
    lr = math.exp(-t / 100.0)
    assert m.time_factor(t) == pytest.approx(lr)
    r = m.ranking(O)
    w0, P0, A0 = m.w.copy(), m.P.copy(), m.A.copy()
    v = np.array([0.6, 0.05, 0.8, 0.0])
    p_bar = np.array([33.0])
    stats = m.learn_position(O, v, p_bar, r, t)
    assert stats.neurons_updated == 2 and stats.learning_rate == pytest.approx(lr)
    for k, rank in ((0, 0), (1, 1)):
        h = lr * math.exp(-rank)
        corr = p_bar - (P0[k] + A0[k] @ (O - w0[k])) + A0[k] @ (O - v)
        np.testing.assert_allclose(m.P[k], P0[k] + h * corr)
        np.testing.assert_allclose(m.w[k], w0[k] + h * (O - w0[k]))
    # neuron 0 by hand: pred 35, correction 33 - 35 + 50 * 0.05 = 0.5
    assert m.P[0, 0] == pytest.approx(30.0 + lr * 0.5)


def _sighting(lights1, lights2) -> Sighting:
    dets = (FrameDetection(1, "ok", tuple(lights1), (10.0, 10.0)),
            FrameDetection(2, "ok", tuple(lights2), (10.0, 10.0)))
    (a1, b1), (a2, b2) = lights1, lights2
    u = ((a1[0] + b1[0]) / 2, (a1[1] + b1[1]) / 2, (a2[0] + b2[0]) / 2, (a2[1] + b2[1]) / 2)
    d = np.array([b1[0] - a1[0], b1[1] - a1[1], b2[0] - a2[0], b2[1] - a2[1]])
    return Sighting(dets, u, tuple(d / np.linalg.norm(d)), True, "")


def test_orientation_error_in_px_is_the_light_to_light_vectors_error():
    # camera 1: lights 60 px apart along x; camera 2: 80 px apart along x -> s = 100 px
    target = _sighting([(100, 100), (160, 100)], [(200, 50), (280, 50)])
    assert target.orientation == pytest.approx((0.6, 0.0, 0.8, 0.0))
    # camera 1's line turned: light 2 - light 1 went from (60, 0) to (60, -6) px
    seen = _sighting([(100, 103), (160, 97)], [(200, 50), (280, 50)])
    sep = 100.0
    err = orientation_error_px(target.orientation, seen.orientation, sep)
    # o_2 = -6 / |(60, -6, 80, 0)| = -0.05970; 100 * 0.05970 = 5.97 px (~6 px)
    assert err == pytest.approx(sep * 6 / math.sqrt(60**2 + 6**2 + 80**2))
    assert 5.9 < err < 6.0
    assert orientation_error_px(target.orientation, target.orientation, sep) == 0.0


def test_orientation_error_in_degrees_from_the_lights_line():
    def truth(l1, l2):
        return GroundTruth(0.0, (0.0,) * 5, (20.0,) * 5, (tuple(l1), tuple(l2)), (), (0, 0, 0))

    a = truth((0, -100, 0), (0, 100, 0))
    b = truth((-100 * math.sin(0.1), -100 * math.cos(0.1), 5), (100 * math.sin(0.1),
                                                                100 * math.cos(0.1), 5))
    assert orientation_error_deg(a, b) == pytest.approx(math.degrees(0.1))
    # the lights look alike: the line has no sign, swapping them is no error
    swapped = truth((0, 100, 0), (0, -100, 0))
    assert orientation_error_deg(a, swapped) == pytest.approx(0.0, abs=1e-6)
    assert orientation_error_deg(None, b) is None


def test_grasp_fine_move_gives_joint_5_the_opposite_change_of_joint_4():
    from softarm_cli.control.neural import build_map

    pos = build_map(CFG, np.random.default_rng(0))
    ori = two_neurons()
    nets = GraspNetworks(pos, ori)
    u = np.array([300.0, 170.0, 280.0, 170.0])
    seen = _sighting([(270, 165), (330, 175)], [(240, 170), (320, 170)])
    t = GraspFineTarget(nets, u, O, pos.ranking(u), ori.ranking(O), 1.5, 1.5, 100.0, False)
    dp = t.correction(seen)
    assert dp.shape == (5,) and dp[3] != 0.0 and dp[4] == -dp[3]
    np.testing.assert_allclose(dp[:3], pos.fine(u, np.asarray(seen.u), t.rank_u))
    np.testing.assert_allclose(dp[3], ori.fine(O, np.asarray(seen.orientation), t.rank_o)[0])
    # the loop's error is met only when both are: orientation scaled to the position tolerance
    err, _ = t.errors(seen)
    pos_err = float(np.max(np.abs(u - np.asarray(seen.u))))
    ori_err = orientation_error_px(O, seen.orientation, 100.0)
    assert err == pytest.approx(max(pos_err, ori_err))
    fields = t.move_fields(seen)
    assert fields["error_px"] == pytest.approx(pos_err)
    assert fields["orientation_error_px"] == pytest.approx(ori_err)
    assert fields["reached"] == (pos_err <= 1.5 and ori_err <= 1.5)

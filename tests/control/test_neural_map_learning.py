"""The neural map learning as a whole: Jacobians on a linear plant, and a closed loop of
coarse and fine moves on a made-up smooth nonlinear plant (no MuJoCo, runs in ~1 s)."""

import dataclasses

import numpy as np
import pytest

from softarm_cli.config import load_config
from softarm_cli.control import (NeuralMap, OrientationMap, error_max_px, extra_move,
                                 move_kind, orientation_config, tolerance_px)

CFG = load_config(None)
P_LO = np.array(CFG.targets.pressure_min_psi)
P_HI = np.array(CFG.targets.pressure_max_psi)
IMAGE_LO, IMAGE_HI = np.zeros(4), np.array([565.0, 350.0, 565.0, 350.0])


def test_jacobian_rule_converges_to_a_linear_plant():
    rng = np.random.default_rng(4)
    a_true = rng.normal(0.0, 0.1, (3, 4))  # psi/px
    j = np.linalg.pinv(a_true)  # px/psi; a_true @ j = I
    c = np.array([280.0, 175.0, 280.0, 175.0])
    plant = lambda p: c + j @ p  # noqa: E731
    cfg = dataclasses.replace(CFG.network, neurons=10)
    box = np.array([plant(rng.uniform(P_LO, P_HI)) for _ in range(50)])
    m = NeuralMap.uniform(cfg, rng, box.min(0), box.max(0), P_LO, P_HI)
    eye = np.eye(3)

    def errors():
        reach = np.mean([np.linalg.norm(a @ j - eye) for a in m.A])  # on what the arm can reach
        full = np.mean([np.linalg.norm(a - a_true) for a in m.A])
        return reach, full

    reach0, full0 = errors()
    updates = 0
    for _ in range(300):
        p_target = rng.uniform(P_LO, P_HI)
        u = plant(p_target)
        r = m.ranking(u)
        p = p_target + rng.normal(0.0, 2.0, 3)
        v = plant(p)
        for _ in range(4):
            dp = m.fine(u, v, r)
            p = p + dp
            v_new = plant(p)
            updates += m.learn_jacobian(r, dp, v_new - v)
            v = v_new
    reach1, full1 = errors()
    assert updates > 300
    assert reach1 < 0.02 * reach0
    assert full1 < full0  # the part of A across the reachable 3-D subspace is never observed


def _plant(seed: int):
    """A fixed random affine map pressures (psi) -> u (px) plus a mild tanh nonlinearity."""
    r = np.random.default_rng(seed)
    m = r.normal(0.0, 70.0, (4, 3))
    b = r.normal(0.0, 1.0, (4, 3))
    c = np.array([280.0, 175.0, 280.0, 175.0])
    mid, half = (P_LO + P_HI) / 2, (P_HI - P_LO) / 2

    def f(p):
        z = (np.asarray(p) - mid) / half
        return c + m @ z + 25.0 * np.tanh(b @ z)

    return f


def _closed_loop(seed: int, steps: int = 300, tolerance=CFG.tolerance):
    """Targets, coarse move, fine (and extra) moves to tolerance, learning; as a session does."""
    f = _plant(seed)
    rng = np.random.default_rng(100 + seed)
    observe = lambda p: f(p) + rng.normal(0.0, 0.1, 4)  # noqa: E731  (camera noise, px)
    net = NeuralMap.uniform(CFG.network, rng, IMAGE_LO, IMAGE_HI, P_LO, P_HI)
    fine_moves, coarse_err, final_err, tols = [], [], [], []
    for t in range(steps):
        u = observe(rng.uniform(P_LO, P_HI))
        r = net.ranking(u)
        p_bar = net.coarse(u, r)
        v = v_coarse = observe(p_bar)
        coarse_err.append(error_max_px(u, v))
        tol = tolerance_px(t, tolerance)
        p, k, last = p_bar, 0, None
        while error_max_px(u, v) > tol and k < CFG.fine.max_moves:
            k += 1
            if move_kind(k, CFG.fine) == "fine":
                dp = last = net.fine(u, v, r)
            else:
                dp = extra_move(last, CFG.fine.extra_scale)
            p = p + dp
            v_new = observe(p)
            net.learn_jacobian(r, dp, v_new - v)
            v = v_new
        fine_moves.append(k)
        final_err.append(error_max_px(u, v))
        tols.append(tol)
        net.learn_position(u, v_coarse, p_bar, r, t)
        net.update_topology(r)
    return (np.array(fine_moves), np.array(coarse_err), np.array(final_err), np.array(tols), net)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closed_loop_learns_with_the_papers_schedule(seed):
    fine, coarse, final, tols, net = _closed_loop(seed)
    # fewer fine moves at t = 250..300 (tolerance 1.51 px) than at t = 100..150 (20..3 px)
    assert fine[250:].mean() < 0.8 * fine[100:150].mean()
    assert np.median(coarse[-50:]) < 0.25 * np.median(coarse[:50])
    assert np.all(final[-50:] <= tols[-50:])  # every late target reached, none capped
    assert np.all(np.isfinite(net.A)) and np.all(np.isfinite(net.P))


def test_closed_loop_needs_fewer_fine_moves_at_a_fixed_tolerance():
    fixed = dataclasses.replace(CFG.tolerance, amplitude_px=0.0)  # 1.51 px from t = 0
    fine, coarse, final, tols, _ = _closed_loop(0, tolerance=fixed)
    assert fine[-50:].mean() < 0.5 * fine[:50].mean()
    assert np.median(coarse[-50:]) < 0.5 * np.median(coarse[:50])


def test_edges_of_the_learned_map_join_near_neurons():
    *_, net = _closed_loop(1, steps=300)
    edges = net.edges()
    assert len(edges) > 20
    d = np.linalg.norm(net.w[:, None] - net.w[None], axis=2)
    np.fill_diagonal(d, np.inf)
    rank = np.argsort(np.argsort(d, axis=1), axis=1)  # rank[a, b]: b is a's rank-th neighbour
    near = [min(rank[a, b], rank[b, a]) < 8 for a, b in edges]
    assert np.mean(near) > 0.9
    # a random pair of neurons that learned is much further apart than an edge's ends
    active = np.unique(edges)
    pairs = d[np.ix_(active, active)][np.isfinite(d[np.ix_(active, active)])]
    assert np.median(d[edges[:, 0], edges[:, 1]]) < 0.3 * np.median(pairs)


def test_snapshot_round_trip_is_exact_and_resumes_identically():
    import io

    *_, net = _closed_loop(2, steps=60)
    arrays = net.to_arrays()
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # as the recorder stores them
    buf.seek(0)
    with np.load(buf) as z:
        loaded = {k: z[k] for k in z.files}
    back = NeuralMap.from_arrays(CFG.network, loaded)
    again = back.to_arrays()
    assert set(again) == set(arrays)
    for k in arrays:
        assert again[k].dtype == arrays[k].dtype
        np.testing.assert_array_equal(again[k], arrays[k])
    assert arrays["edges"].shape[1] == 2 and len(arrays["edges"]) > 0
    assert int(arrays["position_updates"]) == 60
    # both copies continue identically
    u = np.array([300.0, 150.0, 250.0, 200.0])
    for m in (net, back):
        r = m.ranking(u)
        p = m.coarse(u, r)
        m.learn_jacobian(r, np.array([0.5, -0.2, 0.1]), np.array([3.0, 1.0, -2.0, 0.5]))
        m.learn_position(u, u + 2.0, p, r, 60)
        m.update_topology(r)
    for k, v in net.to_arrays().items():
        np.testing.assert_array_equal(back.to_arrays()[k], v)


def test_snapshot_that_does_not_fit_is_refused():
    from softarm_cli.errors import ControllerError

    net = NeuralMap.uniform(CFG.network, np.random.default_rng(0), IMAGE_LO, IMAGE_HI, P_LO, P_HI)
    arrays = net.to_arrays()
    with pytest.raises(ControllerError, match="neurons"):
        NeuralMap.from_arrays(dataclasses.replace(CFG.network, neurons=100), arrays)
    with pytest.raises(ControllerError, match="lacks A"):
        NeuralMap.from_arrays(CFG.network, {k: v for k, v in arrays.items() if k != "A"})
    bad = dict(arrays, w=np.where(np.arange(200)[:, None] == 3, np.nan, arrays["w"]))
    with pytest.raises(ControllerError, match="non-finite"):
        NeuralMap.from_arrays(CFG.network, bad)


def test_orientation_map_learns_a_joint4_jacobian_with_its_own_rate():
    rng = np.random.default_rng(9)
    cfg = orientation_config(dataclasses.replace(CFG.network, neurons=8))
    assert cfg.rate_time_scale == 100.0 and cfg.gamma == CFG.network.gamma  # eq. 4's, unread
    j = rng.normal(0.0, 0.02, (4, 1))  # orientation change per psi of joint 4
    o0 = np.array([0.6, 0.8, -0.8, 0.6])
    plant = lambda p4: o0 + (j @ np.atleast_1d(p4)) - j[:, 0] * 30.0  # noqa: E731
    m = OrientationMap.uniform(cfg, rng, o0 - 0.5, o0 + 0.5, [20.0], [40.0])
    assert m.A.shape == (8, 1, 4) and m.P.shape == (8, 1)
    assert m.time_factor(100) == pytest.approx(np.exp(-1.0))
    a_true = np.linalg.pinv(j)
    err0 = np.mean([abs((a @ j).item() - 1.0) for a in m.A])
    probes = [(p4, plant(p4)) for p4 in np.linspace(22, 38, 9)]

    def coarse_error():  # psi
        return max(abs(m.coarse(u, m.ranking(u))[0] - p4) for p4, u in probes)

    coarse0 = coarse_error()
    for t in range(150):
        p4_target = rng.uniform(20.0, 40.0)
        u = plant(p4_target)
        r = m.ranking(u)
        p = p_bar = m.coarse(u, r)
        v = v_coarse = plant(p)
        for _ in range(3):
            dp = m.fine(u, v, r)
            p = p + dp
            v_new = plant(p)
            m.learn_jacobian(r, dp, v_new - v)
            v = v_new
        m.learn_position(u, v_coarse, p_bar, r, t)
    err1 = np.mean([abs((a @ j).item() - 1.0) for a in m.A])
    assert err1 < 0.05 * err0
    assert abs(a_true @ j - 1.0) < 1e-9
    assert coarse_error() < 0.2 * coarse0

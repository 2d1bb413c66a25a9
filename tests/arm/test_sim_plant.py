"""The simulated SoftArm shows the plant effects of the paper (Fig. 4-6), on real MuJoCo.

Hysteresis, small reversals, relaxation, drift and recovery, ringing after a step,
11-bit quantisation, cheap long rests, and cameras whose ground-truth projection
matches what they render.
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config, pressure_step_psi
from softarm_cli.sessions.characterize import (characterize_drift, characterize_hysteresis,
                                               characterize_relaxation)


@pytest.fixture(scope="module")
def cfg():
    return load_config(None)


def _home(cfg) -> np.ndarray:
    return np.array(cfg.arm.home_pressure_psi, dtype=float)


@pytest.mark.parametrize("joint", [1, 2])
def test_hysteresis_loop_gap_is_5_to_20_percent_of_range(cfg, joint):
    arm = SimArm(cfg, seed=3)
    res = characterize_hysteresis(arm, cfg, joint=joint, steps=40)
    assert res["unsettled"] == 0
    assert res["range_deg"] > 40.0  # the sweep really moved the joint
    assert 5.0 <= res["gap_percent"] <= 20.0, res["gap_percent"]
    up = np.array(res["angle_up_deg"])
    down = np.array(res["angle_down_deg"])
    # the loop is a loop: coming down the joint stays above the way up (Fig. 4)
    mid = slice(5, -5)
    assert np.all(down[mid] > up[mid])


def test_small_reversal_moves_a_little_but_less_than_a_step_on(cfg):
    arm = SimArm(cfg, seed=4)
    p = _home(cfg)
    p[1:3] = (42.0, 44.0)

    def approach_from_below() -> float:
        # a rise longer than the widest play engages every play element
        for x in (10.0, 30.0):
            p[0] = x
            arm.command(p)
            arm.settle()
        return arm.joint_angles_deg()[0]

    a0 = approach_from_below()
    p[0] = 31.0
    arm.command(p)
    arm.settle()
    same = arm.joint_angles_deg()[0] - a0

    a0 = approach_from_below()
    p[0] = 29.0
    arm.command(p)
    arm.settle()
    reverse = a0 - arm.joint_angles_deg()[0]

    assert same > 0.5  # one psi on the way up is a clear move
    assert 0.1 * same < reverse < 0.8 * same, (reverse, same)


def test_relaxation_creeps_visibly_and_monotonically(cfg):
    arm = SimArm(cfg, seed=5)
    res = characterize_relaxation(arm, cfg, joint=1, duration_s=200.0, step_psi=10.0)
    t = np.array(res["t_s"])
    a = np.array(res["angle_deg"])
    assert t[-1] == pytest.approx(200.0, abs=0.1)
    assert abs(res["change_10_200_deg"]) > 0.3
    late = a[t >= 10.0]
    steps = np.diff(late) * np.sign(res["change_10_200_deg"])
    assert np.all(steps > -0.01)  # creeping one way, not wandering
    # and slowing down: the second half creeps less than the first
    half = len(late) // 2
    assert abs(late[half] - late[0]) > abs(late[-1] - late[half])


def test_drift_with_use_and_recovery_after_an_hours_rest(cfg):
    arm = SimArm(cfg, seed=6)
    res = characterize_drift(arm, cfg, joint=1, cycles=30, amplitude_percent=10.0)
    first, last = res["angle_deg"][0], res["angle_deg"][-1]
    after = res["after_rest_angle_deg"]
    assert abs(last - first) > 0.2
    assert abs(after - first) < 0.5 * abs(last - first)
    # the rest cooled the tubes back towards ambient
    assert arm.ground_truth().tube_temperature_c[0] < cfg.drift.ambient_c + 0.3


def test_use_warms_the_tubes_and_rest_cools_them(cfg):
    arm = SimArm(cfg, seed=7)
    p = _home(cfg)
    for i in range(20):
        p[1] = 40.0 if i % 2 == 0 else 30.0
        arm.command(p)
        arm.settle()
    warm = arm.ground_truth().tube_temperature_c
    assert warm[1] > cfg.drift.ambient_c + 0.5
    assert warm[0] == pytest.approx(cfg.drift.ambient_c, abs=0.05)  # joint 1 was not moved
    arm.rest(3600.0)
    cool = arm.ground_truth().tube_temperature_c
    assert cool[1] - cfg.drift.ambient_c < 0.2 * (warm[1] - cfg.drift.ambient_c)


def test_arm_rings_after_a_step_then_settles(cfg):
    arm = SimArm(cfg, seed=8)
    p = _home(cfg)
    p[:3] = (30.0, 42.0, 44.0)
    arm.command(p)
    arm.settle()
    a0 = arm.joint_angles_deg()[1]
    p[1] += 5.0
    arm.command(p)
    trace = arm.advance(1.5, record=True)[:, 1]
    speed = np.abs(np.diff(trace)) / cfg.plant.control_period_s
    assert speed.max() > 10 * cfg.settle.velocity_deg_s
    res = arm.settle()
    assert res.settled and res.duration_s < cfg.settle.timeout_s
    final = arm.joint_angles_deg()[1]
    step = final - a0
    assert step > 3.0
    assert trace.max() - final > 0.05 * step  # overshoot: it rang past the new posture
    assert res.residual_speed_deg_s < cfg.settle.velocity_deg_s


def test_settle_times_out_and_says_so():
    cfg = load_config(None, ["settle.timeout_s=0.05"])
    arm = SimArm(cfg)
    p = _home(cfg)
    p[1] = 50.0
    arm.command(p)
    res = arm.settle()
    assert not res.settled
    assert res.duration_s == pytest.approx(0.05, abs=cfg.plant.control_period_s)
    assert res.residual_speed_deg_s > cfg.settle.velocity_deg_s


def test_pressures_are_quantised_to_11_bits(cfg):
    arm = SimArm(cfg)
    lsb = pressure_step_psi(cfg)
    assert lsb == pytest.approx(60.0 / 2047)
    want = [12.3456, 0.0, 60.0, 30.01, 59.99]
    sent = arm.command(want)
    assert sent.counts[1] == 0 and sent.counts[2] == 2047
    for w, q, c in zip(want, sent.pressures_psi, sent.counts):
        assert isinstance(c, int) and 0 <= c <= 2047
        assert q == pytest.approx(c * lsb, abs=1e-9)
        assert abs(q - w) <= lsb / 2 + 1e-9
    # two commands within one step give the same count
    assert arm.command([30.0 + lsb * 0.2] * 5).counts == arm.command([30.0] * 5).counts


def test_an_hours_rest_needs_few_physics_steps(cfg):
    arm = SimArm(cfg)
    arm.command(_home(cfg) + np.array([5.0, 5.0, 5.0, 0.0, 0.0]))
    arm.settle()
    steps0, t0 = arm.physics_steps, arm.now()
    arm.rest(3600.0)
    assert arm.now() - t0 == pytest.approx(3600.0, abs=cfg.plant.control_period_s)
    taken = arm.physics_steps - steps0
    full = 3600.0 / cfg.plant.timestep_s
    assert 0 < taken < 0.001 * full
    # and the arm is still at rest afterwards
    assert np.abs(arm.joint_speeds_deg_s()).max() < cfg.settle.velocity_deg_s


def test_time_scale_multiplies_the_slow_rates(cfg):
    """20 s at time_scale 10 creeps like 200 s at time_scale 1, not like 20 s."""
    fast_cfg = load_config(None, ["settle.time_scale=10"])

    def after(c, rest_s: float) -> float:
        arm = SimArm(c, seed=9)
        p = _home(c)
        p[1] += 10.0
        arm.command(p)
        arm.settle()
        arm.rest(rest_s)
        return arm.joint_angles_deg()[1]

    slow_20, slow_200, fast_20 = after(cfg, 20.0), after(cfg, 200.0), after(fast_cfg, 20.0)
    assert abs(slow_200 - slow_20) > 0.3
    assert abs(fast_20 - slow_200) < 0.2 * abs(slow_200 - slow_20)


def test_projection_matches_the_rendered_lights(cfg):
    """Centroids of the bright regions agree with ground_truth().lights_px to < 0.5 px,
    and nothing but the lights is brighter than the vision threshold."""
    arm = SimArm(cfg)
    rng = np.random.default_rng(11)
    lo, hi = np.array(cfg.targets.pressure_min_psi), np.array(cfg.targets.pressure_max_psi)
    for _ in range(4):
        p = _home(cfg)
        p[:3] = rng.uniform(lo, hi)
        arm.command(p)
        arm.settle()
        gt = arm.ground_truth()
        frames = arm.capture()
        px = np.array(gt.lights_px).reshape(2, 2, 2)
        for cam in range(2):
            img = frames.images[cam]
            n, labels, stats, _ = cv2.connectedComponentsWithStats(
                (img > cfg.vision.threshold).astype(np.uint8))
            assert n - 1 == 2, f"camera {cam + 1}: {n - 1} bright regions"
            for b in (1, 2):
                ys, xs = np.nonzero(labels == b)
                w = img[ys, xs].astype(float)
                c = np.array([(xs + 0.5) @ w, (ys + 0.5) @ w]) / w.sum()
                assert np.min(np.linalg.norm(px[cam] - c, axis=1)) < 0.5
        gm = np.array(gt.gripper_mm)
        assert np.allclose(gm, np.mean(gt.lights_mm, axis=0))
        assert np.linalg.norm(np.subtract(*gt.lights_mm)) == pytest.approx(
            cfg.lights.separation_mm, abs=1e-6)


def test_target_workspace_is_in_both_views_and_not_singular(cfg):
    """The corners of the target pressure box: lights inside both images, elbow bent,
    gripper well off joint 1's axis (not hanging straight down), and the workspace
    at the paper's scale (~750 mm) along every world axis."""
    arm = SimArm(cfg)
    lo, hi = cfg.targets.pressure_min_psi, cfg.targets.pressure_max_psi
    grippers = []
    for corner in itertools.product(*zip(lo, hi)):
        p = _home(cfg)
        p[:3] = corner
        arm.command(p)
        assert arm.settle().settled
        gt = arm.ground_truth()
        assert gt.joint_angles_deg[2] > 15.0, gt.joint_angles_deg  # elbow never straight
        axis = np.asarray(gt.joint_positions_mm[0])[:2]
        assert np.hypot(*(np.asarray(gt.gripper_mm[:2]) - axis)) > 100.0
        for k, (x, y) in enumerate(gt.lights_px):
            cam = cfg.camera1 if k < 2 else cfg.camera2
            assert 20 < x < cam.width_px - 20 and 20 < y < cam.height_px - 20
        grippers.append(gt.gripper_mm)
    span = np.ptp(np.array(grippers), axis=0)
    assert np.all((span > 550.0) & (span < 1100.0)), span


def test_tube_model_closed_form_rest_matches_stepping(cfg):
    """advance_slow (used by rest) lands where 100 s of control periods land."""
    from softarm_cli.arm.sim.tubes import TubeModel

    stepped, closed = TubeModel(cfg), TubeModel(cfg)
    for tm in (stepped, closed):
        tm.set_command([40.0, 20.0, 45.0, 30.0, 10.0])
        for _ in range(50):  # 0.5 s: the valves arrive, the tubes warm
            tm.advance(0.01)
    for _ in range(10_000):
        stepped.advance(0.01)
    closed.advance_slow(100.0)
    assert np.allclose(stepped.effective_psi(), closed.effective_psi(), atol=1e-6)
    assert np.allclose(stepped.temperature_c(), closed.temperature_c(), atol=1e-9)
    assert not np.allclose(closed.effective_psi(), closed.hysteresis_psi)  # it did creep


def test_tube_model_fused_period_equals_advance_then_linearise(cfg):
    """The physics loop's one call per period gives, bit for bit, what advancing and then
    linearising give (valve lag, plays, heating, creep all moving, angles changing)."""
    from softarm_cli.arm.sim.tubes import TubeModel

    apart, fused = TubeModel(cfg), TubeModel(cfg)
    rng = np.random.default_rng(5)
    for period in range(300):
        if period % 60 == 0:
            cmd = rng.uniform(10.0, 50.0, 5).tolist()
            apart.set_command(cmd)
            fused.set_command(cmd)
        theta = rng.uniform(-0.6, 0.6, 5).tolist()
        apart.advance(0.01)
        assert fused.advance_linearised(0.01, theta) == apart.linearised(theta)
    assert fused.valve == apart.valve and fused.creep == apart.creep
    assert fused.rise == apart.rise and max(fused.rise) > 0.0  # the tubes warmed


def test_tube_torque_follows_eq_2(cfg):
    """Balanced pressures give no torque at 0; more tube-1 pressure pulls theta positive;
    the pair is a spring (negative slope) whose stiffness grows with total pressure."""
    from softarm_cli.arm.sim.tubes import TubeModel

    tm = TubeModel(cfg)
    tm.reset([t / 2 for t in cfg.arm.total_pressure_psi])  # both tubes at the same pressure
    tau, dtau = tm.torque(np.zeros(5))
    assert np.allclose(tau, 0.0, atol=1e-9) and np.all(dtau < 0)
    tm.reset([40.0] * 5)
    tau_up, _ = tm.torque(np.zeros(5))
    assert np.all(tau_up > 0)
    # numerical derivative agrees with the analytic one
    th = np.full(5, 0.2)
    h = 1e-6
    num = (tm.torque(th + h)[0] - tm.torque(th - h)[0]) / (2 * h)
    assert np.allclose(num, tm.torque(th)[1], rtol=1e-5)
    soft = TubeModel(load_config(None, ["arm.total_pressure_psi=[30, 30, 30, 30, 30]",
                                        "arm.home_pressure_psi=[15, 15, 15, 15, 15]",
                                        "targets.pressure_min_psi=[10, 10, 10]",
                                        "targets.pressure_max_psi=[20, 20, 20]"]))
    assert np.all(soft.stiffness(np.zeros(5)) < tm.stiffness(np.zeros(5)))


class _BlindArm:
    """A real SimArm that, like a real arm without encoders, reports no ground truth."""

    def __init__(self, arm: SimArm) -> None:
        self._arm = arm
        self.n_joints = arm.n_joints
        self.pressure_max_psi = arm.pressure_max_psi

    def __getattr__(self, name):
        return getattr(self._arm, name)

    def ground_truth(self):
        return None


def test_characterize_needs_ground_truth(cfg):
    from softarm_cli.errors import UsageError

    blind = _BlindArm(SimArm(cfg))
    with pytest.raises(UsageError, match="joint angles"):
        characterize_hysteresis(blind, cfg, joint=1, steps=4)
    with pytest.raises(UsageError, match="joint"):
        characterize_drift(SimArm(cfg), cfg, joint=6)


def test_plot_characterization_writes_pngs(cfg, tmp_path):
    from softarm_cli.characterize_figures import plot_characterization

    arm = SimArm(cfg)
    results = {
        "hysteresis": characterize_hysteresis(arm, cfg, joint=4, steps=6),
        "relaxation": characterize_relaxation(arm, cfg, joint=4, duration_s=30.0, sample_s=10.0),
        "drift": characterize_drift(arm, cfg, joint=4, cycles=3, rest_s=600.0),
    }
    for kind, res in results.items():
        out = plot_characterization(kind, res, tmp_path / f"{kind}.png")
        data = out.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_rest_right_after_a_command_arrives_at_rest(cfg):
    """A long rest straight after a big command ends at rest where settling would."""
    results = []
    for settle_first in (True, False):
        arm = SimArm(cfg, seed=12)
        p = _home(cfg)
        p[:3] = (38.0, 52.0, 54.0)
        arm.command(p)
        if settle_first:
            arm.settle()
        t0 = arm.now()
        arm.rest(600.0)
        assert arm.now() - t0 == pytest.approx(600.0, abs=0.02)
        assert np.abs(arm.joint_speeds_deg_s()).max() < cfg.settle.velocity_deg_s
        results.append(arm.joint_angles_deg())
    assert np.allclose(results[0], results[1], atol=0.1)

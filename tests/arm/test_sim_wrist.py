"""The simulated wrist is the paper's differential (Fig. 10), on real MuJoCo: pitch follows
P4 + P5, roll P4 - P5; +d on joint 4 with -d on joint 5 rolls the gripper with little
pitch, one joint alone moves both, and Table I's ranges hold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm_cli.arm.sim import SimArm
from softarm_cli.arm.sim.model import JOINTS, WRIST_TENDONS, actuator_angles
from softarm_cli.config import load_config

PITCH, ROLL = 3, 4


@pytest.fixture(scope="module")
def cfg():
    return load_config(None)


def _at(arm: SimArm, pressures) -> np.ndarray:
    arm.command(pressures)
    arm.advance(3.0)
    arm.settle()
    return arm.joint_angles_deg()


def test_actuator_angles_of_the_differential():
    q = [0.1, 0.2, 0.3, 0.4, -0.15]
    assert actuator_angles(q) == pytest.approx([0.1, 0.2, 0.3, 0.25, 0.55])


def test_the_tube_pairs_4_and_5_drive_pitch_plus_and_minus_roll(cfg):
    arm = SimArm(cfg, seed=0)
    m, d = arm.model, arm.data
    # tendon lengths are the actuator angles, and their moments the transpose (1, 1), (1, -1)
    d.qpos[PITCH], d.qpos[ROLL] = 0.2, -0.3
    import mujoco

    mujoco.mj_forward(m, d)
    lengths = [d.ten_length[m.tendon(n).id] for n in WRIST_TENDONS]
    assert lengths == pytest.approx([0.2 - 0.3, 0.2 + 0.3])
    moment = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                            d.moment_colind)
    dof = [m.jnt_dofadr[m.joint(JOINTS[j]).id] for j in (PITCH, ROLL)]
    assert moment[3][dof].tolist() == [1.0, 1.0]
    assert moment[4][dof].tolist() == [1.0, -1.0]
    arm.close()


def test_table_one_ranges_of_the_wrist(cfg):
    arm = SimArm(cfg, seed=0)
    for j, deg in ((PITCH, 45.0), (ROLL, 90.0)):
        lo, hi = arm.model.jnt_range[arm.model.joint(JOINTS[j]).id]
        assert (math.degrees(lo), math.degrees(hi)) == pytest.approx((-deg, deg), abs=1e-3)
    arm.close()


def test_opposite_changes_roll_the_gripper_with_little_pitch(cfg):
    arm = SimArm(cfg, seed=0)
    home = np.array(cfg.arm.home_pressure_psi, dtype=float)
    q0 = _at(arm, home)
    assert 10.0 < q0[PITCH] < 30.0  # the home posture: wrist pitched up (~20 deg)
    assert abs(q0[ROLL]) < 0.5
    for d in (5.0, -5.0):
        p = home.copy()
        p[3] += d
        p[4] -= d
        q = _at(arm, p)
        roll, pitch = q[ROLL] - q0[ROLL], q[PITCH] - q0[PITCH]
        assert abs(roll) > 8.0 and np.sign(roll) == np.sign(d), (d, roll)
        assert abs(pitch) < 0.05 * abs(roll), (d, pitch, roll)  # measured ~0.15 deg of ~13
        assert np.abs(q[:3] - q0[:3]).max() < 0.5  # the arm itself stays
        q0 = _at(arm, home)
    arm.close()


def test_one_joint_alone_moves_both_pitch_and_roll(cfg):
    arm = SimArm(cfg, seed=0)
    home = np.array(cfg.arm.home_pressure_psi, dtype=float)
    q0 = _at(arm, home)
    p = home.copy()
    p[3] += 5.0
    q = _at(arm, p)
    assert q[PITCH] - q0[PITCH] > 3.0 and q[ROLL] - q0[ROLL] > 3.0
    # equal changes of both pitch the wrist without rolling it
    q0 = _at(arm, home)
    p = home.copy()
    p[3] += 3.0
    p[4] += 3.0
    q = _at(arm, p)
    pitch, roll = q[PITCH] - q0[PITCH], q[ROLL] - q0[ROLL]
    assert pitch > 3.0 and abs(roll) < 0.1 * pitch, (pitch, roll)
    arm.close()

"""The simulated gripper: ``set_gripper`` moves both fingers to the gap the config
gives for that state, read from MuJoCo's own joint positions (ground truth)."""

from __future__ import annotations

import pytest

from softarm_cli.arm.sim import SimArm
from softarm_cli.arm.sim.model import FINGER_JOINTS
from softarm_cli.config import load_config


def _finger_gap_mm(arm: SimArm) -> float:
    """The distance between the fingers, mm: each slides its half of the gap (m)."""
    m = arm.model
    return 1000.0 * sum(float(arm.data.qpos[m.jnt_qposadr[m.joint(n).id]])
                        for n in FINGER_JOINTS)


def test_set_gripper_moves_the_fingers_to_the_configured_gap():
    cfg = load_config(None)
    closed, opened = cfg.plant.gripper_closed_mm, cfg.plant.gripper_open_mm
    assert opened - closed > 10.0  # the two states are told apart by more than the slack
    arm = SimArm(cfg, seed=0)
    try:
        assert _finger_gap_mm(arm) == pytest.approx(opened, abs=0.5)  # it starts open
        arm.set_gripper(True)
        arm.settle()
        assert _finger_gap_mm(arm) == pytest.approx(closed, abs=0.5)
        arm.command([40.0, 45.0, 20.0, 35.0, 25.0])  # held closed while the arm moves
        arm.settle()
        assert _finger_gap_mm(arm) == pytest.approx(closed, abs=0.5)
        arm.set_gripper(False)
        arm.settle()
        assert _finger_gap_mm(arm) == pytest.approx(opened, abs=0.5)
    finally:
        arm.close()

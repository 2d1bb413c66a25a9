"""The grasp workcell's physics on the real simulated arm: a clamp closed across the
cylinder lifts and holds it; one closed beside it does not; the position experiment's
model has no contacts at all."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_cli.arm.protocol import Workcell
from softarm_cli.arm.sim import SimArm  # before mujoco: it picks the GL backend

import mujoco  # noqa: E402, I001
from softarm_cli.arm.sim.workcell import SimWorkcell
from softarm_cli.config import load_config
from softarm_cli.sessions.demo import placement_pressures


PRESSURES = [33.6, 46.8, 50.3, 38.0, 36.0]  # inside the targets' and the roll range, psi


@pytest.fixture
def at_posture():
    """(arm, workcell): an arm with a workcell, settled with its gripper open at PRESSURES."""
    cfg = load_config()
    arm = SimArm(cfg, seed=0, workcell=True)
    cell = SimWorkcell(arm, cfg, lambda rng: placement_pressures(cfg, rng))
    arm.command(PRESSURES)
    arm.settle()
    yield arm, cell
    cell.close()
    arm.close()


def _lift(arm, dp_psi=8.0):
    p = list(arm.last_command.pressures_psi)
    p[1] += dp_psi  # upper arm swings out and up
    arm.command(p)
    arm.settle()


def test_workcell_is_the_protocol_and_only_a_workcell_model_has_contacts():
    cfg = load_config()
    with SimArm(cfg) as plain:
        assert plain.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
        names = [plain.model.body(i).name for i in range(plain.model.nbody)]
        assert "cylinder" not in names
        with pytest.raises(Exception, match="no workcell"):
            SimWorkcell(plain, cfg, None)
    with SimArm(cfg, workcell=True) as arm:
        assert not arm.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
        cell = SimWorkcell(arm, cfg, lambda rng: placement_pressures(cfg, rng))
        assert isinstance(cell, Workcell)
        assert arm.model.opt.cone == 1  # elliptic
        assert arm.model.opt.impratio == cfg.workcell.impratio
        cell.close()


def test_a_clamp_across_the_cylinder_lifts_and_holds_it(at_posture):
    arm, cell = at_posture
    placed = cell.hand_over()
    arm.rest(0.3)
    assert cell.pads_touching() == (False, False)
    arm.set_gripper(True)
    arm.rest(0.5)
    assert cell.pads_touching() == (True, True)
    _lift(arm)
    lifted = cell.cylinder_pose()
    grip0 = np.array(arm.ground_truth().gripper_mm)
    arm.rest(2.0)
    held = cell.cylinder_pose()
    grip1 = np.array(arm.ground_truth().gripper_mm)
    assert cell.pads_touching() == (True, True)
    assert held.centre_mm[2] - placed.centre_mm[2] > 20.0
    slip = np.linalg.norm((np.array(held.centre_mm) - grip1)
                          - (np.array(lifted.centre_mm) - grip0))
    assert slip < 1.0  # mm over the 2 s hold, relative to the gripper


def test_a_clamp_closed_beside_the_cylinder_leaves_it_behind(at_posture):
    arm, cell = at_posture
    placed = cell.hand_over()
    # the cylinder and its pedestal 90 mm further out along the gripper's axis: past
    # the fingertips, so the clamp closes on air in front of it
    d = arm.data
    axis = -d.xmat[arm.model.body("gripper").id].reshape(3, 3)[:, 2]
    shift = 0.09 * np.array([axis[0], axis[1], 0.0]) / np.hypot(axis[0], axis[1])
    d.qpos[cell._qadr:cell._qadr + 3] += shift
    d.mocap_pos[cell._plate] += shift
    d.mocap_pos[cell._column] += shift
    arm.mark_moved()
    arm.rest(0.3)
    arm.set_gripper(True)
    arm.rest(0.5)
    assert cell.pads_touching() == (False, False)
    _lift(arm)
    arm.rest(2.0)
    after = cell.cylinder_pose()
    # not lifted: on its pedestal, or knocked off it by the lifting gripper
    assert after.centre_mm[2] < placed.centre_mm[2] + 5.0
    assert cell.pads_touching() == (False, False)

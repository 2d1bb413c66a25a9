"""The grasp workcell's physics on the real simulated arm: a clamp closed across the
cylinder lifts and holds it; one closed beside it does not; the position experiment's
model has no contacts at all. The operator's moves: a knock lays it down, remove takes
it away (out of the closed gripper too), place_at stands it at given coordinates."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_cli.arm.protocol import Workcell
from softarm_cli.arm.sim import SimArm  # before mujoco: it picks the GL backend

import mujoco  # noqa: E402, I001
from softarm_cli.arm.sim.workcell import SimWorkcell
from softarm_cli.config import load_config
from softarm_cli.errors import ArmError
from softarm_cli.sessions.demo import placement_pressures
from softarm_cli.vision.cylinder import locate_cylinder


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


# ------------------------------------------------- remove, knock, place_at (SimWorkcell)
@pytest.fixture(scope="module")
def scene():
    """(arm, workcell) at the home posture, shared by the tests below (each places anew)."""
    cfg = load_config()
    arm = SimArm(cfg, seed=0, workcell=True)
    cell = SimWorkcell(arm, cfg, lambda rng: placement_pressures(cfg, rng))
    yield arm, cell
    cell.close()
    arm.close()


def _lean_deg(axis) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(axis[2])))))


def test_a_knock_lays_the_standing_cylinder_down_and_it_comes_to_rest(scene):
    arm, cell = scene
    placed = cell.place(3)
    arm.rest(0.3)
    assert _lean_deg(cell.cylinder_pose().axis) < 15.0  # it stands
    t0 = arm.now()
    cell.disturb("knock")
    assert arm.now() > t0  # the physics ran to bring it down
    down = cell.cylinder_pose()
    assert _lean_deg(down.axis) > 60.0
    assert down.centre_mm[2] < placed.centre_mm[2] - 20.0  # fell, off the plate or onto it
    arm.rest(0.5)
    later = cell.cylinder_pose()
    assert np.linalg.norm(np.subtract(later.centre_mm, down.centre_mm)) < 2.0  # at rest
    with pytest.raises(ArmError, match="nothing stands on the pedestal"):
        cell.disturb("knock")
    with pytest.raises(ArmError, match="mishap 'kick' is not known; allowed: knock"):
        cell.disturb("kick")
    # wherever it stood, it ends lying (a plain topple lands it upright now and then)
    for seed in range(10):
        cell.place(seed)
        arm.rest(0.1)
        cell.disturb("knock")
        assert _lean_deg(cell.cylinder_pose().axis) > 60.0, seed


def test_remove_takes_the_cylinder_out_of_the_closed_gripper_and_out_of_view(scene):
    arm, cell = scene
    cfg = cell.cfg
    arm.command(PRESSURES)
    arm.settle()
    cell.hand_over()
    arm.set_gripper(True)
    arm.rest(0.5)
    assert cell.pads_touching() == (True, True)
    cell.remove()
    arm.rest(0.3)
    assert cell.pads_touching() == (False, False)
    gone = cell.cylinder_pose()
    assert np.hypot(*gone.centre_mm[:2]) > 2000.0  # its parking spot, far from the arm
    w = cfg.workcell
    fix = locate_cylinder(arm.capture().images, (cfg.camera1, cfg.camera2), w.detect_min_grey,
                          cfg.vision.threshold, w.detect_min_area_px, w.detect_min_elongation)
    assert not fix.ok and fix.reason == "camera 1: missing; camera 2: missing"
    arm.set_gripper(False)
    arm.command(cfg.arm.home_pressure_psi)
    arm.settle()


def test_place_at_stands_it_where_asked_leaning_as_place_reports_its_lean(scene):
    arm, cell = scene
    p = cell.place_at((700.0, -40.0, 850.0), tilt_deg=8.0)
    arm.rest(0.5)
    pose = cell.cylinder_pose()
    assert np.allclose(pose.centre_mm, (700.0, -40.0, 850.0), atol=1.0)  # on its plate
    assert _lean_deg(pose.axis) == pytest.approx(8.0, abs=0.3)
    assert np.allclose(pose.axis, p.axis, atol=0.01)
    # the same sign convention as place's tilt: placing again where place put it, with
    # its reported tilt, gives its axis back (but for place's small radial lean)
    q = cell.place(5)
    again = cell.place_at(q.centre_mm, q.tilt_deg)
    assert np.degrees(np.arccos(np.dot(again.axis, q.axis))) < 1.5
    with pytest.raises(ArmError, match=r"tilt_deg = 40: at most 15.1 deg either way"):
        cell.place_at((700.0, 0.0, 850.0), tilt_deg=40.0)
    with pytest.raises(ArmError, match="puts the pedestal below the floor; at tilt 0 deg the "
                                       "centre must be at least 76 mm up"):
        cell.place_at((700.0, 0.0, 30.0))
    with pytest.raises(ArmError, match="finite numbers only"):
        cell.place_at((700.0, float("nan"), 850.0))


def test_a_workcell_without_a_placement_rule_places_only_at_coordinates():
    cfg = load_config()
    with SimArm(cfg, workcell=True) as arm:
        cell = SimWorkcell(arm, cfg, None)
        with pytest.raises(ArmError, match="no placement rule"):
            cell.place(1)
        assert cell.place_at((650.0, 0.0, 800.0)).centre_mm == (650.0, 0.0, 800.0)
        cell.close()

"""The cameras' judgement of a grasp (vision/grasp_judge.py) on real simulated frames, each
trial checked against the simulator's ground truth; and its px <-> mm conversions against
hand-computed pinhole numbers.

The trials are staged kinematically, without networks: the gripper settled at GRASP_PSI
tells where the fingers close; the parked arm sees the cylinder put there ("placed"); the
arm goes back, the cylinder is handed to the open fingers, the clamp closes, LIFT_PSI
raises the gripper 70 mm straight up ("lifted", and the lights' u) and the hold follows
("held"). Each trial runs on its own SimArm of the same seed: the tubes' hysteresis makes
the gripper's rise at LIFT_PSI depend on the arm's history, and a fresh arm (~0.05 s to
build) is the cheapest way to give every trial the same one."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from softarm_cli.arm.sim import SimArm  # before mujoco: it picks the GL backend
from softarm_cli.arm.sim.workcell import SimWorkcell, _gripper_frame
from softarm_cli.config import CameraConfig, load_config
from softarm_cli.sessions.demo import placement_pressures
from softarm_cli.vision.cylinder import locate_cylinder
from softarm_cli.vision.grasp_judge import (JUDGE_CAUSES, GraspJudgement, judge_grasp, lift_px,
                                            px_at_depth)
from softarm_cli.vision.lights import locate

# one xdist worker for this module, so that its module fixture (trials) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("grasp-judge")

SEED = 3
GRASP_PSI = np.array([33.6, 46.8, 50.3, 38.0, 36.0])  # inside the targets' and the roll range
# GRASP_PSI with joints 2 and 3 changed so that, with the cylinder held and this history,
# the gripper rises 70 mm (the demo's descent_mm) straight up: found by a Newton search
# on the simulator (measured: (0.0, 0.0, 70.4) mm)
LIFT_PSI = GRASP_PSI + np.array([0.0, -3.12, 6.54, 0.0, 0.0])
KNOCK_RAD_S = 6.0  # tips the cylinder off its stand (4 rad/s leaves it leaning on it)


@dataclass
class Trial:
    frames: dict  # "placed" / "lifted" / "held" -> (image 1, image 2)
    fix: object  # CylinderFix of the placed frames
    lights: dict  # "lifted" / "held" -> u or None
    judgement: GraspJudgement
    truth_success: bool
    truth_lift_mm: float  # held centre above placed, ground truth
    truth_slip_mm: float  # relative to the lights' midpoint, over the hold
    pads: tuple


def _judge(cfg, t: Trial, **changes) -> GraspJudgement:
    f, u = dict(t.frames), dict(t.lights)
    for k, v in changes.items():
        (f if k.endswith("images") else u)[k.split("_")[0]] = v
    return judge_grasp(f["placed"], t.fix, f["lifted"], u["lifted"], f["held"], u["held"],
                       (cfg.camera1, cfg.camera2), cfg.workcell, cfg.vision.threshold)


def _stage(cfg, case: str) -> Trial:
    """One trial (module docstring): "success"; "knocked" (knocked off its stand after the
    look, the clamp closes on air); "dropped" (gripper opened half-way through the hold);
    "beside" (the cylinder stands 90 mm further out than the fingers reach: they close on
    air in front of it); "slid" (the gripper opened for 60 ms in the middle of the hold:
    the cylinder slides down and is caught again)."""
    w = cfg.workcell
    with SimArm(cfg, seed=SEED, workcell=True) as arm:
        cell = SimWorkcell(arm, cfg, lambda rng: placement_pressures(cfg, rng))
        d = arm.data
        q, dq = slice(cell._qadr, cell._qadr + 7), slice(cell._dadr, cell._dadr + 6)
        arm.command(GRASP_PSI)
        arm.settle()
        frame = _gripper_frame(arm)
        g = frame[1]
        out = np.array([g[0], g[1], 0.0]) / math.hypot(g[0], g[1])  # the arm's reach
        arm.command(cfg.arm.home_pressure_psi)
        arm.settle()
        cell._put(*frame, True, 0.0)
        if case == "beside":
            d.qpos[cell._qadr:cell._qadr + 3] += 0.09 * out
            d.mocap_pos[cell._plate] += 0.09 * out
            d.mocap_pos[cell._column] += 0.09 * out
            arm.mark_moved()
        arm.rest(0.3)
        start = cell.cylinder_pose()
        standing = d.qpos[q].copy()
        placed = arm.capture().images
        fix = locate_cylinder(placed, (cfg.camera1, cfg.camera2), w.detect_min_grey,
                              cfg.vision.threshold, w.detect_min_area_px, w.detect_min_elongation)
        assert fix.ok, fix.reason
        if case == "knocked":
            # tipped outwards about its foot: spun about the horizontal across the reach
            d.qvel[dq] = np.r_[KNOCK_RAD_S * 0.06 * out, KNOCK_RAD_S * np.cross([0, 0, 1.0], out)]
            arm.mark_moved()
            arm.rest(1.0)
        else:
            # taken away while the arm goes to the grasp posture (it would sweep through it)
            d.qpos[q] = [3.0, 3.0, 0.1, 1.0, 0.0, 0.0, 0.0]
            d.qvel[dq] = 0.0
            arm.mark_moved()
        arm.command(GRASP_PSI)
        arm.settle()
        if case == "beside":
            d.qpos[q] = standing
            d.qvel[dq] = 0.0
            arm.mark_moved()
        elif case != "knocked":
            cell.hand_over()
        arm.rest(0.3)
        arm.set_gripper(True)
        arm.rest(0.5)
        arm.command(LIFT_PSI)
        arm.settle()
        lifted = arm.capture()
        lifted_pose, lifted_grip = cell.cylinder_pose(), arm.ground_truth().gripper_mm
        if case == "dropped":
            arm.rest(0.5 * w.hold_s)
            arm.set_gripper(False)
            arm.rest(0.5 * w.hold_s)
        elif case == "slid":
            arm.rest(0.5 * w.hold_s)
            arm.set_gripper(False)
            arm.rest(0.06)
            arm.set_gripper(True)
            arm.rest(0.5 * w.hold_s)
        else:
            arm.rest(w.hold_s)
        held = arm.capture()
        held_pose, held_grip = cell.cylinder_pose(), arm.ground_truth().gripper_mm
        pads = cell.pads_touching()
        cell.close()
    lift = held_pose.centre_mm[2] - start.centre_mm[2]
    slip = float(np.linalg.norm(np.subtract(held_pose.centre_mm, held_grip)
                                - np.subtract(lifted_pose.centre_mm, lifted_grip)))
    # the demo's ground truth (both pads on it, lifted enough) and the same slip bound
    truth = all(pads) and lift >= w.success_lift_mm and slip <= w.judge_slip_mm
    t = Trial({"placed": placed, "lifted": lifted.images, "held": held.images}, fix,
              {"lifted": locate(lifted, cfg.vision).u, "held": locate(held, cfg.vision).u},
              None, truth, lift, slip, pads)
    t.judgement = _judge(cfg, t)
    return t


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def trials(cfg):
    return {case: _stage(cfg, case) for case in ("success", "knocked", "dropped", "beside",
                                                  "slid")}


# ----------------------------------------------------------------------------- real trials
@pytest.mark.slow
def test_a_lifted_and_held_cylinder_is_a_success(cfg, trials):
    t = trials["success"]
    j = t.judgement
    assert t.truth_success and t.truth_lift_mm > 70.0 and t.truth_slip_mm < 2.0
    assert j.success and j.cause == "", j
    # measured: rise 18.3 / 22.4 px (shown, not judged) of 12.9 / 13.2 for 50 mm straight up;
    # slip 0.24 / 0.17 px of 3.3 / 3.5
    for rise, need in zip(j.rise_px, j.rise_needed_px):
        assert rise > need + 3.0
    for slip, bound in zip(j.slip_px, j.slip_bound_px):
        assert slip < 0.3 * bound
    assert j.table_clear == (True, True)
    assert j.rise_mm == pytest.approx(t.truth_lift_mm, abs=10.0)  # measured 84.5 vs 87.7
    assert j.shift_mm < 0.6 * cfg.workcell.cylinder_diameter_mm  # measured 19 mm
    assert j.slip_mm == pytest.approx(t.truth_slip_mm, abs=3.0)


@pytest.mark.slow
def test_a_knocked_over_cylinder_is_not_seen_lifted(cfg, trials):
    t = trials["knocked"]
    assert not t.truth_success and t.pads == (False, False)
    assert t.truth_lift_mm < -500.0  # off its stand, on the floor, out of both views
    assert not t.judgement.success
    assert t.judgement.cause == "cylinder not seen"


@pytest.mark.slow
def test_a_cylinder_dropped_during_the_hold_slipped(cfg, trials):
    t = trials["dropped"]
    assert not t.truth_success and t.pads == (False, False)
    j = t.judgement
    assert not j.success and j.cause == "grasp slipped"
    # it was lifted with the gripper first: that is what tells a slip from no lift
    assert j.lifted_rise_mm > cfg.workcell.success_lift_mm


@pytest.mark.slow
def test_a_grasp_beside_it_leaves_it_standing_on_a_table_not_clear(cfg, trials):
    t = trials["beside"]
    assert not t.truth_success and t.pads == (False, False)
    assert abs(t.truth_lift_mm) < 1.0  # still standing on its stand
    j = t.judgement
    assert not j.success and j.cause == "not lifted"
    assert j.rise_px == pytest.approx((0.0, 0.0), abs=0.5)
    assert j.table_clear == (False, False)


@pytest.mark.slow
def test_a_cylinder_that_slid_in_the_fingers_slipped_by_about_its_true_slip(cfg, trials):
    t = trials["slid"]
    # caught again, still lifted by more than demanded and held by both pads: only the
    # slip tells it from a success (measured: 25 mm true, 29 mm seen)
    assert all(t.pads) and t.truth_lift_mm > cfg.workcell.success_lift_mm
    assert t.truth_slip_mm > 2 * cfg.workcell.judge_slip_mm and not t.truth_success
    j = t.judgement
    assert not j.success and j.cause == "grasp slipped"
    assert all(s > b for s, b in zip(j.slip_px, j.slip_bound_px))
    assert j.slip_mm == pytest.approx(t.truth_slip_mm, rel=0.3)


@pytest.mark.slow
def test_every_trial_agrees_with_ground_truth(trials):
    assert {c: t.judgement.success for c, t in trials.items()} == \
        {c: t.truth_success for c, t in trials.items()}
    assert all(t.judgement.cause in ("",) + JUDGE_CAUSES for t in trials.values())


# ------------------------------------------------- the same frames, with something changed
@pytest.mark.slow
def test_lost_lights_leave_the_slip_unmeasured(cfg, trials):
    j = _judge(cfg, trials["success"], held_lights=None)
    assert not j.success and j.cause == "lights lost"
    assert math.isnan(j.slip_mm)


def _paint(images, box_of, grey: int = 150):
    """Copies of ``images`` with a grey rectangle per camera (x0, y0, x1, y1 from ``box_of(i)``)."""
    out = []
    for i, img in enumerate(images):
        img = img.copy()
        x0, y0, x1, y1 = box_of(i)
        img[y0:y1, x0:x1] = grey
        out.append(img)
    return tuple(out)


@pytest.mark.slow
def test_a_grey_object_far_from_the_gripper_and_the_stand_does_not_count(cfg, trials):
    t = trials["success"]
    held = _paint(t.frames["held"], lambda i: (40, 40, 52, 80))  # 12 x 40 px, upright
    j = _judge(cfg, t, held_images=held)
    assert j.success, j
    assert j.rise_px == pytest.approx(t.judgement.rise_px, abs=1e-9)


@pytest.mark.slow
def test_something_grey_left_where_it_stood_is_a_table_not_clear(cfg, trials):
    t = trials["success"]
    w = cfg.workcell
    # the placed cylinder's lowest 6 rows, copied into the held frames: a piece left behind
    held = []
    for img, placed, s in zip(t.frames["held"], t.frames["placed"], t.fix.sightings):
        mask = (placed >= w.detect_min_grey) & (placed < cfg.vision.threshold)
        ys, xs = np.nonzero(mask)
        near = np.hypot(xs + 0.5 - s.centre_px[0], ys + 0.5 - s.centre_px[1]) < s.length_px
        ys, xs = ys[near], xs[near]
        low = ys >= ys.max() - 5
        img = img.copy()
        img[ys[low], xs[low]] = placed[ys[low], xs[low]]
        held.append(img)
    j = _judge(cfg, t, held_images=tuple(held))
    assert not j.success and j.cause == "table not clear"
    assert j.table_clear == (False, False)
    assert j.rise_px == pytest.approx(t.judgement.rise_px, abs=1e-9)  # the held one still rose


# ----------------------------------------------------------------------------- px <-> mm
def _camera(position, look_at):
    return CameraConfig(position_mm=list(position), look_at_mm=list(look_at), fovy_deg=30.0,
                        width_px=565, height_px=350)


F_PX = 175.0 / math.tan(math.radians(15.0))  # focal length of a 350 px high, 30 deg camera


def test_a_lift_seen_face_on_is_f_times_lift_over_depth():
    cam = _camera((0.0, -2000.0, 0.0), (0.0, 0.0, 0.0))  # level, looking along +y
    up, n = lift_px(cam, (0.0, 0.0, 0.0), 50.0)
    assert n == pytest.approx(F_PX * 50.0 / 2000.0, rel=1e-12)  # 16.33 px
    assert up == pytest.approx((0.0, -1.0), abs=1e-12)  # world up is image -y
    assert px_at_depth(cam, (0.0, 0.0, 0.0), 10.0) == pytest.approx(F_PX * 10.0 / 2000.0)
    # depth is along the line of sight, not the distance: 300 mm aside, the same depth
    assert px_at_depth(cam, (300.0, 0.0, 0.0), 10.0) == pytest.approx(F_PX * 10.0 / 2000.0)


def test_a_lift_seen_from_45_degrees_above_is_foreshortened():
    # camera 2000 mm back and 2000 mm up, looking at the origin: up_cam = (0, 1, 1)/sqrt2,
    # forward = (0, 1, -1)/sqrt2; a point h above the origin is at y_cam = h/sqrt2 and
    # depth (4000 - h)/sqrt2, so it rises f h / (4000 - h) px in the image
    cam = _camera((0.0, -2000.0, 2000.0), (0.0, 0.0, 0.0))
    up, n = lift_px(cam, (0.0, 0.0, 0.0), 50.0)
    assert n == pytest.approx(F_PX * 50.0 / 3950.0, rel=1e-12)  # 8.27 px
    assert up == pytest.approx((0.0, -1.0), abs=1e-12)
    depth = 4000.0 / math.sqrt(2.0)
    assert px_at_depth(cam, (0.0, 0.0, 0.0), 10.0) == pytest.approx(F_PX * 10.0 / depth)  # 2.31


def test_the_default_cameras_demand_about_13_px_for_50_mm_and_allow_about_3_px_slip():
    cfg = load_config()
    w = cfg.workcell
    assert w.judge_slip_mm == 10.0
    centre = (840.0, 73.0, 1064.0)  # a placement of the demo's workspace
    for cam in (cfg.camera1, cfg.camera2):
        _, n = lift_px(cam, centre, w.success_lift_mm)
        assert 11.0 < n < 15.0
        assert 3.0 < px_at_depth(cam, centre, w.judge_slip_mm) < 4.0

"""The cylinder detector against the simulator's projection of the real cylinder: rendered
by the simulated cameras with CCD noise, from the parked arm, at workcell placements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm_cli.arm.sim import SimArm
from softarm_cli.arm.sim.workcell import SimWorkcell
from softarm_cli.config import load_config
from softarm_cli.sessions.demo import placement_pressures
from softarm_cli.vision.cylinder import detect_cylinder, locate_cylinder


def _locate(cfg, images):
    w = cfg.workcell
    return locate_cylinder(images, (cfg.camera1, cfg.camera2), w.detect_min_grey,
                           cfg.vision.threshold, w.detect_min_area_px, w.detect_min_elongation)


def test_centre_and_axis_match_the_projection_within_2_px_and_3_deg():
    cfg = load_config()
    with SimArm(cfg, seed=5, workcell=True) as arm:
        cell = SimWorkcell(arm, cfg, lambda rng: placement_pressures(cfg, rng))
        arm.settle()
        worst_px, worst_deg, worst_mm = 0.0, 0.0, 0.0
        for seed in range(6):
            cell.place(seed)
            arm.rest(0.3)
            pose = cell.cylinder_pose()
            fix = _locate(cfg, arm.capture().images)
            assert fix.ok, fix.reason
            c, a = np.array(pose.centre_mm), np.array(pose.axis)
            for s, pr in zip(fix.sightings, arm.project(np.array([c, c + 50.0 * a]))):
                d = (pr[1] - pr[0]) / np.linalg.norm(pr[1] - pr[0])
                worst_px = max(worst_px, float(np.linalg.norm(np.subtract(s.centre_px, pr[0]))))
                worst_deg = max(worst_deg, math.degrees(math.acos(min(1.0, abs(d @ s.axis)))))
            worst_mm = max(worst_mm, float(np.linalg.norm(np.subtract(fix.centre_mm, c))))
            assert math.degrees(math.acos(min(1.0, float(np.dot(fix.axis, a))))) < 3.0
        cell.close()
    assert worst_px < 2.0
    assert worst_deg < 3.0
    assert worst_mm < 6.0  # about 2 px at ~3 mm per px


def test_an_empty_frame_and_a_round_blob_are_not_a_cylinder():
    cfg = load_config()
    w = cfg.workcell
    dark = np.full((350, 565), 12, np.uint8)
    s = detect_cylinder(dark, 1, w.detect_min_grey, 200, w.detect_min_area_px,
                        w.detect_min_elongation)
    assert s.status == "missing" and s.centre_px is None
    blob = dark.copy()
    yy, xx = np.mgrid[:350, :565]
    blob[(xx - 300) ** 2 + (yy - 150) ** 2 < 12 ** 2] = 120
    s = detect_cylinder(blob, 1, w.detect_min_grey, 200, w.detect_min_area_px,
                        w.detect_min_elongation)
    assert s.status == "occluded"
    bar = dark.copy()
    bar[100:160, 200:215] = 120  # 15 x 60 px, upright
    s = detect_cylinder(bar, 2, w.detect_min_grey, 200, w.detect_min_area_px,
                        w.detect_min_elongation)
    assert s.status == "ok"
    assert s.centre_px == pytest.approx((207.5, 130.0), abs=1e-6)
    assert s.axis == pytest.approx((0.0, -1.0), abs=1e-6)
    fix = _locate(cfg, (bar, dark))
    assert not fix.ok and "camera 2: missing" in fix.reason

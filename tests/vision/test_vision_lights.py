"""Light detection on synthetic frames: sub-pixel accuracy, the pixel convention, the
failure statuses (missing, merged, extra), ordering, locate() and drawing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm_cli.arm.protocol import Frames
from softarm_cli.config import load_config
from softarm_cli.errors import SoftarmError
from softarm_cli.vision.lights import (STATUSES, FrameDetection, Sighting, detect_lights,
                                       draw_detections, locate)

CFG = load_config(None).vision


def _pair(rng, r, sep=(10.0, 25.0)):
    """Two lights of radius r at random sub-pixel positions well inside the frame."""
    x, y = rng.uniform(40, 520), rng.uniform(40, 310)
    ang, d = rng.uniform(0, math.pi), rng.uniform(*sep)
    return [(x, y, r), (x + d * math.cos(ang), y + d * math.sin(ang), r)]


def _errors(det: FrameDetection, lights) -> list[float]:
    truth = sorted((x, y) for x, y, _ in lights)
    return [math.hypot(px - tx, py - ty) for (px, py), (tx, ty) in zip(det.lights_px, truth)]


@pytest.mark.parametrize("kind,radius,gain", [
    ("disc", 1.6, 1.0), ("disc", 2.2, 1.0), ("disc", 3.0, 1.0),
    ("gauss", 2.0, 1.5), ("gauss", 2.5, 3.0),
])
def test_subpixel_centroid_error_under_a_tenth_of_a_pixel(render, kind, radius, gain):
    rng = np.random.default_rng(11)
    errs = []
    for _ in range(40):
        lights = _pair(rng, radius)
        det = detect_lights(render(lights, rng=rng, kind=kind, gain=gain, noise=2.0), CFG, 1)
        assert det.status == "ok", det
        errs += _errors(det, lights)
    assert max(errs) < 0.1, f"max centroid error {max(errs):.3f} px"


def test_binary_centroid_would_not_be_good_enough(render):
    """The anti-aliased edge matters: the centroid of the thresholded pixels alone is off
    by much more than the weighted one (guards the test above against being trivial)."""
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(40):
        x, y = rng.uniform(40, 520), rng.uniform(40, 310)
        img = render([(x, y, 2.0)], rng=rng)
        jj, ii = np.nonzero(img >= CFG.threshold)
        errs.append(math.hypot(ii.mean() + 0.5 - x, jj.mean() + 0.5 - y))
    assert np.median(errs) > 0.1


def test_pixel_centre_convention():
    """Pixel (i, j) has its centre at (i + 0.5, j + 0.5): a lit 3x3 block over columns
    10-12 and rows 20-22 is centred at (11.5, 21.5); another block sits at (31.5, 41.5)."""
    img = np.full((350, 565), 10, np.uint8)
    img[20:23, 10:13] = 250
    img[40:43, 30:33] = 250
    det = detect_lights(img, CFG, 2)
    assert det.status == "ok" and det.camera == 2
    assert det.lights_px[0] == pytest.approx((11.5, 21.5), abs=1e-9)
    assert det.lights_px[1] == pytest.approx((31.5, 41.5), abs=1e-9)
    assert det.areas_px == (9.0, 9.0)


def test_one_light_off_frame_is_missing(render):
    rng = np.random.default_rng(5)
    img = render([(300.2, 120.7, 2.0), (-15.0, 130.0, 2.0)], rng=rng)
    det = detect_lights(img, CFG, 1)
    assert det.status == "missing"
    assert len(det.lights_px) == 1
    assert det.lights_px[0] == pytest.approx((300.2, 120.7), abs=0.1)


def test_light_cut_by_the_frame_edge_is_not_counted(render):
    """Half a light has a biased centroid; it counts as missing, not as a light."""
    rng = np.random.default_rng(6)
    img = render([(300.2, 120.7, 2.5), (564.8, 200.3, 2.5)], rng=rng)
    det = detect_lights(img, CFG, 1)
    assert det.status == "missing" and len(det.lights_px) == 1


def test_no_lights_is_missing(render):
    rng = np.random.default_rng(7)
    det = detect_lights(render([], rng=rng), CFG, 1)
    assert det.status == "missing" and det.lights_px == () and det.areas_px == ()


@pytest.mark.parametrize("radius", [2.0, 2.5, 3.0])
def test_overlapping_lights_are_merged(render, radius):
    rng = np.random.default_rng(8)
    for _ in range(10):
        x, y, ang = rng.uniform(40, 520), rng.uniform(40, 310), rng.uniform(0, math.pi)
        d = rng.uniform(1.35, 1.9) * radius  # overlapping discs: one elongated region
        img = render([(x, y, radius), (x + d * math.cos(ang), y + d * math.sin(ang), radius)],
                     rng=rng)
        det = detect_lights(img, CFG, 1)
        assert det.status == "merged", (d / radius, det)
        assert len(det.lights_px) == 1


def test_lone_light_is_missing_not_merged(render):
    """A single compact light (near or far) must not be mistaken for a merged pair."""
    rng = np.random.default_rng(9)
    for radius in (1.6, 2.0, 2.5):
        for _ in range(10):
            img = render([(rng.uniform(40, 520), rng.uniform(40, 310), radius)], rng=rng)
            assert detect_lights(img, CFG, 1).status == "missing"


def test_extra_bright_region_is_a_failed_detection_reporting_the_two_brightest(render):
    rng = np.random.default_rng(10)
    bright = [(200.3, 100.6, 2.5), (221.8, 110.1, 2.5)]
    stray = (400.5, 250.5, 1.3)  # a small reflection, above threshold but fainter in total
    det = detect_lights(render(bright + [stray], rng=rng), CFG, 1)
    assert det.status == "extra"
    assert len(det.lights_px) == 2
    assert max(_errors(det, bright)) < 0.1
    s = locate(Frames(0.0, (render(bright + [stray], rng=rng), render(bright, rng=rng))), CFG)
    assert not s.ok and s.u is None and s.orientation is None
    assert "camera 1: extra" in s.reason


def test_lights_are_ordered_by_x_then_y(render):
    rng = np.random.default_rng(12)
    a, b = (300.4, 200.2, 2.0), (280.9, 150.6, 2.0)
    d1 = detect_lights(render([a, b], rng=np.random.default_rng(1)), CFG, 1)
    d2 = detect_lights(render([b, a], rng=np.random.default_rng(1)), CFG, 1)
    assert d1 == d2
    assert d1.lights_px[0][0] < d1.lights_px[1][0]
    # vertically aligned lights: ordered by y
    c, d = (100.5, 220.3, 2.0), (100.5, 180.7, 2.0)
    det = detect_lights(render([c, d], rng=rng, noise=0.0), CFG, 1)
    assert det.lights_px[0][1] < det.lights_px[1][1]


def test_locate_gives_midpoints_and_unit_orientation(render):
    rng = np.random.default_rng(13)
    cam1, cam2 = _pair(rng, 2.0), _pair(rng, 2.2)
    s = locate(Frames(1.0, (render(cam1, rng=rng), render(cam2, rng=rng))), CFG)
    assert isinstance(s, Sighting) and s.ok and s.reason == ""
    assert [d.camera for d in s.detections] == [1, 2]
    (a1, b1), (a2, b2) = (sorted(p[:2] for p in cam1), sorted(p[:2] for p in cam2))
    want_u = ((a1[0] + b1[0]) / 2, (a1[1] + b1[1]) / 2, (a2[0] + b2[0]) / 2, (a2[1] + b2[1]) / 2)
    assert s.u == pytest.approx(want_u, abs=0.1)
    diff = np.array([b1[0] - a1[0], b1[1] - a1[1], b2[0] - a2[0], b2[1] - a2[1]])
    assert math.isclose(float(np.linalg.norm(s.orientation)), 1.0, abs_tol=1e-12)
    assert np.asarray(s.orientation) == pytest.approx(diff / np.linalg.norm(diff), abs=0.01)
    assert s.orientation[0] >= 0 and s.orientation[2] >= 0  # sign from the x ordering


def test_locate_reports_which_camera_failed(render):
    rng = np.random.default_rng(14)
    good = render(_pair(rng, 2.0), rng=rng)
    one = render([(250.0, 150.0, 2.0)], rng=rng)
    s = locate(Frames(0.0, (good, one)), CFG)
    assert not s.ok and s.u is None and s.orientation is None
    assert s.reason.startswith("camera 2: missing") and "camera 1" not in s.reason
    s = locate(Frames(0.0, (one, one)), CFG)
    assert "camera 1: missing" in s.reason and "camera 2: missing" in s.reason


def test_never_nan_on_odd_frames(render):
    rng = np.random.default_rng(15)
    frames = [
        np.zeros((350, 565), np.uint8),
        np.full((350, 565), 255, np.uint8),  # one huge region: not a light
        rng.integers(0, 256, (350, 565), dtype=np.uint8),  # pure noise
        render([(0.5, 0.5, 3.0), (564.5, 349.5, 3.0)], rng=rng),  # corners
        render([(100.0, 100.0, 0.6), (130.0, 100.0, 0.6)], rng=rng),  # too small
        render(_pair(rng, 2.0) + _pair(rng, 2.0), rng=rng, noise=20.0),
    ]
    for img in frames:
        det = detect_lights(img, CFG, 1)
        assert det.status in STATUSES
        assert all(math.isfinite(v) for p in det.lights_px for v in p)
        s = locate(Frames(0.0, (img, img)), CFG)
        if s.ok:
            assert all(math.isfinite(v) for v in s.u + s.orientation)
        else:
            assert s.u is None and s.orientation is None and s.reason


def test_bad_images_raise_one_clear_error():
    with pytest.raises(SoftarmError, match="camera 1: expected a monochrome uint8 image"):
        detect_lights(np.zeros((350, 565), np.float32), CFG, 1)
    with pytest.raises(SoftarmError, match="camera 2"):
        detect_lights(np.zeros((350, 565, 3), np.uint8), CFG, 2)
    with pytest.raises(SoftarmError, match="expected 2 camera frames"):
        locate(Frames(0.0, (np.zeros((350, 565), np.uint8),)), CFG)


def test_draw_detections_marks_lights_and_target(render):
    rng = np.random.default_rng(16)
    lights = [(200.5, 150.5, 2.0), (230.5, 150.5, 2.0)]
    img = render(lights, rng=rng, noise=0.0)
    before = img.copy()
    det = detect_lights(img, CFG, 1)
    out = draw_detections(img, det, target_px=(400.5, 100.5))
    assert out.shape == (350, 565, 3) and out.dtype == np.uint8
    assert np.array_equal(img, before)  # the frame itself is untouched
    # green circle of radius 6 px around each light: above the light, the ring is green
    b, g, r = (int(v) for v in out[150 - 6, 200])
    assert g > 150 and g > r + 100 and g > b + 100
    # the target's yellow cross passes through its centre pixel
    b, g, r = (int(v) for v in out[100, 400 + 5])
    assert g > 150 and r > 150 and b < 100
    # away from every mark the grey frame is kept
    assert tuple(out[300, 300]) == (before[300, 300],) * 3
    # a failed detection is drawn in another colour
    miss = detect_lights(render(lights[:1], rng=rng, noise=0.0), CFG, 1)
    b, g, r = (int(v) for v in draw_detections(img, miss)[150 - 6, 200])
    assert r > 150 and g < 100


def _with_bar(img: np.ndarray, a, b, grey: int, half_width: float = 0.8) -> np.ndarray:
    """Paint a dim bar (grey level ``grey``) from light a to light b, under the lights."""
    out = img.copy()
    jj, ii = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    px, py = ii + 0.5, jj + 0.5
    (ax, ay), (bx, by) = a, b
    d = np.array([bx - ax, by - ay])
    t = np.clip(((px - ax) * d[0] + (py - ay) * d[1]) / (d @ d), 0.0, 1.0)
    dist = np.hypot(px - (ax + t * d[0]), py - (ay + t * d[1]))
    bar = (dist <= half_width) & (out < grey)
    out[bar] = grey
    return out


def test_dim_bar_between_the_lights_does_not_pull_the_centroids(render):
    """The simulator's light bar (and the gripper) touch the lights; the edge floor keeps
    them out of the weights. Without it (edge_floor_fraction = 0) they would pull."""
    import dataclasses

    rng = np.random.default_rng(17)
    no_floor = dataclasses.replace(CFG, edge_floor_fraction=0.0)
    errs, errs_no_floor = [], []
    for _ in range(20):
        lights = _pair(rng, 2.0, sep=(12.0, 20.0))
        img = _with_bar(render(lights, rng=rng, noise=1.0), lights[0][:2], lights[1][:2], grey=50)
        for cfg, out in ((CFG, errs), (no_floor, errs_no_floor)):
            det = detect_lights(img, cfg, 1)
            assert det.status == "ok"
            out += _errors(det, lights)
    assert max(errs) < 0.1, f"max error {max(errs):.3f} px with the bar"
    assert np.median(errs_no_floor) > 2 * np.median(errs)


def test_partly_hidden_light_is_missing_not_a_biased_ok(render):
    rng = np.random.default_rng(18)
    lights = [(200.3, 150.4, 2.5), (220.6, 158.2, 2.5)]
    img = render(lights, rng=rng)
    img[154:158, 217:225] = 20  # something dark in front of the top half of the right light
    det = detect_lights(img, CFG, 1)
    assert det.status == "missing" and len(det.lights_px) == 2
    s = locate(Frames(0.0, (img, render(lights, rng=rng))), CFG)
    assert not s.ok and s.u is None and "camera 1: missing (one light partly hidden" in s.reason

"""Light detection against MuJoCo's own projection of the light positions.

The issue's acceptance test: over random postures across the workspace, with the
cameras' CCD noise on (read and shot noise, blur, 8-bit), the median centroid error
of the lights found with status "ok" is at most 0.25 px and the 90th percentile at
most 0.5 px, and at least 90 % of the postures give "ok" in both cameras. Real
simulator, real renderer, real sensor model.

Two posture sets: the position experiment's (paper section III: random target
pressures for joints 1-3, wrist pitch and roll at home) carries both requirements; the
grasping-like set (wrist pitch and roll also random within +-10 psi of home) carries
the accuracy requirement. With the wrist rolled, one camera now and then sees the light
pair end-on (the lights overlap or one hides behind the light bar), which vision must
report as a failed detection rather than a biased position; so the share of "ok"
there is a property of the plant's geometry, measured by
``softarm bench vision --postures 30 --seed 2025`` rather than asserted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config
from softarm_cli.vision.lights import locate

# one xdist worker for this module, so that its module fixtures (position_postures,
# wrist_postures) are built once, not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("vision-accuracy")

POSTURES = 30


def _nearest_errors(found, projected) -> list[float]:
    """Errors (px) of two found lights against two projected ones, matched nearest."""
    f = np.asarray(found, dtype=float)
    p = np.asarray(projected, dtype=float)
    straight = np.linalg.norm(f - p, axis=1)
    crossed = np.linalg.norm(f - p[::-1], axis=1)
    return list(straight if straight.sum() <= crossed.sum() else crossed)


def _observe(wrist_psi: float, seed: int) -> list:
    """(sighting, ground truth) at POSTURES random settled postures."""
    cfg = load_config(None)
    assert cfg.ccd.enabled  # the default cameras are noisy ones
    rng = np.random.default_rng(seed)
    lo = np.asarray(cfg.targets.pressure_min_psi)
    hi = np.asarray(cfg.targets.pressure_max_psi)
    home = np.asarray(cfg.arm.home_pressure_psi)
    out = []
    arm = SimArm(cfg, seed=5)
    try:
        for _ in range(POSTURES):
            wrist = home[3:5] + rng.uniform(-wrist_psi, wrist_psi, 2)
            arm.command(np.concatenate([rng.uniform(lo, hi), wrist]).tolist())
            arm.settle()
            frames = arm.capture()
            out.append((locate(frames, cfg.vision), arm.ground_truth()))
    finally:
        arm.close()
    return out


@pytest.fixture(scope="module")
def position_postures():
    return _observe(wrist_psi=0.0, seed=2024)


@pytest.fixture(scope="module")
def wrist_postures():
    return _observe(wrist_psi=10.0, seed=2025)


@pytest.fixture(params=["position", "wrist"])
def observations(request):
    return request.getfixturevalue(f"{request.param}_postures")


def test_median_centroid_error_against_mujoco_projection(observations):
    errs = []
    for s, gt in observations:
        for cam, det in enumerate(s.detections):
            if det.status == "ok":
                errs += _nearest_errors(det.lights_px, gt.lights_px[2 * cam:2 * cam + 2])
    assert len(errs) >= 4 * POSTURES // 2, f"only {len(errs)} lights found with status ok"
    med, p90 = float(np.median(errs)), float(np.percentile(errs, 90))
    assert med <= 0.25, f"median centroid error {med:.3f} px (90th percentile {p90:.3f} px)"
    assert p90 <= 0.5, f"90th percentile centroid error {p90:.3f} px (median {med:.3f} px)"


def test_most_postures_are_seen_in_both_cameras(position_postures):
    ok = [s.ok for s, _ in position_postures]
    reasons = [s.reason for s, _ in position_postures if not s.ok]
    assert sum(ok) >= math.ceil(0.9 * len(ok)), f"{sum(ok)}/{len(ok)} ok; failures: {reasons}"


def test_visual_input_matches_the_projection_and_never_nan(observations):
    for s, gt in observations:
        if not s.ok:
            assert s.u is None and s.orientation is None and s.reason
            continue
        px = np.asarray(gt.lights_px, dtype=float)
        mid = np.concatenate([(px[0] + px[1]) / 2, (px[2] + px[3]) / 2])
        assert all(math.isfinite(v) for v in s.u + s.orientation)
        assert np.abs(np.asarray(s.u) - mid).max() < 0.5, (s.u, mid)
        diff = np.concatenate([px[1] - px[0], px[3] - px[2]])
        # identity is unknown, so compare each camera's line up to its sign
        o = np.asarray(s.orientation)
        for cam in range(2):
            a, b = o[2 * cam:2 * cam + 2], diff[2 * cam:2 * cam + 2]
            cos = abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
            assert cos > 0.99, (cam + 1, a, b)

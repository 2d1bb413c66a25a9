"""The simulated cameras' CCD model: its noise has the configured statistics, is seeded
and reproducible, blurs a little, stays 8-bit, and turns off with one key. Real
``CcdSensor`` on real arrays; the last test renders through a real SimArm."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_cli.arm.sim import SimArm
from softarm_cli.arm.sim.ccd import CcdSensor
from softarm_cli.config import load_config


def _sensor(seed: int = 0, *sets: str) -> CcdSensor:
    return CcdSensor(load_config(None, list(sets)).ccd, np.random.default_rng(seed))


@pytest.mark.parametrize("level", [0, 20, 128, 240])
def test_noise_mean_and_variance_match_the_configured_sensor(level):
    """Flat field of grey level I: mean stays I, variance I/g + (read/g)^2 + 1/12
    (rounding), with g = full_well / 255 electrons per grey level."""
    s = _sensor(1)
    flat = np.full((350, 565), level, dtype=np.uint8)
    out = np.stack([s.apply(flat) for _ in range(4)]).astype(float)
    cfg = load_config(None).ccd
    g = cfg.full_well_electrons / 255.0
    want = level / g + (cfg.read_noise_electrons / g) ** 2 + 1.0 / 12.0
    if level == 0:  # the ADC clips below 0: a one-sided (half-normal) spread
        assert 0.0 < out.mean() < 1.0
        return
    assert out.mean() == pytest.approx(level, abs=0.02)
    assert out.var() == pytest.approx(want, rel=0.05), (out.var(), want)


def test_shot_noise_grows_with_the_signal_and_read_noise_sets_the_floor():
    dark = _sensor(2, "ccd.read_noise_electrons=0").apply(np.full((200, 200), 100, np.uint8))
    noisy = _sensor(2, "ccd.read_noise_electrons=400").apply(np.full((200, 200), 100, np.uint8))
    bright = _sensor(2).apply(np.full((200, 200), 200, np.uint8))
    dim = _sensor(2).apply(np.full((200, 200), 30, np.uint8))
    assert noisy.astype(float).var() > 2 * dark.astype(float).var()
    assert bright.astype(float).var() > 2 * dim.astype(float).var()


def test_noise_is_seeded_and_reproducible():
    img = np.random.default_rng(9).integers(0, 256, (350, 565), dtype=np.uint8)
    a1, a2 = _sensor(7), _sensor(7)
    first = [a1.apply(img) for _ in range(3)]
    again = [a2.apply(img) for _ in range(3)]
    assert all(np.array_equal(x, y) for x, y in zip(first, again))
    assert not np.array_equal(first[0], first[1])  # a new draw each frame
    assert not np.array_equal(first[0], _sensor(8).apply(img))


def test_blur_spreads_a_point_and_keeps_its_light():
    img = np.zeros((41, 41), np.uint8)
    img[20, 20] = 200
    s = _sensor(0, "ccd.read_noise_electrons=0", "ccd.full_well_electrons=1e7",
                "ccd.blur_sigma_px=0.5")
    out = s.apply(img).astype(float)
    assert out[20, 20] < 200 and out[20, 21] > 0 and out[21, 20] > 0
    assert out.sum() == pytest.approx(200, abs=6)  # the blur moves light, it adds none


def test_output_is_8_bit_and_saturated_lamps_stay_at_255():
    s = _sensor(3)
    img = np.zeros((100, 100), np.uint8)
    img[40:60, 40:60] = 255
    out = s.apply(img)
    assert out.dtype == np.uint8 and out.shape == img.shape
    assert (out[45:55, 45:55] >= 250).all()


def test_one_key_turns_the_sensor_off():
    img = np.random.default_rng(1).integers(0, 256, (50, 60), dtype=np.uint8)
    assert np.array_equal(_sensor(0, "ccd.enabled=false").apply(img), img)


def test_the_simulated_cameras_deliver_the_noisy_frames():
    """A still arm: two captures differ by sensor noise alone (seeded: two arms of the
    same seed give the same frames); without the sensor they are identical."""
    cfg = load_config(None)
    frames = []
    for seed in (4, 4):
        with SimArm(cfg, seed=seed) as arm:
            arm.settle()
            frames.append([arm.capture().images for _ in range(2)])
    (a, b), (c, _) = frames
    assert not np.array_equal(a[0], b[0])
    assert all(np.array_equal(x, y) for x, y in zip(a, c))
    background = a[0][:40, :40].astype(float)  # the dim room, far from any lamp
    assert background.std() > 0.3
    with SimArm(load_config(None, ["ccd.enabled=false"]), seed=4) as arm:
        arm.settle()
        x, y = arm.capture().images, arm.capture().images
    assert all(np.array_equal(p, q) for p, q in zip(x, y))

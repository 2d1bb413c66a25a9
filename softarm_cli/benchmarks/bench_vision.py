"""``softarm bench vision``: light detection on the simulator's frames: how fast, how
accurate against the simulator's own projection, and how much a still arm's u jitters.

    softarm bench vision [--postures 30] [--jitter 30] [--frames 10] [--wrist-psi 10]
                         [--seed 2024] [--n 200] [--set ccd.enabled=false ...]

- ``timing``: microseconds per frame of ``vision.lights.detect_lights`` (one camera) and
  of ``locate`` (both cameras and u), each the mean of ``n`` calls on the frames of
  the arm at its home posture.
- ``accuracy`` (``postures`` random target postures: pressures of joints 1-3 drawn
  within ``targets.pressure_min_psi``..``max``, the wrist's within ``wrist_psi`` of
  home, 0: at home, the position experiment's postures): how often both cameras
  found the lights ("ok"), each camera's detection statuses, the light centroid errors
  against the ground truth's projection (px: median, 90th percentile, max; the found
  and projected lights matched nearest), the error of u (max-norm, px) and the time of
  ``locate`` on those frames. The postures of tests/vision/test_vision_accuracy.py
  with the default seed and ``--wrist-psi 0``.
- ``jitter`` (``jitter`` random postures, wrist at home, ``frames`` frames of the
  settled, still arm each): the standard deviation of each coordinate of u over the
  frames (px: median and 90th percentile over postures and coordinates) and the
  largest frame-to-frame span: the camera noise's share of the visual input's jitter.

The arm is the config's, made by ``arm/factory.make_arm`` (seed 5; each part its own
arm), so ``--set ccd.enabled=false`` measures the ideal render. Wall times depend on the
machine's load. Blocks for about 0.5 s per posture and 0.1 s per jitter frame.
"""

from __future__ import annotations

import time

import numpy as np

from softarm_cli.arm.factory import make_arm
from softarm_cli.config import Config
from softarm_cli.errors import UsageError
from softarm_cli.vision.lights import detect_lights, locate

ARM_SEED = 5


def _us_per_call(fn, n: int) -> float:
    fn()  # warm
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def timing(cfg: Config, n: int) -> dict:
    """Mean µs per frame of detect_lights and locate over ``n`` calls on the home frames."""
    arm = make_arm(cfg, seed=ARM_SEED)
    try:
        arm.command(list(cfg.arm.home_pressure_psi))
        arm.settle()
        frames = arm.capture()
    finally:
        arm.close()
    detect = _us_per_call(lambda: detect_lights(frames.images[0], cfg.vision, 1), n)
    pair = _us_per_call(lambda: locate(frames, cfg.vision), n)
    return {"calls": n, "detect_lights_us_per_frame": round(detect, 1),
            "locate_us_per_frame": round(pair / 2, 1), "locate_us_per_pair": round(pair, 1),
            "home_statuses": [d.status for d in locate(frames, cfg.vision).detections]}


def _posture(cfg: Config, rng, wrist_psi: float | None) -> list[float]:
    """Five pressures: joints 1-3 within the targets' range; the wrist's within
    ``wrist_psi`` of home, drawn first as tests/vision/test_vision_accuracy.py does
    (None: at home, nothing drawn)."""
    lo, hi = np.asarray(cfg.targets.pressure_min_psi), np.asarray(cfg.targets.pressure_max_psi)
    home = np.asarray(cfg.arm.home_pressure_psi, dtype=float)
    wrist = home[3:5] if wrist_psi is None else home[3:5] + rng.uniform(-wrist_psi, wrist_psi, 2)
    return np.concatenate([rng.uniform(lo, hi), wrist]).tolist()


def _nearest(found, projected) -> np.ndarray:
    """Errors (px) of two found lights against two projected ones, matched nearest."""
    f, t = np.asarray(found, dtype=float), np.asarray(projected, dtype=float)
    a, b = np.linalg.norm(f - t, axis=1), np.linalg.norm(f - t[::-1], axis=1)
    return a if a.sum() <= b.sum() else b


def accuracy(cfg: Config, postures: int, seed: int, wrist_psi: float) -> dict:
    """Centroid and u errors against the ground truth's projection (see module doc)."""
    rng = np.random.default_rng(seed)
    arm = make_arm(cfg, seed=ARM_SEED)
    errs: list[float] = []
    u_errs: list[float] = []
    ok, vision_s = 0, 0.0
    statuses: dict[str, dict[str, int]] = {"camera1": {}, "camera2": {}}
    try:
        for _ in range(postures):
            arm.command(_posture(cfg, rng, wrist_psi))
            arm.settle()
            frames = arm.capture()
            gt = arm.ground_truth()
            if gt is None:
                raise UsageError(f"bench vision: arm.backend = {cfg.arm.backend!r} gives no "
                                 "ground truth to measure against")
            t0 = time.perf_counter()
            s = locate(frames, cfg.vision)
            vision_s += time.perf_counter() - t0
            ok += s.ok
            px = np.asarray(gt.lights_px, dtype=float)
            for cam, det in enumerate(s.detections):
                counts = statuses[f"camera{cam + 1}"]
                counts[det.status] = counts.get(det.status, 0) + 1
                if det.status == "ok":
                    errs += list(_nearest(det.lights_px, px[2 * cam:2 * cam + 2]))
            if s.ok:
                mid = np.concatenate([(px[0] + px[1]) / 2, (px[2] + px[3]) / 2])
                u_errs.append(float(np.abs(np.asarray(s.u) - mid).max()))
    finally:
        arm.close()
    e = np.asarray(errs)

    def stats(x, *keys):
        if not len(x):
            return dict.fromkeys(keys)
        got = {"median": np.median(x), "p90": np.percentile(x, 90), "max": np.max(x)}
        return {k: round(float(got[k]), 4) for k in keys}

    return {"postures": postures, "wrist_psi": wrist_psi, "seed": seed,
            "ok_in_both_cameras": ok, "statuses": statuses, "lights": int(e.size),
            "centroid_error_px": stats(e, "median", "p90", "max"),
            "u_error_px": stats(np.asarray(u_errs), "median", "max"),
            "locate_us_per_frame": round(vision_s / max(postures, 1) / 2 * 1e6, 1)}


def jitter(cfg: Config, postures: int, seed: int, frames: int = 10) -> dict:
    """Per posture, the standard deviation (px) of each coordinate of u over ``frames``
    frames of the settled, still arm (postures with at least 3 frames found both lights)."""
    rng = np.random.default_rng(seed)
    sds, spans = [], []
    arm = make_arm(cfg, seed=ARM_SEED)
    try:
        for _ in range(postures):
            arm.command(_posture(cfg, rng, None))
            arm.settle()
            us = [s.u for s in (locate(arm.capture(), cfg.vision) for _ in range(frames))
                  if s.ok]
            if len(us) >= 3:
                u = np.asarray(us)
                sds.append(u.std(axis=0, ddof=1))
                spans.append(float(np.ptp(u, axis=0).max()))
    finally:
        arm.close()
    sd = np.asarray(sds)
    return {"postures": postures, "postures_used": len(sds), "frames": frames,
            "ccd_enabled": cfg.ccd.enabled,
            "sd_px_median": round(float(np.median(sd)), 5) if len(sds) else None,
            "sd_px_p90": round(float(np.percentile(sd, 90)), 5) if len(sds) else None,
            "largest_span_px": round(max(spans), 5) if spans else None}


def bench_vision(cfg: Config, postures: int = 30, jitter_postures: int = 30, frames: int = 10,
                 wrist_psi: float = 10.0, seed: int = 2024, n: int = 200,
                 say=lambda _line: None) -> dict:
    """The three parts of the module doc (``postures`` or ``jitter_postures`` 0: that part
    left out, null). ``say`` gets a progress line per part."""
    say(f"timing detection on the home frames ({n} calls)")
    out = {"ccd_enabled": cfg.ccd.enabled, "timing": timing(cfg, n)}
    out["accuracy"] = out["jitter"] = None
    if postures:
        say(f"accuracy over {postures} postures")
        out["accuracy"] = accuracy(cfg, postures, seed, wrist_psi)
    if jitter_postures:
        say(f"jitter over {jitter_postures} postures x {frames} frames")
        out["jitter"] = jitter(cfg, jitter_postures, seed, frames)
    return out

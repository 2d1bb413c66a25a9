"""Benchmark (not a test): microseconds per frame of detect_lights and locate.

Run:  python tests/vision/bench_vision.py [--sim] [--accuracy N] [--jitter N]

Synthetic 565x350 frames with two anti-aliased lights on a noisy background; with
``--sim`` also frames rendered by the MuJoCo simulator. Target: well under 2 ms a frame.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import render_frame  # noqa: E402

from softarm_cli.arm.protocol import Frames  # noqa: E402
from softarm_cli.config import load_config  # noqa: E402
from softarm_cli.vision.lights import detect_lights, locate  # noqa: E402


def _time_per_call(fn, n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim", action="store_true", help="also time frames rendered by SimArm")
    ap.add_argument("-n", type=int, default=2000)
    ap.add_argument("--accuracy", type=int, default=0, metavar="POSTURES",
                    help="also measure centroid errors against the simulator's projection "
                         "over this many random postures (as tests/vision/test_vision_accuracy.py)")
    ap.add_argument("--offsamples", type=int, default=None,
                    help="experiment: override the model's MSAA samples before rendering")
    ap.add_argument("--jitter", type=int, default=0, metavar="POSTURES",
                    help="also measure how much u of a still arm moves from frame to frame "
                         "(CCD noise on) over this many random target postures")
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--wrist-psi", type=float, default=10.0,
                    help="joints 4 and 5 random within +- this of home (0: at home)")
    args = ap.parse_args()
    cfg = load_config(None)
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(2):
        x, y = rng.uniform(60, 500), rng.uniform(60, 290)
        frames.append(render_frame([(x, y, 2.0), (x + 15.3, y + 8.7, 2.0)], rng=rng))
    fr = Frames(0.0, tuple(frames))
    us = _time_per_call(lambda: detect_lights(frames[0], cfg.vision, 1), args.n)
    print(f"synthetic: detect_lights {us:.0f} us/frame")
    us = _time_per_call(lambda: locate(fr, cfg.vision), args.n // 2)
    print(f"synthetic: locate {us / 2:.0f} us/frame ({us:.0f} us per pair)")
    if args.sim:
        from softarm_cli.arm.sim import SimArm

        arm = SimArm(cfg, seed=1)
        try:
            arm.settle()
            sim = arm.capture()
        finally:
            arm.close()
        us = _time_per_call(lambda: locate(sim, cfg.vision), args.n // 2)
        print(f"simulator: locate {us / 2:.0f} us/frame ({us:.0f} us per pair); "
              f"status {[d.status for d in locate(sim, cfg.vision).detections]}")
    if args.accuracy:
        accuracy(cfg, args.accuracy, args.seed, args.offsamples, args.wrist_psi)
    if args.jitter:
        jitter(cfg, args.jitter, args.seed)


def jitter(cfg, postures: int, seed: int, frames: int = 10) -> None:
    """Standard deviation (px) of each coordinate of u over ``frames`` frames of a settled,
    still arm, per posture: the sensor noise's share of the visual input's jitter."""
    from softarm_cli.arm.sim import SimArm

    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(cfg.targets.pressure_min_psi), np.asarray(cfg.targets.pressure_max_psi)
    home = np.asarray(cfg.arm.home_pressure_psi)
    sds, spans = [], []
    with SimArm(cfg, seed=5) as arm:
        for _ in range(postures):
            arm.command(np.concatenate([rng.uniform(lo, hi), home[3:]]).tolist())
            arm.settle()
            us = [s.u for s in (locate(arm.capture(), cfg.vision) for _ in range(frames)) if s.ok]
            if len(us) >= 3:
                u = np.asarray(us)
                sds.append(u.std(axis=0, ddof=1))
                spans.append(np.ptp(u, axis=0).max())
    sd = np.asarray(sds)
    print(f"jitter of a still arm over {len(sds)} postures x {frames} frames (ccd on: "
          f"{cfg.ccd.enabled}): sd per coordinate median {np.median(sd):.4f} px, "
          f"90th percentile {np.percentile(sd, 90):.4f} px; largest frame-to-frame span "
          f"{max(spans):.4f} px")


def accuracy(cfg, postures: int, seed: int, offsamples: int | None, wrist_psi: float) -> None:
    """Median / 90th-percentile centroid error (px) against MuJoCo's projection."""
    from softarm_cli.arm.sim import SimArm

    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(cfg.targets.pressure_min_psi), np.asarray(cfg.targets.pressure_max_psi)
    home = np.asarray(cfg.arm.home_pressure_psi)
    arm = SimArm(cfg, seed=5)
    if offsamples is not None:
        arm.model.vis.quality.offsamples = offsamples  # read when the renderer is made
    errs, u_errs, ok, statuses, t_vision = [], [], 0, {}, 0.0
    try:
        for _ in range(postures):
            p = np.concatenate([rng.uniform(lo, hi), home[3:5] + rng.uniform(-wrist_psi, wrist_psi, 2)])
            arm.command(p.tolist())
            arm.settle()
            frames = arm.capture()
            gt = arm.ground_truth()
            t0 = time.perf_counter()
            s = locate(frames, cfg.vision)
            t_vision += time.perf_counter() - t0
            ok += s.ok
            px = np.asarray(gt.lights_px)
            for cam, det in enumerate(s.detections):
                statuses[(cam + 1, det.status)] = statuses.get((cam + 1, det.status), 0) + 1
                if det.status != "ok":
                    continue
                f, t = np.asarray(det.lights_px), px[2 * cam:2 * cam + 2]
                a, b = np.linalg.norm(f - t, axis=1), np.linalg.norm(f - t[::-1], axis=1)
                errs += list(a if a.sum() <= b.sum() else b)
            if s.ok:
                mid = np.concatenate([(px[0] + px[1]) / 2, (px[2] + px[3]) / 2])
                u_errs.append(float(np.abs(np.asarray(s.u) - mid).max()))
        offs = arm.model.vis.quality.offsamples
    finally:
        arm.close()
    e = np.asarray(errs)
    print(f"accuracy over {postures} postures (wrist +-{wrist_psi:g} psi, offsamples {offs}): ok in both cameras {ok}/{postures}; "
          f"statuses {dict(sorted(statuses.items()))}")
    print(f"  light centroid error: median {np.median(e):.3f} px, 90th percentile "
          f"{np.percentile(e, 90):.3f} px, max {e.max():.3f} px over {e.size} lights")
    if u_errs:
        print(f"  u error (max-norm): median {np.median(u_errs):.3f} px, max {max(u_errs):.3f} px")
    print(f"  vision {t_vision / postures / 2 * 1e6:.0f} us/frame on simulator frames")


if __name__ == "__main__":
    main()

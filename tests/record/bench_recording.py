"""Benchmark of the MCAP recorder and reader (not a test; pytest does not collect it).

    python tests/record/bench_recording.py [--observations 600]

Writes a run shaped like training (each observation: pressure command, two 565x350
frames, lights, ground truth, move; a StepSummary with flush every 5 observations),
then reads it back. Prints the write cost per observation (PNG encode + chunking +
zstd + write) and read rates, for random-noise frames (worst case for compression)
and for a smooth rendered-like scene.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder

H, W = 350, 565


def scene_frames(rng, n):
    """Rendered-like frames: a lit gradient backdrop, a moving arm, two bright lights."""
    yy, xx = np.mgrid[0:H, 0:W]
    base = (40 + 0.1 * xx + 0.05 * yy).astype(np.uint8)
    out = []
    for i in range(n):
        img = base.copy()
        a = 2 * math.pi * i / n
        tip = (int(300 + 150 * math.cos(a)), int(170 + 100 * math.sin(a)))
        cv2.line(img, (100, 320), (280, 140), 120, 25)
        cv2.line(img, (280, 140), tip, 110, 18)
        cv2.circle(img, tip, 5, 255, -1)
        cv2.circle(img, (tip[0] - 18, tip[1] + 12), 5, 255, -1)
        out.append(cv2.GaussianBlur(img, (5, 5), 1.0))
    return out


def run(kind: str, n_obs: int, folder: Path) -> None:
    rng = np.random.default_rng(0)
    if kind == "noise":
        pool = [rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(16)]
    else:
        pool = scene_frames(rng, 16)
    path = folder / f"bench-{kind}.mcap"
    det = (ev.LightDetection(1, "ok", ((100.5, 200.25), (120.0, 210.0)), (20.0, 21.0)),
           ev.LightDetection(2, "ok", ((300.5, 100.25), (320.0, 110.0)), (19.0, 22.0)))
    rec = McapRecorder(path, "a = 1\n", {"seed": 0})
    t0 = time.perf_counter()
    obs_time = 0.0
    t = 0.0
    for m in range(n_obs):
        step = m // 5
        t += 0.7
        rec.emit(ev.PressureCommandEvent(step, m, t, (1.0, 2.0, 3.0, 4.0, 5.0), (1, 2, 3, 4, 5)))
        obs = ev.Observation(step, m, t, "fine", (pool[m % 16], pool[(m + 7) % 16]), det,
                             (1.0, 2.0, 3.0, 4.0), (0.5, 0.5, 0.5, 0.5), True, 0.5)
        a = time.perf_counter()
        rec.emit(obs)
        obs_time += time.perf_counter() - a
        rec.emit(ev.GroundTruthEvent(step, m, t, (1.0,) * 5, (20.0,) * 5,
                                     ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0)), (1.0, 2.0, 3.0)))
        rec.emit(ev.Move(step, m, t, "fine", 1, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3),
                         (1.0, 2.0, 3.0, 4.0), 3.0, 4.0, 2.5, False))
        if m % 5 == 4:
            rec.emit(ev.StepSummary(step, m, t, 2.5, 9.0, 2.0, 2.5, None, 4, 0, False, 0.9, 4,
                                    0.5, 0.01))
    rec.close()
    write_s = time.perf_counter() - t0
    size = path.stat().st_size

    a = time.perf_counter()
    r = open_recording(path)
    n_events = sum(1 for _ in r.events())
    read_all_s = time.perf_counter() - a
    a = time.perf_counter()
    n_small = sum(1 for _ in open_recording(path).events(kinds=(ev.Move, ev.StepSummary)))
    read_small_s = time.perf_counter() - a

    cut = folder / f"bench-{kind}-cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.9)])
    a = time.perf_counter()
    rc = open_recording(cut)
    n_cut = sum(1 for _ in rc.events(kinds=(ev.Observation,)))
    read_cut_s = time.perf_counter() - a

    print(f"[{kind}] {n_obs} observations, {size / 1e6:.1f} MB ({size / n_obs / 1e3:.1f} kB/obs)")
    print(f"  write: {write_s / n_obs * 1e3:.2f} ms per observation incl. its 3 small "
          f"messages and flushes ({n_obs / write_s:.0f} obs/s, "
          f"{2 * n_obs / write_s:.0f} frames/s); "
          f"emit(Observation) alone {obs_time / n_obs * 1e3:.2f} ms")
    print(f"  read all events: {n_events} events in {read_all_s:.2f} s "
          f"({2 * n_obs / read_all_s:.0f} frames/s)")
    print(f"  read Move+StepSummary only: {n_small} events in {read_small_s:.2f} s "
          f"({n_small / read_small_s:.0f} events/s)")
    print(f"  truncated (90% of file): {n_cut} observations in {read_cut_s:.2f} s "
          f"({2 * n_cut / read_cut_s:.0f} frames/s, incl. the scan)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--observations", type=int, default=600)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        for kind in ("scene", "noise"):
            run(kind, args.observations, Path(d))


if __name__ == "__main__":
    main()

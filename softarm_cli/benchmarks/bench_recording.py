"""``softarm bench recording``: the MCAP recorder and reader on their own.

    softarm bench recording [--observations 600] [--frames video,png] [--scenes scene,noise]

Writes a run shaped like training (each observation: a pressure command, two 565x350
frames, the lights, ground truth and a move; a StepSummary, and with it a flush, every
5 observations) with ``record/writer.McapRecorder``, then reads it back with
``record/reader.open_recording``: all events, only the small ones (Move and
StepSummary), and the observations of a copy cut at 90 % of its bytes (a run that
died). One row per scene and frame storage (``record.frames``): the write cost per
observation (frame encoding, chunking, zstd and the file write, on the recorder's
writer thread beside the caller; ``emit_observation_ms`` is the caller's own share)
and the read rates. Scenes: ``scene``, rendered-like frames (a lit gradient, a moving
arm, two bright lights), and ``noise``, uniform random frames (the worst case for any
compression). Wall times: they depend on the machine's load. Blocks for roughly
10-40 ms per observation and row.
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from softarm_cli.errors import UsageError
from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import FRAME_MODES, McapRecorder

H, W = 350, 565
SCENES = ("scene", "noise")
POOL = 16  # distinct frames per camera, cycled


def scene_frames(n: int) -> list[np.ndarray]:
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


def _pool(scene: str) -> list[np.ndarray]:
    if scene == "noise":
        rng = np.random.default_rng(0)
        return [rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(POOL)]
    return scene_frames(POOL)


def _write(path: Path, pool: list[np.ndarray], n_obs: int, frames: str) -> tuple[float, float]:
    """The run, written; returns (wall s from the first event to the closed file, s spent
    in emit(Observation))."""
    det = (ev.LightDetection(1, "ok", ((100.5, 200.25), (120.0, 210.0)), (20.0, 21.0)),
           ev.LightDetection(2, "ok", ((300.5, 100.25), (320.0, 110.0)), (19.0, 22.0)))
    rec = McapRecorder(path, "a = 1\n", {"seed": 0, "bench": "recording"}, frames=frames)
    t0 = time.perf_counter()
    obs_s, t = 0.0, 0.0
    for m in range(n_obs):
        step = m // 5
        t += 0.7
        rec.emit(ev.PressureCommandEvent(step, m, t, (1.0, 2.0, 3.0, 4.0, 5.0), (1, 2, 3, 4, 5)))
        obs = ev.Observation(step, m, t, "fine", (pool[m % POOL], pool[(m + 7) % POOL]), det,
                             (1.0, 2.0, 3.0, 4.0), (0.5, 0.5, 0.5, 0.5), True, 0.5)
        a = time.perf_counter()
        rec.emit(obs)
        obs_s += time.perf_counter() - a
        rec.emit(ev.GroundTruthEvent(step, m, t, (1.0,) * 5, (20.0,) * 5,
                                     ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0)), (1.0, 2.0, 3.0)))
        rec.emit(ev.Move(step, m, t, "fine", 1, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3),
                         (1.0, 2.0, 3.0, 4.0), 3.0, 4.0, 2.5, False))
        if m % 5 == 4:
            rec.emit(ev.StepSummary(step, m, t, 2.5, 9.0, 2.0, 2.5, None, 4, 0, False, 0.9, 4,
                                    0.5, 0.01))
    rec.close()
    return time.perf_counter() - t0, obs_s


def bench_one(folder: Path, scene: str, frames: str, n_obs: int) -> dict:
    """One row: ``n_obs`` observations of ``scene`` stored as ``frames``, written to
    ``folder`` and read back."""
    path = folder / f"bench-{scene}-{frames}.mcap"
    write_s, obs_s = _write(path, _pool(scene), n_obs, frames)
    size = path.stat().st_size

    a = time.perf_counter()
    n_events = n_seen = n_frames = 0
    for e in open_recording(path).events():
        n_events += 1
        if isinstance(e, ev.Observation):
            n_seen += 1
            n_frames += len(e.frames)
    read_all_s = time.perf_counter() - a
    a = time.perf_counter()
    n_small = sum(1 for _ in open_recording(path).events(kinds=(ev.Move, ev.StepSummary)))
    read_small_s = time.perf_counter() - a

    cut = folder / f"bench-{scene}-{frames}-cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.9)])
    a = time.perf_counter()
    n_cut = cut_frames = 0
    for o in open_recording(cut).events(kinds=(ev.Observation,)):
        n_cut += 1
        cut_frames += len(o.frames)
    read_cut_s = time.perf_counter() - a
    return {
        "scene": scene, "frames": frames, "observations": n_obs,
        "mb": round(size / 1e6, 3), "kb_per_observation": round(size / n_obs / 1e3, 2),
        "write_ms_per_observation": round(1e3 * write_s / n_obs, 3),
        "write_observations_per_s": round(n_obs / write_s, 1),
        "emit_observation_ms": round(1e3 * obs_s / n_obs, 3),
        "read_events": n_events, "read_observations": n_seen, "read_frames": n_frames,
        "read_s": round(read_all_s, 3),
        "read_frames_per_s": round(n_frames / read_all_s, 1),
        "read_small_events": n_small, "read_small_events_per_s": round(n_small / read_small_s, 1),
        "truncated_observations": n_cut, "truncated_frames": cut_frames,
        "truncated_s": round(read_cut_s, 3),
        "truncated_frames_per_s": round(cut_frames / read_cut_s, 1),
    }


def bench_recording(observations: int = 600, frames=("video", "png"),
                    scenes=SCENES, say=lambda _line: None) -> list[dict]:
    """One row (:func:`bench_one`) per scene and frame storage, in a temporary folder
    that is removed after; ``say`` gets a progress line per row."""
    for option, given, allowed in (("--frames", frames, FRAME_MODES), ("--scenes", scenes, SCENES)):
        if not given or any(x not in allowed for x in given):
            raise UsageError(f"{option} {','.join(given)!r}: expected some of "
                             f"{', '.join(allowed)} joined by commas")
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for scene in scenes:
            for f in frames:
                say(f"recording {observations} observations of {scene} frames as {f}")
                rows.append(bench_one(Path(d), scene, f, observations))
    return rows

"""``softarm bench video RUN.mcap``: how H.264 settings trade size, encode time and the
lights' accuracy, on the camera frames of a recording made with ``record.frames = "png"``.

For each setting (CRF, preset, keyframe interval) both cameras' frames are encoded as
the recorder would (a keyframe at the first observation of every learning step, and at
most ``gop`` frames apart), decoded back, and the lights found again in the decoded
frames with the run's own vision config; the shift of every light against the
detection in the lossless frame is the accuracy. Prints one JSON row per setting.
Blocks for about 10 ms per frame and setting.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from softarm_cli.config import config_from_toml
from softarm_cli.errors import UsageError
from softarm_cli.record import codec
from softarm_cli.record.events import Observation
from softarm_cli.record.reader import open_recording
from softarm_cli.vision.lights import detect_lights


def light_shifts(detections, frames, vision_cfg) -> list[float]:
    """Per light: the distance (px) between its recorded centroid and the one found in
    ``frames`` (the same observation's frames, e.g. decoded from video), for every
    camera whose detection found the same number of lights in both."""
    out = []
    for det in detections:
        again = detect_lights(frames[det.camera - 1], vision_cfg, det.camera)
        if len(again.lights_px) != len(det.lights_px):
            out.append(float("inf"))  # a light appeared or vanished: counted as a miss
            continue
        for a, b in zip(det.lights_px, again.lights_px):
            out.append(float(np.hypot(a[0] - b[0], a[1] - b[1])))
    return out


def bench_video(run, settings: list[dict]) -> list[dict]:
    """One row per setting (keys crf, preset, gop, threads): bytes per frame, encode and
    decode ms per frame, PSNR (dB), light shift median / p99 / max (px)."""
    rec = open_recording(run)
    if rec.frames != "png":
        raise UsageError(f"{run} holds {'no' if rec.frames == 'none' else 'H.264'} camera "
                         "frames; the probe needs lossless ones: record a run with "
                         "--set record.frames=png")
    cfg = config_from_toml(rec.config_toml)
    obs = [e for e in rec.events((Observation,)) if e.frames]
    rows = []
    for s in settings:
        h, w = obs[0].frames[0].shape
        encs = [codec.VideoEncoder(w, h, **s) for _ in obs[0].frames]
        decs = [codec.VideoDecoder(w, h) for _ in obs[0].frames]
        size = enc_s = dec_s = 0.0
        sq_err, shifts, last_step = [], [], None
        for o in obs:
            key = o.step != last_step
            last_step = o.step
            decoded = []
            for i, f in enumerate(o.frames):
                t0 = time.perf_counter()
                unit = encs[i].encode(f, key)
                t1 = time.perf_counter()
                g = decs[i].decode(unit)
                dec_s += time.perf_counter() - t1
                enc_s += t1 - t0
                size += len(unit)
                sq_err.append(np.mean((g.astype(float) - f) ** 2))
                decoded.append(g)
            shifts += light_shifts(o.detections, decoded, cfg.vision)
        n = len(obs) * len(obs[0].frames)
        mse = float(np.mean(sq_err))
        sh = np.asarray(shifts)
        rows.append({**s, "frames": n, "bytes_per_frame": round(size / n),
                     "encode_ms": round(1e3 * enc_s / n, 2),
                     "decode_ms": round(1e3 * dec_s / n, 2),
                     "psnr_db": round(10 * np.log10(255 ** 2 / mse), 2) if mse else None,
                     "lights": int(sh.size), "missed": int(np.sum(~np.isfinite(sh))),
                     "shift_median_px": round(float(np.median(sh)), 4),
                     "shift_p99_px": round(float(np.percentile(sh, 99)), 4),
                     "shift_max_px": round(float(np.max(sh)), 4)})
    return rows


def bare_replay(cfg, run) -> dict:
    """The observations of recording ``run`` made again bare: its pressure commands sent
    to a fresh arm of the same config and seed, the arm time between two commands with no
    observation between them held as a rest (an approach from below), and at each
    observation settle + capture both cameras + find the lights; no session, learning or
    recording. Returns wall and process CPU ms per learning step (CPU: every thread,
    the cameras' too) and the simulator's physics steps (the run's own count says how
    faithful the replay is). Blocks for the replay."""
    from softarm_cli.arm.factory import make_arm
    from softarm_cli.record.events import PressureCommandEvent, StepSummary
    from softarm_cli.vision.lights import locate

    plan, last_t, steps = [], 0.0, 0
    for e in open_recording(run).events((PressureCommandEvent, Observation, StepSummary),
                                        encoded_frames=True):
        if isinstance(e, StepSummary):
            steps += 1
        elif isinstance(e, Observation):
            plan.append(None)
            last_t = e.t_s
        else:
            plan.append((max(0.0, e.t_s - last_t) if plan and plan[-1] is not None else 0.0,
                         e.pressures_psi))
            last_t = e.t_s
    arm = make_arm(cfg, seed=cfg.run.seed)
    try:
        arm.capture()  # the GL context, as bench observe: not timed
        steps0 = getattr(arm, "physics_steps", 0)
        t0, cpu0 = time.perf_counter(), time.process_time()
        for op in plan:
            if op is None:
                arm.settle()
                locate(arm.capture(), cfg.vision)
            else:
                if op[0] > 0:
                    arm.rest(op[0])
                arm.command(op[1])
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        physics_steps = getattr(arm, "physics_steps", 0) - steps0
    finally:
        arm.close()
    return {"ms_per_step": 1e3 * wall / max(steps, 1),
            "cpu_ms_per_step": 1e3 * cpu / max(steps, 1), "physics_steps": physics_steps,
            "observations": sum(op is None for op in plan)}


def bench_overhead(cfg, steps: int = 300, observe_n: int | None = None) -> dict:
    """The session's time per learning step against the bare observations it makes
    (issue 19 item 6): ``softarm bench train`` for ``steps`` steps with the config's
    ``record.frames``, then ``softarm bench observe`` in the same process, and the
    bare time of the same mix of observations: one target-sized observation per step,
    the rest fine-sized. ``ratio`` = train ms per step / that bare ms per step.
    ``observe_n``: observations of each size (default: as many as the run made, at
    least 50).

    That mix has fewer physics steps than the run (a step has two large moves, the
    target's and the coarse one, and the fine moves settle longer than +/-0.5 psi
    ones): ``physics_steps_per_step`` gives both. So the run's own observations are also
    made again bare (:func:`bare_replay`: its commands on a fresh arm, settle, capture,
    lights): ``ratio_replayed`` = train ms per step / that, the session's overhead
    over the very same physics, rendering and detection, and ``cpu_ratio_replayed`` the
    same for the process's CPU time (all threads), which depends far less on what else
    the machine runs: on a loaded machine the writer thread's work no longer fits
    beside the session's and the wall ratios grow. Blocks for the run, the
    observations and the replay; wall times."""
    from softarm_cli.benchmarks.bench_session import bench_observe, bench_train

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "overhead.mcap"
        train = bench_train(cfg, steps, keep=path)
        replay = bare_replay(cfg, path)
    per_step = train["observations_per_step"]
    n = observe_n or max(50, int(train["observations"] / 2))
    obs = bench_observe(cfg, n)
    bare_ms = (obs["target_moves"]["ms_per_observation"]
               + (per_step - 1) * obs["fine_moves"]["ms_per_observation"])
    bare_physics = (obs["target_moves"]["physics_steps"]
                    + (per_step - 1) * obs["fine_moves"]["physics_steps"])
    train_ms = 1e3 * train["wall_s"] / train["steps"]
    return {"frames": cfg.record.frames, "steps": train["steps"],
            "observations_per_step": round(per_step, 3),
            "train_ms_per_step": round(train_ms, 2),
            "observe_target_ms": round(obs["target_moves"]["ms_per_observation"], 2),
            "observe_fine_ms": round(obs["fine_moves"]["ms_per_observation"], 2),
            "bare_ms_per_step": round(bare_ms, 2),
            "ratio": round(train_ms / bare_ms, 3),
            "replayed_ms_per_step": round(replay["ms_per_step"], 2),
            "ratio_replayed": round(train_ms / replay["ms_per_step"], 3),
            "replayed_cpu_ms_per_step": round(replay["cpu_ms_per_step"], 1),
            "cpu_ratio_replayed": round(1e3 * train["process_cpu_s"] / train["steps"]
                                        / replay["cpu_ms_per_step"], 3),
            "physics_steps_per_step": {
                "train": round(train["physics_steps"] / train["steps"]),
                "mix": round(bare_physics),
                "replayed": round(replay["physics_steps"] / train["steps"])},
            "recording_mb": round(train["recording_mb"], 2),
            "process_cpu_ms_per_step": round(1e3 * train["process_cpu_s"] / train["steps"], 1),
            "writer_thread_share": round(train["writer_thread_share"], 3),
            "share": {k: round(v, 3) for k, v in train["share"].items()}}

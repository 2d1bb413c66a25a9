"""Benchmarks that print numbers (never timed tests): `softarm bench observe|train`.

Observation speed: command + settle + render both cameras + detect the lights.
Training speed: learning steps per second of the real training session with recording
on, split into physics, rendering, detection, learning and recording. Wall times, s.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from softarm_cli.arm.factory import make_arm
from softarm_cli.config import Config, dump_toml
from softarm_cli.vision.lights import locate


class _Timed:
    """Wraps an object and adds the wall time of its method calls to ``seconds``."""

    def __init__(self, inner, names: tuple[str, ...]) -> None:
        self._inner = inner
        self._names = names
        self.seconds = 0.0

    def __getattr__(self, name):
        attr = getattr(self._inner, name)
        if name not in self._names:
            return attr

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return attr(*a, **k)
            finally:
                self.seconds += time.perf_counter() - t0

        return timed


def _timed_locate():
    box = {"s": 0.0}

    def fn(frames, cfg):
        t0 = time.perf_counter()
        try:
            return locate(frames, cfg)
        finally:
            box["s"] += time.perf_counter() - t0

    return fn, box


def bench_observe(cfg: Config, n: int = 200) -> dict:
    """Observations per second for fine-move-sized (±0.5 psi) and target-sized moves.

    An observation is what a session does per move: command + settle + capture (both
    cameras) + light detection. The first capture, which creates the GL context, is
    not timed. Wall time: the numbers depend on the machine's load."""
    arm = make_arm(cfg, seed=cfg.run.seed)
    rng = np.random.default_rng(0)
    lo, hi = np.array(cfg.targets.pressure_min_psi), np.array(cfg.targets.pressure_max_psi)
    home = np.array(cfg.arm.home_pressure_psi, dtype=float)
    out = {}
    try:
        for label, size in (("fine_moves", 0.5), ("target_moves", None)):
            p = home.copy()
            p[:3] = rng.uniform(lo, hi)
            arm.command(p)
            arm.settle()
            arm.capture()
            t_phys0 = arm.timings.get("physics", 0.0)
            t_rend0 = arm.timings.get("render", 0.0)
            steps0 = getattr(arm, "physics_steps", 0)
            detect = settle_sim = 0.0
            unsettled = failed = 0
            t0 = time.perf_counter()
            for _ in range(n):
                if size is None:
                    p[:3] = rng.uniform(lo, hi)
                else:
                    p[:3] = np.clip(p[:3] + rng.uniform(-size, size, 3), lo, hi)
                arm.command(p)
                settled = arm.settle()
                settle_sim += settled.duration_s
                unsettled += not settled.settled
                frames = arm.capture()
                t1 = time.perf_counter()
                failed += not locate(frames, cfg.vision).ok
                detect += time.perf_counter() - t1
            wall = time.perf_counter() - t0
            physics = arm.timings.get("physics", 0.0) - t_phys0
            render = arm.timings.get("render", 0.0) - t_rend0
            out[label] = {
                "observations": n,
                "observations_per_s": n / wall,
                "ms_per_observation": 1e3 * wall / n,
                "physics_ms": 1e3 * physics / n,
                "render_ms": 1e3 * render / n,
                "detect_ms": 1e3 * detect / n,
                "other_ms": 1e3 * (wall - physics - render - detect) / n,
                "simulated_settle_s": settle_sim / n,
                "physics_steps": (getattr(arm, "physics_steps", 0) - steps0) / n,
                "unsettled": unsettled,
                "detections_failed": failed,
            }
    finally:
        arm.close()
    return out


def bench_train(cfg: Config, steps: int = 100) -> dict:
    """Learning steps per second of `softarm train` with recording on, and the time split."""
    from softarm_cli.record.writer import McapRecorder
    from softarm_cli.sessions.position import PositionSession, initial_network, train

    rng = np.random.default_rng(cfg.run.seed)
    arm = make_arm(cfg, seed=cfg.run.seed)
    net = _Timed(initial_network(cfg, rng), ("ranking", "coarse", "fine", "learn_position",
                                             "learn_jacobian", "update_topology", "to_arrays"))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        recorder = _Timed(McapRecorder(path, dump_toml(cfg), {"kind": "bench"}), ("emit", "close"))
        find, box = _timed_locate()
        session = PositionSession(arm, net, cfg, recorder, rng, learn=True,
                                  start=cfg.targets.start)
        session.eye.find_lights = find
        t0 = time.perf_counter()
        try:
            outcome = train(session, 0, steps)
        finally:
            recorder.close()
            arm.close()
        wall = time.perf_counter() - t0
        size = path.stat().st_size
    physics = arm.timings.get("physics", 0.0)
    render = arm.timings.get("render", 0.0)
    parts = {"physics": physics, "render": render, "detect": box["s"], "learning": net.seconds,
             "recording": recorder.seconds}
    parts["other"] = wall - sum(parts.values())
    observations = sum(2 + s.fine_moves for s in outcome.summaries)  # target, coarse, fine
    return {
        "steps": len(outcome.summaries),
        "steps_per_s": len(outcome.summaries) / wall,
        "observations_per_step": observations / max(len(outcome.summaries), 1),
        "mean_fine_moves": float(np.mean([s.fine_moves for s in outcome.summaries])),
        "wall_s": wall,
        "share": {k: v / wall for k, v in parts.items()},
        "recording_mb": size / 1e6,
    }

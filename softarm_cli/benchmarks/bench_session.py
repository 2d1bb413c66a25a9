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
from softarm_cli.config import Config
from softarm_cli.sessions.timing import StageTimes
from softarm_cli.vision.lights import locate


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


class _Times:
    """The runner's hooks (runner.Hooks) the benchmark times: wall and CPU from the
    first step to the closed recording, the simulator's own split over the run."""

    def ready(self, rig, recorder) -> None:
        self.arm, self.recorder = rig.arm, recorder
        # outside the Arm protocol: the simulator's own split of its time, if it has one
        self.sim_before = dict(getattr(rig.arm, "timings", {}))
        self.steps_before = getattr(rig.arm, "physics_steps", 0)
        self.t0 = time.perf_counter()
        self.cpu0, self.thread0 = time.process_time(), time.thread_time()

    def done(self) -> None:
        self.sim = {k: v - self.sim_before.get(k, 0.0)
                    for k, v in getattr(self.arm, "timings", {}).items()
                    if k in ("physics", "render")}
        self.physics_steps = getattr(self.arm, "physics_steps", 0) - self.steps_before
        self.t_done = time.perf_counter()

    def closed(self) -> None:
        now = time.perf_counter()
        self.t_close = now - self.t_done
        self.wall = now - self.t0
        self.cpu = time.process_time() - self.cpu0
        self.thread = time.thread_time() - self.thread0


def bench_train(cfg: Config, steps: int = 100, keep: Path | None = None) -> dict:
    """Learning steps per second of `softarm train` with recording on, and the time split.

    Runs exactly what `softarm train` runs (``runner.run_train``: the same experiment,
    controller of ``controller.kind``, loop and recorder) and hands it a
    :class:`~softarm_cli.sessions.timing.StageTimes`: the session's own
    stages (arm, vision, learning, events) are what is reported (``stage_s``, and
    their ``calls``); physics and rendering, the simulator's part of the arm stage,
    come from ``SimArm.timings`` when the arm has them (``share``: physics, render,
    arm_other, detect, learning, recording = events + closing the file, other). Shares
    are of the wall time from the first step to the closed recording (building the
    arm and the controller is not timed); ``other`` is what no stage accounts for.
    ``recording`` is what the session's thread spends on recording (checks, JSON, and
    waiting for each step's flush); the recorder's writer thread works beside it, its
    busy wall time is ``writer_thread_s`` (and ``writer_thread_share``, not part of
    the shares that add up to 1). ``process_cpu_s`` is the CPU time of all the
    process's threads (renderers and writer included) and ``control_thread_cpu_s``
    that of the session's own thread over the same span: unlike the wall time they
    hardly depend on what else the machine runs. ``controller`` names the kind timed.
    ``physics_steps``: the simulator's MuJoCo steps over the run (0 on an arm without
    the count). ``keep``: write the recording there instead of a temporary file. Blocks
    for the run; wall times depend on the machine's load."""
    from softarm_cli import runner

    timer, times = StageTimes(), _Times()
    quiet = lambda _line: None  # noqa: E731
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(keep) if keep is not None else Path(tmp) / "bench.mcap"
        run = runner.run_train(cfg, path, None, steps, None, ["softarm", "bench", "train"],
                               say=quiet, warn=quiet, info={"bench": "train"}, timer=timer,
                               hooks=times)
        size = path.stat().st_size
    outcome, recorder, wall = run.outcome, times.recorder, times.wall
    stage = timer.seconds
    sim = times.sim
    parts = {**sim, "arm_other": stage["arm"] - sum(sim.values()), "detect": stage["vision"],
             "learning": stage["learning"], "recording": stage["events"] + times.t_close}
    parts["other"] = wall - sum(parts.values())
    n = len(outcome.summaries)
    return {
        "controller": cfg.controller.kind,
        "steps": n,
        "steps_per_s": n / wall,
        "observations": timer.calls["vision"],
        "calls": dict(timer.calls),
        "observations_per_step": timer.calls["vision"] / max(n, 1),
        "physics_steps": times.physics_steps,
        "mean_fine_moves": float(np.mean([s.fine_moves for s in outcome.summaries])),
        "wall_s": wall,
        "stage_s": dict(stage),
        "share": {k: v / wall for k, v in parts.items()},
        "writer_thread_s": recorder.busy_s,
        "writer_thread_share": recorder.busy_s / wall,
        "ms_per_observation": 1e3 * wall / max(timer.calls["vision"], 1),
        "process_cpu_s": times.cpu,
        "control_thread_cpu_s": times.thread,
        "recording_mb": size / 1e6,
    }

"""``softarm bench serial-train``: `softarm train` on the emulated serial arm against the
simulator directly (the acceptance comparison of issue 10).

    softarm bench serial-train [--steps 120] [--seed 11] [--set emulator.time_scale=10]
                               [--set emulator.lines=5]

Runs `softarm train --steps N --seed S` on the simulator (``runner.run_train``), then
starts `softarm emulate` as a child process (the arm's own machine: it keeps its
clock and its lines off this process's interpreter) and runs `softarm train --arm serial
--port DEVICE --camera1 URL1 --camera2 URL2` with the same seed and the same
``--config`` and ``--set`` (which the emulator gets too) against it. Prints one JSON
object: per run its wall time, steps, observations, unsettled observations, arm time
(the last event's clock) and mean fine moves over the last 50 steps; their relative
difference, and whether the serial run is within 20 % of the direct one or at most 4,
the acceptance rule. The serial run is not repeatable (when frames and encoder reads
fall depends on the wall clock). Recordings go to a temporary folder, removed after.
Blocks for both runs (about 7 min for 120 steps on one shared line).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import softarm_cli
from softarm_cli import runner
from softarm_cli.config import load_config
from softarm_cli.errors import ArmError
from softarm_cli.record.events import Observation, StepSummary
from softarm_cli.record.reader import open_recording

ARGV = ["softarm", "bench", "serial-train"]


def summarise(path: Path, wall_s: float) -> dict:
    """A run's numbers from its recording."""
    fine, obs, unsettled, t_end = [], 0, 0, 0.0
    for e in open_recording(path).events():
        if isinstance(e, StepSummary):
            fine.append(e.fine_moves)
        elif isinstance(e, Observation):
            obs += 1
            unsettled += not e.settled
        t_end = max(t_end, e.t_s)
    return {"wall_s": round(wall_s, 1), "steps": len(fine), "observations": obs,
            "unsettled": unsettled, "arm_time_s": round(t_end, 1),
            "mean_fine_last50": round(float(np.mean(fine[-50:])), 3) if fine else None}


def serial_sets(port_line: str, url1: str, url2: str) -> list[str]:
    """The --set overrides of `softarm train --arm serial --port P --camera1 U1
    --camera2 U2` (``port_line``: one device or five joined by commas)."""
    ports = port_line.split(",")
    port = json.dumps(ports[0]) if len(ports) == 1 else json.dumps(ports)
    return ["arm.backend=\"serial\"", f"arm.port={port}",
            f"camera1.source={json.dumps(url1)}", f"camera2.source={json.dumps(url2)}"]


def _emulator(config: Path | None, sets: list[str], log) -> subprocess.Popen:
    """`softarm emulate` with ``config`` and ``sets``, run by this Python on this
    softarm (its folder first on PYTHONPATH); stderr to ``log``."""
    cmd = [sys.executable, "-m", "softarm_cli.cli", "emulate"]
    if config is not None:
        cmd += ["--config", str(config)]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ)
    here = str(Path(softarm_cli.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([here] + [p for p in [env.get("PYTHONPATH")] if p])
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=log, text=True, env=env)


def _read_lines(proc: subprocess.Popen, n: int, log: Path) -> list[str]:
    """The emulator's first ``n`` stdout lines (port(s), camera URLs; blocks until it
    says them); ArmError with its last stderr line if it ends before."""
    lines = []
    while len(lines) < n:
        line = proc.stdout.readline()
        if not line:
            tail = (log.read_text().strip().splitlines() or ["(nothing on stderr)"])[-1]
            raise ArmError(f"softarm emulate ended before it served the arm: {tail}")
        lines.append(line.strip())
    return lines


def bench_serial_train(steps: int = 120, seed: int = 11, config: Path | None = None,
                       sets: list[str] = (), say=lambda _line: None) -> dict:
    """Both runs (see module doc); ``config`` and ``sets`` as `softarm train` takes
    them; ``say`` gets a progress line per run."""
    sets = list(sets)
    seed_set = [f"run.seed={seed}"]
    direct_cfg = load_config(config, sets + seed_set)
    quiet = lambda _line: None  # noqa: E731
    out: dict = {"steps": steps, "seed": seed, "sets": sets}
    with tempfile.TemporaryDirectory() as tmp:
        say(f"training {steps} steps on the simulator directly")
        t0 = time.monotonic()
        path = Path(tmp) / "direct.mcap"
        runner.run_train(direct_cfg, path, None, steps, None, ARGV, say=quiet, warn=say,
                         info={"bench": "serial-train"})
        out["direct"] = summarise(path, time.monotonic() - t0)
        log = Path(tmp) / "emulate.log"
        with open(log, "w") as err:
            emu = _emulator(config, sets, err)
            try:
                port, url1, url2 = _read_lines(emu, 3, log)
                say(f"training {steps} steps on the emulated serial arm at {port}")
                serial_cfg = load_config(config, sets + seed_set + serial_sets(port, url1, url2))
                t0 = time.monotonic()
                path = Path(tmp) / "serial.mcap"
                runner.run_train(serial_cfg, path, None, steps, None, ARGV, say=quiet,
                                 warn=say, info={"bench": "serial-train"})
                out["serial"] = summarise(path, time.monotonic() - t0)
            finally:
                emu.terminate()
                try:
                    emu.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    emu.kill()
                    emu.wait()
    d, s = out["direct"]["mean_fine_last50"], out["serial"]["mean_fine_last50"]
    out["relative_difference"] = round((s - d) / d, 3) if d and s is not None else None
    out["within_20_percent_or_at_most_4"] = (
        None if d is None or s is None else bool(abs(s - d) <= 0.2 * d or s <= 4))
    return out

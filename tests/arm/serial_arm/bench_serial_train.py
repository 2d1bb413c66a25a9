"""Benchmark: `softarm train` on the emulated serial arm against the simulator directly
(not a test; pytest does not collect it).

    .venv/bin/python tests/arm/serial_arm/bench_serial_train.py [--steps 120] [--seed 11]
        [--set emulator.time_scale=10] [--set emulator.lines=1]

Runs `softarm train --steps N --seed S` on the simulator, then starts `softarm emulate`
and runs `softarm train --arm serial --port DEVICE --camera1 URL1 --camera2 URL2` with
the same seed. Prints one JSON object: each run's wall time, observations, arm time and
mean fine moves over the last 50 steps, and whether the serial run is within 20 % of
the direct one (or at most 4), the acceptance rule of issue 10.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from softarm_cli.record.events import Observation, StepSummary
from softarm_cli.record.reader import open_recording

EXE = str(Path(sys.executable).parent / "softarm")


def summarise(path: Path, wall_s: float) -> dict:
    steps, obs, unsettled, t_end = [], 0, 0, 0.0
    for ev in open_recording(path).events():
        if isinstance(ev, StepSummary):
            steps.append(ev.fine_moves)
        elif isinstance(ev, Observation):
            obs += 1
            unsettled += not ev.settled
        t_end = max(t_end, ev.t_s)
    return {"wall_s": round(wall_s, 1), "steps": len(steps), "observations": obs,
            "unsettled": unsettled, "arm_time_s": round(t_end, 1),
            "mean_fine_last50": round(float(np.mean(steps[-50:])), 3)}


def train(args: list[str], out: Path) -> dict:
    t0 = time.monotonic()
    res = subprocess.run([EXE, "train", *args, "--out", str(out)], capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"softarm train failed: {res.stderr.strip().splitlines()[-1:]}")
    return summarise(out, time.monotonic() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--set", dest="sets", action="append", default=[],
                    help="emulator overrides, e.g. emulator.time_scale=10")
    a = ap.parse_args()
    common = ["--steps", str(a.steps), "--seed", str(a.seed)]
    with tempfile.TemporaryDirectory() as tmp:
        direct = train(common, Path(tmp) / "direct.mcap")
        sets = [x for s in a.sets for x in ("--set", s)]
        emu = subprocess.Popen([EXE, "emulate", *sets], stdout=subprocess.PIPE, text=True)
        try:
            port, url1, url2 = (emu.stdout.readline().strip() for _ in range(3))
            serial = train(common + ["--arm", "serial", "--port", port, "--camera1", url1,
                                     "--camera2", url2, *sets], Path(tmp) / "serial.mcap")
        finally:
            emu.terminate()
            emu.wait(timeout=30)
    d, s = direct["mean_fine_last50"], serial["mean_fine_last50"]
    print(json.dumps({"steps": a.steps, "seed": a.seed, "emulator": a.sets, "direct": direct,
                      "serial": serial, "relative_difference": round((s - d) / d, 3) if d else None,
                      "within_20_percent_or_at_most_4": abs(s - d) <= 0.2 * d or s <= 4},
                     indent=1))


if __name__ == "__main__":
    main()

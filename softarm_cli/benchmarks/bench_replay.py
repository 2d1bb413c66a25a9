"""Replay speed: camera frames per second from an MCAP recording into an .rrd file.

    softarm bench replay RUN.mcap                       # a recording you have
    python -m softarm_cli.benchmarks.bench_replay RUN.mcap
    python -m softarm_cli.benchmarks.bench_replay --train 1500  # trains a 1500-step run first

The goal is 1000 frames/s or more for a 1500-step run on a 2-core machine. A benchmark,
not a test: it prints and returns numbers, it asserts nothing. Blocks for the run.
Without a recording it makes one with ``softarm train`` (the real simulated arm, about
a minute and a half per 1500 steps here) and says so; the replay is timed alone.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from softarm_cli.viz.replay import replay


def train_recording(path: str | Path, steps: int, say=print) -> Path:
    """Record ``steps`` learning steps of the default experiment to ``path`` with
    ``softarm train`` in a child process (blocks until it is done). Raises RuntimeError
    with the command's last line of error output when it fails."""
    p = Path(path)
    cmd = [sys.executable, "-m", "softarm_cli.cli", "train", "--steps", str(steps),
           "--out", str(p)]
    say(f"no recording given: training {steps} steps with `softarm train --steps {steps}` "
        f"into {p} first (not timed)")
    t0 = time.perf_counter()
    done = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True)
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines()
        raise RuntimeError(f"softarm train failed: {lines[-1] if lines else done.returncode}")
    say(f"trained in {time.perf_counter() - t0:.1f} s")
    return p


def bench_replay(path: str | Path, out: str | Path | None = None) -> dict:
    """Replay ``path`` into an .rrd (``out``, or a temporary file that is deleted) and
    time it. Returns recording, frames (camera frames logged), events (events replayed),
    steps (learning steps replayed), seconds (wall, open to closed file),
    frames_per_s, events_per_s, mcap_mb and rrd_mb (file sizes, MiB), and the reader's
    warnings (a damaged or cut-off recording replays what is readable)."""
    p = Path(path)
    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(out) if out is not None else Path(tmp) / (p.stem + ".rrd")
        t0 = time.perf_counter()
        res = replay(p, f"save:{rrd}", hold=False)
        wall = time.perf_counter() - t0
        size = rrd.stat().st_size
    return {"recording": str(p), "frames": res.frames, "events": res.events,
            "steps": res.steps, "seconds": round(wall, 3),
            "frames_per_s": round(res.frames / wall, 1),
            "events_per_s": round(res.events / wall, 1),
            "mcap_mb": round(p.stat().st_size / 2**20, 1), "rrd_mb": round(size / 2**20, 1),
            "warnings": res.warnings}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", nargs="?", help="an .mcap recording")
    ap.add_argument("--train", type=int, metavar="STEPS", default=1500,
                    help="without a recording: train a run of STEPS learning steps first "
                         "(default 1500)")
    ap.add_argument("--out", help="keep the .rrd here")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if args.recording:
            path = Path(args.recording)
        else:
            path = train_recording(Path(tmp) / f"train-{args.train}.mcap", args.train,
                                   say=lambda line: print(line, file=sys.stderr))
        result = bench_replay(path, args.out)
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()

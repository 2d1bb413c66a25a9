"""Replay speed: camera frames per second from an MCAP recording into an .rrd file.

    python -m softarm_cli.benchmarks.replay RUN.mcap          # a recording you have
    python -m softarm_cli.benchmarks.replay --synthetic 1500  # writes a synthetic 1500-step run first

The goal is 1000 frames/s or more for a 1500-step run on a 2-core machine. A benchmark,
not a test: it prints and returns numbers, it asserts nothing. Blocks for the run.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from softarm_cli.config import Config, dump_toml, load_config
from softarm_cli.viz.replay import replay


def make_synthetic_recording(path: str | Path, steps: int = 1500, seed: int = 0,
                             cfg: Config | None = None) -> Path:
    """Write the synthetic run of ``viz/synthetic.py`` through the real MCAP recorder
    (blocks; about 2 s per 100 steps with frames)."""
    from softarm_cli.record.writer import McapRecorder
    from softarm_cli.viz.synthetic import SyntheticRun

    cfg = cfg or load_config(None)
    p = Path(path)
    with McapRecorder(p, dump_toml(cfg), {"seed": seed, "command_line": "synthetic"}) as rec:
        for event in SyntheticRun(cfg, seed=seed).events(steps):
            rec.emit(event)
    return p


def bench_replay(path: str | Path, out: str | Path | None = None) -> dict:
    """Replay ``path`` into an .rrd (``out``, or a temporary file that is deleted) and
    time it. Returns frames, events, steps, seconds (wall, open to closed file),
    frames_per_s, events_per_s, mcap_mb, rrd_mb and the reader's warnings (a damaged
    or cut-off recording replays what is readable)."""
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
    ap.add_argument("--synthetic", type=int, metavar="STEPS",
                    help="write a synthetic run of STEPS learning steps and replay it")
    ap.add_argument("--out", help="keep the .rrd here")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if args.synthetic:
            t = time.perf_counter()
            path = make_synthetic_recording(Path(tmp) / f"synthetic-{args.synthetic}.mcap",
                                            args.synthetic)
            print(f"wrote {path.name} in {time.perf_counter() - t:.1f} s")
        elif args.recording:
            path = Path(args.recording)
        else:
            ap.error("give a recording or --synthetic STEPS")
        result = bench_replay(path, args.out)
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()

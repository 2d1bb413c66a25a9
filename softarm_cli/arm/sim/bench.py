"""Benchmark of the simulated SoftArm: observations per second and where the time goes.

An observation is what a session does per move: ``command`` + ``settle`` + ``capture``
(both cameras), plus light detection when ``softarm_cli.vision.lights`` is present.
Two kinds of move: "fine" (random small pressure changes, ~0.7 psi per joint, like
fine moves) and "target" (random pressures from the target range, like coarse
moves). Wall time, so results depend on the machine's load.

    /work/venv/bin/python -m softarm_cli.arm.sim.bench [-n 200] [--seed 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from softarm_cli.arm.sim.arm import SimArm
from softarm_cli.config import Config, load_config


def run(cfg: Config, kind: str, n: int, seed: int = 1) -> dict:
    """Time ``n`` observations of one kind ("fine" or "target"); returns the numbers."""
    try:
        from softarm_cli.vision.lights import locate
    except ImportError:  # vision not there yet: time the arm alone
        locate = None
    arm = SimArm(cfg, seed=seed)
    rng = np.random.default_rng(seed)
    lo, hi = np.array(cfg.targets.pressure_min_psi), np.array(cfg.targets.pressure_max_psi)
    p = np.array(cfg.arm.home_pressure_psi, dtype=float)
    p[:3] = rng.uniform(lo, hi)
    arm.command(p)
    arm.settle()
    arm.capture()  # the first capture creates the GL context
    arm.timings.update(physics=0.0, render=0.0)
    steps0 = arm.physics_steps
    sim_s, unsettled, vision_s, failed = 0.0, 0, 0.0, 0
    t0 = time.perf_counter()
    for _ in range(n):
        if kind == "fine":
            p[:3] = np.clip(p[:3] + rng.normal(0.0, 0.7, 3), lo - 3.0, hi + 3.0)
        else:
            p[:3] = rng.uniform(lo, hi)
        arm.command(p)
        res = arm.settle()
        frames = arm.capture()
        if locate is not None:
            tv = time.perf_counter()
            failed += not locate(frames, cfg.vision).ok
            vision_s += time.perf_counter() - tv
        sim_s += res.duration_s
        unsettled += not res.settled
    wall = time.perf_counter() - t0
    out = {
        "kind": kind,
        "observations_per_s": n / wall,
        "physics_ms": 1e3 * arm.timings["physics"] / n,
        "render_ms": 1e3 * arm.timings["render"] / n,
        "vision_ms": 1e3 * vision_s / n if locate is not None else None,
        "settle_sim_s": sim_s / n,
        "physics_steps": (arm.physics_steps - steps0) / n,
        "unsettled": unsettled,
        "detections_failed": failed if locate is not None else None,
    }
    arm.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=200, help="observations per kind")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    cfg = load_config(None)
    for kind in ("fine", "target"):
        r = run(cfg, kind, args.n, args.seed)
        vis = f", vision {r['vision_ms']:.2f} ms" if r["vision_ms"] is not None else ""
        print(f"{kind:6s}: {r['observations_per_s']:5.1f} obs/s | per observation: physics "
              f"{r['physics_ms']:.2f} ms, render {r['render_ms']:.2f} ms{vis} | settle "
              f"{r['settle_sim_s']:.2f} s arm time, {r['physics_steps']:.0f} steps | "
              f"unsettled {r['unsettled']}/{args.n}"
              + (f", detections failed {r['detections_failed']}/{args.n}"
                 if r["detections_failed"] is not None else ""))


if __name__ == "__main__":
    main()

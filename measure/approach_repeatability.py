"""How repeatable the posture at given pressures is, reached directly or from below.

For each of TARGETS random target pressures (joints 1-3, the default target range),
the arm goes there from STARTS random postures, directly or coming up from BELOW psi
under (``Observer.approach``, neural-map+'s ``plus_approach_psi``), and settles. The
lights' midpoint in each camera is read from the simulator's ground truth (px); the
scatter of a target is the largest deviation (max-norm over the 4 coordinates) of
one arrival from the mean of its arrivals. Prints the mean and median over targets
as JSON. Blocks for a few seconds of physics.

    python measure/approach_repeatability.py [--targets 12] [--starts 5] [--below 0 4 8 16]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config
from softarm_cli.record.events import ListSink
from softarm_cli.sessions.observe import Observer
from softarm_cli.sessions.position import POSITION_JOINTS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--targets", type=int, default=12)
    ap.add_argument("--starts", type=int, default=5)
    ap.add_argument("--below", type=float, nargs="+", default=[0.0, 4.0, 8.0, 16.0])
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    cfg = load_config(None)
    lo, hi = np.asarray(cfg.targets.pressure_min_psi), np.asarray(cfg.targets.pressure_max_psi)
    rng = np.random.default_rng(args.seed)
    arm = SimArm(cfg, seed=args.seed)
    obs = Observer(arm, cfg, ListSink())
    hold = cfg.controller.plus_approach_s
    scatter: dict[float, list[float]] = {b: [] for b in args.below}
    try:
        for _ in range(args.targets):
            goal = rng.uniform(lo, hi)
            starts = [rng.uniform(lo, hi) for _ in range(args.starts)]
            for below in args.below:
                seen = []
                for start in starts:
                    obs.send_joints(POSITION_JOINTS, start)
                    obs.settle()
                    obs.approach(POSITION_JOINTS, goal, below, hold, every_joint=True)
                    obs.settle()
                    px = np.asarray(arm.ground_truth().lights_px).reshape(2, 2, 2)
                    seen.append(px.mean(axis=1).ravel())
                seen = np.asarray(seen)
                scatter[below].append(float(np.abs(seen - seen.mean(axis=0)).max(axis=1).mean()))
    finally:
        arm.close()
    print(json.dumps({f"below_{b:g}_psi": {"mean_px": float(np.mean(s)),
                                            "median_px": float(np.median(s))}
                      for b, s in scatter.items()}, indent=1))


if __name__ == "__main__":
    main()

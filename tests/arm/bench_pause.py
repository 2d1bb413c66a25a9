"""Measurement (not a test): what the paper's one-hour pause does to the fine moves.

Run:  .venv/bin/python tests/arm/bench_pause.py [--steps 1000] [--after 100] [--rest-s 3600]
                                                [--set section.key=value ...]

Section III-C of the paper: after 1000 learning steps the arm was left motionless for
an hour, then the run continued from the network of step 1000 with the same targets;
the mean number of fine moves per target went from about 2 to about 10.

Here: one training run of ``--steps`` steps on the simulated arm (default config,
learning on, paper's random start), then two continuations from exactly that state,
``--after`` steps each, drawing the same targets (the session's generator is restored):
one straight on, one after ``arm.rest(--rest-s)`` with the pressures of step
``--steps`` held. The simulator is deterministic for a seed, so the state at the fork
is rebuilt by running the same training twice. Prints the mean fine moves, the coarse
and final errors and the tube temperatures of both continuations, and their ratio.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time

import numpy as np

from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config
from softarm_cli.record.events import ListSink
from softarm_cli.control.neural import build_map
from softarm_cli.sessions.position import PositionSession, train


class _Counting(ListSink):
    """Keeps only the step summaries (the frames of 2000 steps do not fit in memory)."""

    def emit(self, event) -> None:
        if type(event).__name__ == "StepSummary":
            self.events.append(event)


def _trained(cfg, steps: int):
    rng = np.random.default_rng(cfg.run.seed)
    arm = SimArm(cfg, seed=cfg.run.seed)
    net = build_map(cfg, rng)
    session = PositionSession(arm, net, cfg, _Counting(), rng, learn=True,
                              start=cfg.targets.start)
    train(session, 0, steps)
    return session


def _continue(session: PositionSession, first: int, n: int) -> dict:
    sink = _Counting()
    session.sink = sink
    session.eye.sink = sink
    temps0 = session.arm.ground_truth().tube_temperature_c
    out = train(session, first, first + n)
    s = out.summaries
    return {
        "mean_fine_moves": float(np.mean([x.fine_moves for x in s])),
        "max_fine_moves": int(max(x.fine_moves for x in s)),
        "mean_fine_moves_first_20": float(np.mean([x.fine_moves for x in s[:20]])),
        "coarse_error_median_px": float(np.median([x.coarse_error_px for x in s])),
        "final_error_median_px": float(np.median([x.final_error_px for x in s])),
        "lost": out.lost,
        "tube_temperature_c_at_start": [round(t, 2) for t in temps0[:3]],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--after", type=int, default=100)
    ap.add_argument("--rest-s", type=float, default=3600.0)
    ap.add_argument("--set", action="append", default=[], dest="sets")
    a = ap.parse_args()
    cfg = load_config(None, a.sets)
    t0 = time.perf_counter()
    results = {}
    for label, rest in (("no_rest", 0.0), ("rest", a.rest_s)):
        session = _trained(cfg, a.steps)
        rng_state = copy.deepcopy(session.rng.bit_generator.state)
        if rest > 0:
            session.arm.rest(rest)
        session.rng.bit_generator.state = rng_state  # same targets either way
        results[label] = _continue(session, a.steps, a.after)
        session.arm.close()
        print(label, json.dumps(results[label]), file=sys.stderr)
    ratio = results["rest"]["mean_fine_moves"] / max(results["no_rest"]["mean_fine_moves"], 1e-9)
    print(json.dumps({"steps": a.steps, "after": a.after, "rest_s": a.rest_s, **results,
                      "fine_move_ratio": ratio, "wall_s": time.perf_counter() - t0}, indent=1))


if __name__ == "__main__":
    main()

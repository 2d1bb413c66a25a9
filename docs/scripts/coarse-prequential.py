"""Offline, with the real TableController: how well other settings would have predicted
each coarse move's pressures, one pair ahead. The run's memory is rebuilt move by move
from its Move events, in the order the table stored them; before each pair (v, P) is
stored, the table of the given settings fits at v (with its history h as it stood) and
its answer a is scored against P, the pressures that did reach v: max-norm px through
one linear fit of the lights on the pressures over the run (the data prior), median over
the coarse moves after step START, and in the bins 250-500, 500-1000, 1000-1500.

    python docs/scripts/coarse-prequential.py RUN.mcap START [KEY=VALUE[,KEY=VALUE] ...]

Settings are [controller.settings] keys on top of configs/table-coarse.toml's; one
line per settings on stdout (none: table-coarse's own). Unlike
docs/scripts/coarse-replay.py, whose reference is where each reach ended (and so is the
coarse move itself for every reach that took no fine move), every coarse pair is its own
reference here, whatever the run's settings were: this is the score that found
table-coarse's kernel and ridge (docs/controllers.md, "The coarse move that needs no
fine move").
"""

import sys
from pathlib import Path

import numpy as np

from softarm_cli.config import load_config
from softarm_cli.control.table import TableController
from softarm_cli.record.events import Move
from softarm_cli.record.reader import open_recording

BASE = Path(__file__).resolve().parents[2] / "configs" / "table-coarse.toml"
BINS = ((250, 500), (500, 1000), (1000, 1500))


def predict(moves: list, settings: str) -> np.ndarray:
    """Per move, a - P (psi): the fit at the move's v before its pair is stored."""
    sets = [f"controller.settings.{kv}" for kv in settings.split(",") if kv]
    ctrl = TableController.initial(load_config(BASE, sets), np.random.default_rng(0))
    miss = []
    for m in moves:
        P, v = np.array(m.pressures_psi), np.array(m.u)
        a, _ = ctrl.fit(v)
        miss.append(a - P)
        ctrl.store(v, P, ctrl.commanded(P))
    return np.array(miss)


def main(run: str, start: int, variants: list[str]) -> None:
    moves = [e for e in open_recording(run).events(kinds=(Move,))
             if e.kind in ("coarse", "fine", "extra")]
    P = np.array([m.pressures_psi for m in moves])
    U = np.array([m.u for m in moves])
    A = np.linalg.lstsq(np.hstack([np.ones((len(P), 1)), P]), U, rcond=None)[0][1:].T
    step = np.array([m.step for m in moves])
    coarse = np.array([m.kind == "coarse" for m in moves])
    for v in variants:
        px = np.abs(predict(moves, v) @ A.T).max(axis=1)
        bins = " ".join(f"{a}-{b} {np.median(px[coarse & (step >= a) & (step < b)]):.2f}"
                        for a, b in BINS)
        print(f"{v or 'table-coarse':45s} t > {start}: median "
              f"{np.median(px[coarse & (step > start)]):.3f} px   ({bins})", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3:] or [""])

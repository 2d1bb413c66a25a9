"""Determinism: `softarm train` with the same seed and config gives the same run; another
seed gives another (the check dm_control's suite tests make of their environments).

Short real runs on the simulator, read back from their MCAP files. Everything a step
records must repeat bit for bit, except its wall-clock time.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.record.events import Move, StepSummary
from softarm_cli.record.reader import open_recording

# one xdist worker for this module, so that its module fixture (runs) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("determinism")

STEPS = 6
# fine moves from the first step (the floor tolerance) and a snapshot in the middle
SETTINGS = ["tolerance.amplitude_px=0", "fine.max_moves=4", "run.snapshot_every=3"]


def _train(out, seed: int) -> dict:
    args = ["train", "--steps", str(STEPS), "--seed", str(seed), "--out", str(out)]
    for s in SETTINGS:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    rec = open_recording(out)
    summaries = [dataclasses.replace(s, wall_s=0.0) for s in rec.events(kinds=(StepSummary,))]
    snapshots = {name: rec.load_snapshot(step).arrays for step, name in rec.snapshots()}
    return {"summaries": summaries, "moves": list(rec.events(kinds=(Move,))),
            "snapshots": snapshots}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("determinism")
    return _train(d / "a.mcap", 1), _train(d / "b.mcap", 1), _train(d / "c.mcap", 2)


def _same_arrays(x: dict, y: dict) -> bool:
    return x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)


def test_the_same_seed_repeats_the_run_bit_for_bit(runs):
    a, b, _ = runs
    assert len(a["summaries"]) == STEPS
    assert sum(s.fine_moves for s in a["summaries"]) > 0  # the runs did fine moves
    assert a["summaries"] == b["summaries"]
    assert a["moves"] == b["moves"]
    assert len(a["snapshots"]) >= 2 and a["snapshots"].keys() == b["snapshots"].keys()
    for name in a["snapshots"]:
        assert _same_arrays(a["snapshots"][name], b["snapshots"][name]), name


def test_another_seed_gives_another_run(runs):
    a, _, c = runs
    assert [s.coarse_error_px for s in a["summaries"]] != [s.coarse_error_px
                                                          for s in c["summaries"]]
    final_a = next(v for k, v in a["snapshots"].items() if "final" in k)
    final_c = next(v for k, v in c["snapshots"].items() if "final" in k)
    for key in ("w", "P", "A"):
        assert not np.array_equal(final_a[key], final_c[key]), key

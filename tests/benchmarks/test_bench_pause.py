"""`softarm bench pause` through the CLI, on the real simulator at a tiny size: both
continuations start where the training stopped, draw the same targets, and the rest cools
the tubes (no speed is asserted; the machine is shared)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.config import load_config

pytestmark = pytest.mark.slow
# the tolerance of a mature step from the start, so the short run makes fine moves
SHORT = ["tolerance.amplitude_px=0", "fine.max_moves=4", "record.frames=none"]


def test_bench_pause_continues_the_same_run_with_and_without_a_rest():
    args = ["bench", "pause", "--steps", "3", "--after", "2", "--rest-s", "3600"]
    for s in SHORT:
        args += ["--set", s]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "training 3 steps" in res.stderr and "training 3 steps" not in res.stdout
    out = json.loads(res.stdout)
    assert (out["steps"], out["after"], out["rest_s"]) == (3, 2, 3600.0)
    # the resumed runs restored the session's generator: the same target pressures
    assert out["same_targets"] is True
    ambient = load_config(None).drift.ambient_c
    trained = out["tube_temperature_c_end_of_training"]
    assert len(trained) == 3 and max(trained) > ambient  # use warmed the tubes
    for label in ("no_rest", "rest"):
        c = out[label]
        assert c["first_step"] == 3 and c["steps"] == 2
        assert 0 <= c["mean_fine_moves"] <= c["max_fine_moves"] <= 4  # fine.max_moves
        assert c["mean_fine_moves_first_20"] == c["mean_fine_moves"]  # only 2 steps
        assert c["coarse_error_median_px"] >= 0 and c["final_error_median_px"] >= 0
    rest, straight = (out[k]["tube_temperature_c_first_observation"] for k in ("rest", "no_rest"))
    # an hour (3 cooling time constants) brought the tubes back towards ambient
    assert all(ambient - 0.01 <= r <= s for r, s in zip(rest, straight))
    assert max(r - ambient for r in rest) < max(s - ambient for s in straight)
    b = out["no_rest"]["mean_fine_moves"]
    assert out["fine_move_ratio"] == (pytest.approx(out["rest"]["mean_fine_moves"] / b,
                                                    abs=1e-4) if b else None)

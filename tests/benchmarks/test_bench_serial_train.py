"""`softarm bench serial-train` through the CLI at a tiny size: the simulator directly,
then `softarm emulate` on a real pseudo-terminal (a child process) and `train --arm
serial` against it; both runs make the steps asked for, and the verdict follows from the
numbers (no speed is asserted; the machine is shared)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app

runner = CliRunner()
SHORT = ["tolerance.amplitude_px=0", "fine.max_moves=2"]


def _args(*extra: str) -> list[str]:
    args = ["bench", "serial-train", *extra]
    for s in SHORT:
        args += ["--set", s]
    return args


@pytest.mark.slow
def test_bench_serial_train_runs_both_arms_and_compares_them():
    res = runner.invoke(app, _args("--steps", "2", "--seed", "11"))
    assert res.exit_code == 0, res.output
    assert "on the emulated serial arm at /dev/pts/" in res.stderr  # progress, a real pty
    out = json.loads(res.stdout)
    assert (out["steps"], out["seed"], out["sets"]) == (2, 11, SHORT)
    for run in ("direct", "serial"):
        r = out[run]
        assert r["steps"] == 2
        # each step: the target, the coarse move, then at most fine.max_moves fine moves
        # (and a target drawn again when its lights were lost: the serial run is not
        # repeatable, so only the deterministic direct run is bounded above)
        assert 2 * 2 <= r["observations"]
        assert run == "serial" or r["observations"] <= 2 * (2 + 2)
        assert 0 <= r["unsettled"] <= r["observations"] and r["arm_time_s"] > 0
        assert 0 <= r["mean_fine_last50"] <= 2
    d, s = out["direct"]["mean_fine_last50"], out["serial"]["mean_fine_last50"]
    if d:
        assert out["relative_difference"] == pytest.approx((s - d) / d, abs=1e-3)
    assert out["within_20_percent_or_at_most_4"] is True  # at most 2 fine moves: <= 4


def test_bench_serial_train_refuses_a_bad_emulator_setting_before_running():
    res = runner.invoke(app, _args("--steps", "1", "--set", "emulator.lines=3"))
    assert res.exit_code == 2 and res.stdout == ""
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("error: ") and "emulator.lines = 3" in line

"""Bad input to `softarm train --resume --at-step --rest-s` and `softarm report --compare`:
one line on stderr, exit code 2, nothing written. Real short runs on the simulator."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app

# one xdist worker for this module, so that its module fixture (runs) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("resume-compare")

runner = CliRunner()


@pytest.fixture(scope="module")
def runs(tmp_path_factory, train_run):
    d = tmp_path_factory.mktemp("cli-resume")
    first, later = d / "first.mcap", d / "later.mcap"
    train_run(first, 4, "run.snapshot_every=2")
    res = runner.invoke(app, ["train", "--resume", str(first), "--steps", "6", "--out",
                              str(later)])
    assert res.exit_code == 0, res.output
    return d, first, later


def _one_line_exit_2(args, *words):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, (args, res.output)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.output, (args, res.stderr)
    for w in words:
        assert w in lines[0], (args, lines[0])
    return lines[0]


def test_resume_options_need_a_recording_and_a_snapshot(runs):
    d, first, _ = runs
    _one_line_exit_2(["train", "--at-step", "2", "--out", str(d / "x.mcap")], "--resume")
    _one_line_exit_2(["train", "--rest-s", "3600", "--out", str(d / "x.mcap")], "--resume")
    _one_line_exit_2(["train", "--resume", str(first), "--at-step", "3", "--out",
                      str(d / "x.mcap")], "--at-step 3", "2, 4")
    _one_line_exit_2(["train", "--resume", str(first), "--rest-s", "10", "--seed", "3"],
                     "--seed")
    _one_line_exit_2(["train", "--resume", str(first), "--rest-s", "inf", "--out",
                      str(d / "x.mcap")], "--rest-s inf")
    assert not (d / "x.mcap").exists()


def test_compare_needs_shared_steps_and_an_existing_file(runs, tmp_path):
    d, first, later = runs
    # "later" made steps 4-5, "first" steps 0-3: nothing to compare
    _one_line_exit_2(["report", str(later), "--compare", str(first), "--out", str(tmp_path)],
                     "--compare", "shares no learning step")
    assert not list(tmp_path.iterdir())  # refused before any figure was drawn
    _one_line_exit_2(["report", str(later), "--compare", str(d / "missing.mcap"), "--out",
                      str(tmp_path)], "missing.mcap")

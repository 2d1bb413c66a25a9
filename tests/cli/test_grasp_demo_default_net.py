"""`softarm grasp demo` without --net finds the recording `softarm grasp train` wrote under
its default name (output.create_unique's DATE-TIME-grasp.mcap), and no other."""

from __future__ import annotations

import os

from typer.testing import CliRunner

from softarm_cli import cli, output
from softarm_cli.cli import app

runner = CliRunner()


def _make(folder, kind: str):
    path, f = output.create_unique(folder, kind, ".mcap", "recording")
    f.close()
    return path


def test_the_newest_default_named_grasp_run_is_taken(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    folder = tmp_path / "recordings"  # run.out_dir of the default config
    folder.mkdir()
    first = _make(folder, "grasp")
    second = _make(folder, "grasp")  # same second: DATE-TIME-grasp-2.mcap
    assert second.name.endswith("-grasp-2.mcap")
    os.utime(first, (1, 1))
    _make(folder, "train")  # newer, but a position run
    _make(folder, "demo")
    assert cli._newest_grasp_run().resolve() == second.resolve()
    os.utime(second, (0, 0))
    assert cli._newest_grasp_run().resolve() == first.resolve()


def test_no_grasp_run_is_one_line_exit_2(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "recordings").mkdir()
    _make(tmp_path / "recordings", "train")
    res = runner.invoke(app, ["grasp", "demo", "--trials", "1"])
    assert res.exit_code == 2 and res.output.count("\n") == 1
    assert "grasp train" in res.output and "--net" in res.output

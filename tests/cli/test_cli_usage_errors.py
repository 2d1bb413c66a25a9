"""Usage errors of the command line, through the real `softarm` command: every one is a
single line `error: softarm CMD: ...`, exit code 2; `--steps` has the config's bound;
an argument that is not valid UTF-8 is refused before anything is written."""

from __future__ import annotations

import os
import subprocess

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app

runner = CliRunner()


def _one_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert "Traceback" not in stderr and "Usage:" not in stderr
    return lines[0]


@pytest.mark.parametrize("args, says", [
    (["train", "--stpes", "3"], "No such option: --stpes"),
    (["train", "--steps", "0"], "'--steps'"),
    (["train", "--steps", "-1"], "'--steps'"),
    (["train", "--steps", "abc"], "'--steps'"),
    (["train", "--steps", "10000000000"], "10000000"),
    (["grasp", "train", "--steps", "10000000000"], "10000000"),
    (["replay"], "Missing argument"),
    (["report", "a.mcap", "--bogus"], "No such option: --bogus"),
    (["bogus"], "No such command 'bogus'"),
    (["evaluate", "x.mcap", "--targets", "1.5"], "'--targets'"),
])
def test_every_usage_error_is_one_line(tmp_path, args, says):
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    line = _one_error(res.stderr)
    assert says in line, line
    assert line.startswith(f"error: softarm {args[0]}") or args == ["bogus"], line
    assert not list(tmp_path.iterdir())


def test_steps_and_run_steps_have_one_bound(tmp_path):
    big = "10000001"
    a = runner.invoke(app, ["train", "--steps", big, "--out", str(tmp_path / "a.mcap")])
    b = runner.invoke(app, ["train", "--set", f"run.steps={big}",
                            "--out", str(tmp_path / "b.mcap")])
    assert a.exit_code == b.exit_code == 2
    assert "10000000" in _one_error(a.stderr) and "10000000" in _one_error(b.stderr)
    assert not list(tmp_path.iterdir())


def test_the_real_command_gives_one_line_for_a_misspelt_option(softarm_exe, tmp_path):
    res = subprocess.run([softarm_exe, "train", "--stpes", "3"], capture_output=True,
                         text=True, cwd=tmp_path, timeout=300)
    assert res.returncode == 2
    assert "--stpes" in _one_error(res.stderr)
    assert res.stdout == ""


def test_a_path_that_is_not_utf8_is_refused_and_nothing_written(softarm_exe, tmp_path):
    bad = os.fsdecode(b"bad\xff.mcap")
    res = subprocess.run([softarm_exe, "train", "--steps", "2", "--out", bad],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert res.returncode == 2, res.stderr
    line = _one_error(res.stderr)
    assert "bad\\xff.mcap" in line and "UTF-8" in line, line
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("args, says", [
    (["run", "nope"], "no such experiment; installed: characterize, evaluate, grasp-demo"),
    (["check", "controller", "nope"],
     "no such controller; installed: broyden, mlp, neural-map, neural-map+, table"),
    (["train", "--steps", "1", "--set", "controller.kind=nope"], "no such controller"),
    (["train", "--steps", "1", "--set", "controller.settings.foo=1"],
     "unknown key 'controller.settings.foo'; allowed: none (this table has no keys)"),
    (["train", "--steps", "1", "--set", 'controller.kind="table"', "--set",
      "controller.settings.foo=1"], "unknown key 'controller.settings.foo'; allowed: memory"),
    (["characterize", "nope"], "no such characterisation 'nope'; allowed: hysteresis"),
])
def test_an_unknown_named_part_is_one_line_naming_the_installed_ones(tmp_path, args, says):
    res = runner.invoke(app, args + (["--out", str(tmp_path / "x.mcap")]
                                     if args[0] in ("train", "run") else []))
    assert res.exit_code == 2, res.output
    line = _one_error(res.stderr)
    assert says in line, line
    assert not list(tmp_path.iterdir())

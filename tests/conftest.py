"""Shared test fixtures: configs for fast runs and the installed `softarm` command."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def softarm_exe() -> str:
    """The `softarm` console script installed beside this Python."""
    exe = Path(sys.executable).parent / "softarm"
    if exe.exists():
        return str(exe)
    found = shutil.which("softarm")
    assert found, "the softarm console script is not installed"
    return found


@pytest.fixture(scope="session")
def train_run():
    """``train_run(out, steps, *sets)``: a real `softarm train --steps N --out OUT` (with
    ``--set`` items) through the CLI runner, in this process; returns ``out`` (blocks)."""
    from typer.testing import CliRunner

    from softarm_cli.cli import app

    def run(out: Path, steps: int, *sets: str) -> Path:
        args = ["train", "--steps", str(steps), "--out", str(out)]
        for s in sets:
            args += ["--set", s]
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 0, res.output + str(res.exception)
        return out

    return run

"""Shared test fixtures: configs for fast runs, the installed `softarm` command, a small
tmpfs for a disk that really fills up."""

from __future__ import annotations

import os
import shutil
import subprocess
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


GRASP_NET_STEPS = 150  # a briefly trained grasp network: ~1.5 min here


@pytest.fixture(scope="session")
def grasp_net(tmp_path_factory) -> Path:
    """One real `softarm grasp train --steps 150` recording (snapshots every 50 steps),
    made once for every test that needs a briefly trained grasp network (the demo on
    the simulator and through the emulator, the orientation learning test)."""
    from typer.testing import CliRunner

    from softarm_cli.cli import app

    out = tmp_path_factory.mktemp("grasp-net") / "grasp.mcap"
    res = CliRunner().invoke(app, ["grasp", "train", "--steps", str(GRASP_NET_STEPS), "--out",
                                   str(out), "--set", "run.snapshot_every=50"])
    assert res.exit_code == 0, res.output + str(res.exception)
    return out


@pytest.fixture
def tmpfs(tmp_path):
    """``tmpfs(size)``: a tmpfs of ``size`` ("400k", "3m") mounted at a fresh folder, for
    a disk that really fills up; unmounted afterwards. Skips with the reason where
    mounting is not permitted (it needs root, as CI has here)."""
    mounted = []

    def mount(size: str) -> Path:
        if os.geteuid() != 0:
            pytest.skip("mounting a small tmpfs needs root; run as root to test a full disk")
        mnt = tmp_path / f"disk{len(mounted)}"
        mnt.mkdir()
        res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                             capture_output=True, text=True)
        if res.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
        mounted.append(mnt)
        return mnt

    yield mount
    for mnt in mounted:
        subprocess.run(["umount", "-l", str(mnt)], check=False)

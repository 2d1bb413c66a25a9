"""An .rrd onto a disk that is already full, for real: a 3 MB tmpfs filled to the last
block (mounted when the tests run as root; skipped with the reason where mounting is not
permitted). `replay --save` and `train --view save:` give the full-disk line, exit 2,
and leave no file: neither an empty .rrd that would block the name nor a recording."""

from __future__ import annotations

import errno
import os

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app

runner = CliRunner()


@pytest.fixture
def full_disk(tmpfs):
    """A 3 MB tmpfs with every block taken by one file."""
    mnt = tmpfs("3m")
    with open(mnt / "filler", "wb") as f:
        try:
            while True:
                f.write(b"\0" * 65536)
                f.flush()
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    assert os.statvfs(mnt).f_bavail == 0
    return mnt


def _one_error(res) -> str:
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    return lines[0]


def test_replay_save_onto_a_full_disk_leaves_no_file(full_disk, train_run, tmp_path):
    run = train_run(tmp_path / "run.mcap", 2, "record.camera_frames=false")
    line = _one_error(runner.invoke(app, ["replay", str(run), "--save",
                                          str(full_disk / "x.rrd")]))
    assert "is full" in line and f"mount point {full_disk}" in line, line
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler"]
    (full_disk / "filler").unlink()  # room again: the name is free, the replay works
    res = runner.invoke(app, ["replay", str(run), "--save", str(full_disk / "x.rrd")])
    assert res.exit_code == 0, res.output


def test_train_view_save_onto_a_full_disk_leaves_no_file(full_disk, tmp_path):
    out = tmp_path / "tv.mcap"
    line = _one_error(runner.invoke(app, ["train", "--steps", "2", "--out", str(out),
                                          "--set", "record.camera_frames=false",
                                          "--view", f"save:{full_disk / 'tv.rrd'}"]))
    assert "is full" in line and "Rerun view" in line, line
    assert sorted(p.name for p in full_disk.iterdir()) == ["filler"]
    assert not out.exists()

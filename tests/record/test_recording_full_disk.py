"""A full disk, for real: a 400 KB tmpfs as the output folder (mounted when the tests run
as root, as CI does here; skipped with the reason otherwise). `train`, `replay --save` and
`report --out` each give one line naming the disk (`replay --save` run as its own process,
whose whole stderr is that line); the recording stays readable up to the step the line
names."""

from __future__ import annotations

import os
import subprocess

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.record.events import StepSummary
from softarm_cli.record.reader import open_recording

runner = CliRunner()


@pytest.fixture
def small_disk(tmpfs):
    """A 400 KB tmpfs mounted at a fresh folder."""
    return tmpfs("400k")


def _errors(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("error: ")]


def test_train_on_a_full_disk_says_where_and_up_to_which_step(small_disk):
    out = small_disk / "run.mcap"
    res = runner.invoke(app, ["train", "--steps", "200", "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.stderr
    (line,) = _errors(res.stderr)
    assert f"mount point {small_disk}" in line and "is full" in line, line
    last = int(line.rsplit("readable up to step ", 1)[1])
    rec = open_recording(out)
    assert rec.truncated
    assert [s.step for s in rec.events(kinds=(StepSummary,))] == list(range(last + 1))


def test_replay_and_report_onto_a_full_disk_give_one_line(small_disk, tmp_path, softarm_exe):
    run = tmp_path / "run.mcap"
    # PNG frames: an .rrd of a few MB, which the small disk cannot hold
    res = runner.invoke(app, ["train", "--steps", "12", "--out", str(run),
                              "--set", "record.frames=png"])
    assert res.exit_code == 0, res.output
    # an .rrd that does not fit, and one whose end alone does not fit; as a user runs it,
    # in its own process: its whole stderr is the one line (Rerun's SDK logs its own
    # failed writes through Rust's logger, on the process's stderr, unless RUST_LOG asks)
    env = {k: v for k, v in os.environ.items() if k != "RUST_LOG"}

    def replay(**more: str) -> subprocess.CompletedProcess:
        return subprocess.run([softarm_exe, "replay", str(run), "--save",
                               str(small_disk / "run.rrd")], capture_output=True, text=True,
                              env={**env, **more}, timeout=300)

    rrd_size = None
    for filler in (300_000, 0):
        (small_disk / "filler").write_bytes(b"\0" * filler)
        res = replay()
        assert res.returncode == 2, res.stdout + res.stderr
        lines = res.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
        assert "is full" in lines[0] and str(small_disk) in lines[0], lines[0]
        rrd_size = (small_disk / "run.rrd").stat().st_size
        (small_disk / "run.rrd").unlink()
    assert rrd_size > 300_000
    # a user's RUST_LOG wins: Rerun's own lines are back, and ours is still among them
    res = replay(RUST_LOG="warn")
    assert res.returncode == 2 and len(_errors(res.stderr)) == 1, res.stderr
    assert "No space left on device" in res.stderr.replace(_errors(res.stderr)[0], ""), \
        res.stderr
    (small_disk / "run.rrd").unlink()
    (small_disk / "filler").write_bytes(b"\0" * 380_000)
    res = runner.invoke(app, ["report", str(run), "--out", str(small_disk / "report")])
    assert res.exit_code == 2, res.output
    (line,) = _errors(res.stderr)
    assert "is full" in line and "report figure" in line, line
    # the recording it read is untouched and still complete
    assert not open_recording(run).truncated

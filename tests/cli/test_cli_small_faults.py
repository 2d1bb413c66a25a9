"""The smaller faults of the command line, each on real files, ports and processes: a
camera port in use for `softarm emulate`, a TOML file with a byte-order mark, a run
killed before its first network snapshot."""

from __future__ import annotations

import socket
import subprocess
import time

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.errors import RecordingError
from softarm_cli.record import topics
from softarm_cli.record.reader import open_recording

runner = CliRunner()


def _one_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert "Traceback" not in stderr
    return lines[0]


def test_emulate_on_a_camera_port_in_use_names_the_port(softarm_exe):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        res = subprocess.run([softarm_exe, "emulate", "--set", f"emulator.http_port={port}"],
                             capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr
    line = _one_error(res.stderr)
    assert f"emulator.http_port = {port}" in line and "in use" in line, line
    assert res.stdout == ""  # no device path printed for a line that is not served


@pytest.mark.parametrize("command", [["config", "show", "-c"], ["train", "--steps", "1",
                                                                 "-c"]])
def test_a_toml_file_with_a_bom_says_bom(tmp_path, command):
    cfg = tmp_path / "bom.toml"
    cfg.write_bytes(b"\xef\xbb\xbf[run]\nsteps = 3\n")
    res = runner.invoke(app, command + [str(cfg)])
    assert res.exit_code == 2, res.output
    line = _one_error(res.stderr)
    assert "byte-order mark (BOM" in line and str(cfg) in line, line


def test_a_spec_with_a_bom_says_bom(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_bytes(b"\xef\xbb\xbfseeds = [1]\n[variants.paper]\n")
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2, res.output
    assert "BOM" in _one_error(res.stderr)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_run_killed_before_its_first_snapshot_names_snapshot_every(softarm_exe, tmp_path):
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen([softarm_exe, "train", "--steps", "200", "--out", str(out),
                             "--set", "record.camera_frames=false",
                             "--set", "run.snapshot_every=150"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        steps = 0
        while steps < 3 and proc.poll() is None:
            time.sleep(0.5)
            try:
                steps = open_recording(out).message_counts.get(topics.STEP, 0)
            except RecordingError:
                pass
    finally:
        proc.kill()  # SIGKILL: no final snapshot
        proc.wait()
    assert steps >= 3
    for args in (["evaluate", str(out), "--targets", "1"],
                 ["train", "--resume", str(out), "--out", str(tmp_path / "more.mcap")]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, res.output
        line = _one_error(res.stderr)
        assert "no network snapshot" in line and "run.snapshot_every = 150" in line, line
    assert not (tmp_path / "more.mcap").exists()

"""Faults at the command line, each through the real `softarm` command or the CLI runner:
two writers of one file, runs that fail or are stopped before their first step, bad
cameras, bad rest durations, unwritable folders and existing .rrd files. Each case: the
exit code, one line, and what is (or is not) left on disk."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.config import Config
from softarm_cli.record.events import StepSummary
from softarm_cli.record.reader import open_recording

# one xdist worker for this module, so that its module fixture (small_run) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("cli-faults")

runner = CliRunner()


def _one_error(stderr: str) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    assert "Warning" not in stderr and "Traceback" not in stderr
    return lines[0]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory, train_run):
    return train_run(tmp_path_factory.mktemp("faults") / "small.mcap", 3)


@pytest.mark.slow
def test_two_writers_of_one_file_one_wins_the_other_gets_one_line(softarm_exe, tmp_path):
    out = tmp_path / "same.mcap"
    procs = [subprocess.Popen([softarm_exe, "train", "--steps", "3", "--seed", str(seed),
                               "--out", str(out)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for seed in (1, 2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    winner = next(i for i, (code, _) in enumerate(results) if code == 0)
    loser_err = results[1 - winner][1]
    assert "already exists" in _one_error(loser_err)
    rec = open_recording(out)  # intact, and the winner's run
    assert not rec.truncated
    assert rec.run_info["seed"] == str(winner + 1)
    assert [s.step for s in rec.events(kinds=(StepSummary,))] == [0, 1, 2]


@pytest.mark.slow
def test_default_names_of_runs_started_together_differ(softarm_exe, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[run]\nout_dir = "{tmp_path / "recs"}"\nsteps = 2\n')
    procs = [subprocess.Popen([softarm_exe, "train", "--config", str(cfg)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    assert [p.wait(timeout=300) for p in procs] == [0, 0]
    files = sorted((tmp_path / "recs").glob("*-train*.mcap"))
    assert len(files) == 2
    for f in files:
        assert [s.step for s in open_recording(f).events(kinds=(StepSummary,))] == [0, 1]


def test_a_run_that_cannot_start_leaves_no_file(tmp_path):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    existing_rrd = tmp_path / "there.rrd"
    existing_rrd.write_bytes(b"mine")
    cases = {
        "bogus view": ["--view", "bogus"],
        "busy served port": ["--view", "serve", "--set", f"view.web_port={port}"],
        "existing .rrd": ["--view", f"save:{existing_rrd}"],
        # camera 1 looking at its own position
        "camera without a line of sight": ["--set", "camera1.look_at_mm="
                                           + str(list(Config().camera1.position_mm))],
    }
    try:
        for name, extra in cases.items():
            out = tmp_path / f"{name.replace(' ', '-')}.mcap"
            res = runner.invoke(app, ["train", "--steps", "2", "--out", str(out), *extra])
            assert res.exit_code == 2, (name, res.output)
            _one_error(res.stderr)
            assert not out.exists(), name
    finally:
        busy.close()
    assert existing_rrd.read_bytes() == b"mine"


def test_a_failure_after_the_file_appears_removes_it(tmp_path):
    # the serial port is opened when the arm is built, after the file is created
    out = tmp_path / "serial.mcap"
    port = tmp_path / "no-such-port"
    res = runner.invoke(app, ["train", "--steps", "2", "--out", str(out),
                              "--arm", "serial", "--port", str(port)])
    assert res.exit_code == 2, res.output
    line = _one_error(res.stderr)
    assert "serial port" in line and str(port) in line, line
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_as_the_file_appears_gets_its_line(softarm_exe, tmp_path, signum):
    out = tmp_path / "sig.mcap"
    proc = subprocess.Popen([softarm_exe, "train", "--steps", "50", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not out.exists() and time.time() < deadline:
        time.sleep(0.001)
    proc.send_signal(signum)
    _stdout, stderr = proc.communicate(timeout=120)
    assert "Traceback" not in stderr
    if out.exists():  # it got past its first step: a normal early stop
        assert proc.returncode == 0, stderr
        rec = open_recording(out)
        assert not rec.truncated and rec.load_snapshot("final") is not None
        assert len(list(rec.events(kinds=(StepSummary,)))) >= 1
    else:
        assert proc.returncode == 1, stderr
        assert stderr.strip().splitlines()[-1] == (
            f"stopped before the first learning step: nothing recorded ({out} removed)")


def test_a_run_stopped_before_its_first_step_removes_its_rrd_too(tmp_path, monkeypatch):
    """The stop flag set before the first step (as a signal sets it): no recording, and no
    .rrd holding no step either, so neither name is blocked."""
    from softarm_cli import runner as rn

    real = rn.stop_on_signals

    @rn.contextmanager
    def stopped_at_once():
        with real() as flag:
            flag.set = True
            yield flag

    monkeypatch.setattr(rn, "stop_on_signals", stopped_at_once)
    out, rrd = tmp_path / "run.mcap", tmp_path / "run.rrd"
    res = runner.invoke(app, ["train", "--steps", "3", "--out", str(out), "--view",
                              f"save:{rrd}"])
    assert res.exit_code == 1, res.output
    assert "nothing recorded" in res.stderr.strip().splitlines()[-1]
    assert not out.exists() and not rrd.exists()


@pytest.mark.parametrize("command", [
    ["train", "--steps", "2"], ["arm", "pose", "--pressures", "30"],
    ["characterize", "relaxation"], ["bench", "train", "--steps", "1"], ["config", "show"]])
@pytest.mark.parametrize("camera", [
    "camera2.position_mm=" + str(list(Config().camera2.look_at_mm)),  # on its look-at point
    "camera1.position_mm=[1e300,0.0,0.0]",  # far beyond any use
    "camera1.look_at_mm=[0.0,0.0,-1e12]"])
def test_bad_cameras_are_refused_on_load(tmp_path, command, camera):
    res = runner.invoke(app, [*command, "--set", camera], env={"COLUMNS": "200"})
    assert res.exit_code == 2, res.output
    line = _one_error(res.stderr)
    assert "camera" in line and ("line of sight" in line or "out of range" in line), line


def test_far_but_allowed_cameras_give_no_numpy_or_mujoco_warnings(softarm_exe, tmp_path):
    # a real process: numpy warnings and MuJoCo's own (C-level) messages reach its stderr
    res = subprocess.run([softarm_exe, "arm", "pose", "--pressures", "30", "--out-dir",
                          str(tmp_path), "--set",
                          "camera1.position_mm=[100000.0,100000.0,100000.0]",
                          "--set", "camera2.position_mm=[-100000.0,0.0,-100000.0]"],
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONWARNINGS": "always"})
    assert res.returncode == 0, res.stderr
    assert "Warning" not in res.stderr and "nan" not in res.stderr.lower(), res.stderr
    assert (tmp_path / "camera1.png").exists()


def test_rest_beyond_a_week_is_one_line(small_run):
    for rest in ("1e308", "604801"):
        res = runner.invoke(app, ["evaluate", str(small_run), "--rest-s", rest])
        assert res.exit_code == 2, res.output
        assert "--rest-s" in _one_error(res.stderr)


def test_unwritable_outputs_are_one_line(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    cases = [(["train", "--steps", "2", "--out", str(blocker / "run.mcap")], "is a file"),
             (["arm", "pose", "--pressures", "30", "--out-dir", str(blocker / "pose")],
              "is a file")]
    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = False
    if os.geteuid() == 0:  # root writes through permissions: a read-only mount instead
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k,ro", "tmpfs",
                                  str(ro)], capture_output=True).returncode == 0
    else:
        ro.chmod(0o500)
    if mounted or os.geteuid() != 0:
        cases.append((["train", "--steps", "2", "--out", str(ro / "run.mcap")],
                      "read-only" if mounted else "permission denied"))
    try:
        for args, why in cases:
            res = runner.invoke(app, args)
            assert res.exit_code == 2, (args, res.output)
            assert why in _one_error(res.stderr), (args, res.stderr)
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(ro)], check=False)
        else:
            ro.chmod(0o700)


def test_existing_rrd_files_are_refused_unless_forced(small_run, tmp_path, monkeypatch):
    rrd = tmp_path / "mine.rrd"
    rrd.write_bytes(b"keep me")
    res = runner.invoke(app, ["replay", str(small_run), "--save", str(rrd)])
    assert res.exit_code == 2 and "already exists" in _one_error(res.stderr)
    assert rrd.read_bytes() == b"keep me"
    res = runner.invoke(app, ["replay", str(small_run), "--save", str(rrd), "--force"])
    assert res.exit_code == 0, res.output
    assert rrd.read_bytes() != b"keep me"

    # the default replay (no display: RUN.rrd beside the recording) refuses too
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    beside = small_run.with_suffix(".rrd")
    beside.write_bytes(b"keep me too")
    res = runner.invoke(app, ["replay", str(small_run)])
    assert res.exit_code == 2 and "--force" in _one_error(res.stderr)
    assert beside.read_bytes() == b"keep me too"
    beside.unlink()

    # --view save: on a live session
    res = runner.invoke(app, ["arm", "pose", "--pressures", "30", "--out-dir", str(tmp_path),
                              "--view", f"save:{rrd}"])
    assert res.exit_code == 2 and "already exists" in _one_error(res.stderr)

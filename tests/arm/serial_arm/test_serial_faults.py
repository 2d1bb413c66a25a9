"""`softarm train --arm serial` against the emulator when the line goes wrong, through real
pseudo-terminals: each fault gives exit code 2 and three lines on stderr, the cause (one
`error:` line, said once), the safe state (reached, or which units did not confirm it)
and what was recorded (the steps the file keeps); the safe state goes out wherever a port
still works, and the recording holds everything up to the fault and reads with `softarm
report`. Also: SIGTERM mid-run reaches the safe state, the whole emulator process being
killed, a camera stream that stops mid-run and a camera that is refused or answers 404
(no FFmpeg or OpenCV log lines on the terminal)."""

from __future__ import annotations

import http.server
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli.arm.serial.emulator import Fault
from softarm_cli.cli import app
from softarm_cli.config import Config
from softarm_cli.record.events import (
    GroundTruthEvent,
    Move,
    NetworkSnapshot,
    Observation,
    PressureCommandEvent,
    StepSummary,
    Target,
)
from softarm_cli.record.reader import open_recording

from .conftest import serial_sets

pytestmark = pytest.mark.slow
HOME = list(Config().arm.home_pressure_psi)


def _train(softarm_exe: str, sets: list[str], out: Path, steps: int = 40,
           timeout: float = 120) -> subprocess.CompletedProcess:
    cmd = [softarm_exe, "train", "--steps", str(steps), "--seed", "3", "--out", str(out)]
    for s in sets:
        cmd += ["--set", s]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _one_error_line(stderr: str) -> str:
    assert "Traceback" not in stderr, stderr
    errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, stderr
    return errors[0]


def _fault_lines(stderr: str, out: Path) -> tuple[str, str, str]:
    """The three lines of a fault mid-run: (cause, safe state, recorded); the recorded
    line's steps are the ones the file keeps. No third-party log line on stderr."""
    cause = _one_error_line(stderr)
    for noise in ("[http @", "WARN:", "[ERROR:", "OPENCV"):
        assert noise not in stderr, stderr
    lines = stderr.splitlines()
    i = lines.index(cause)
    assert lines[i + 1].startswith("safe state: ") and lines[i + 2].startswith("recorded: "), \
        stderr
    steps = [e.step for e in open_recording(out).events(kinds=(StepSummary,))]
    assert lines[i + 2].startswith(f"recorded: steps {steps[0]}..{steps[-1]} in {out}"), \
        (lines[i + 2], steps)
    return cause, lines[i + 1], lines[i + 2]


def _has_a_step(out: Path) -> bool:
    """Whether the growing recording ``out`` holds a completed learning step yet."""
    try:
        return any(True for _ in open_recording(out).events(kinds=(StepSummary,)))
    except Exception:  # noqa: BLE001 - not there yet, or its first chunk half-written
        return False


def _recording_reads(out: Path) -> dict:
    rec = open_recording(out)
    kinds: dict = {}
    for ev in rec.events():
        kinds[type(ev)] = kinds.get(type(ev), 0) + 1
    assert kinds.get(Observation, 0) >= 2 and kinds.get(PressureCommandEvent, 0) >= 2
    res = CliRunner().invoke(app, ["report", str(out), "--json", "--out", str(out.parent / "r")])
    assert res.exit_code == 0, res.output
    return kinds


FAULTS = [
    # (what goes wrong, lines, the fault, what the message names)
    ("garbage bytes", 5, Fault("garbage", unit=2, after=50), "unit 2"),
    ("a truncated frame", 5, Fault("truncate", unit=3, after=50), "truncated reply"),
    ("a NAK storm", 1, Fault("nak", unit=1, after=25), "NAK 01"),
    ("a unit stops answering", 5, Fault("silent", unit=4, after=50), "no reply"),
    ("a bad checksum", 5, Fault("badsum", unit=5, after=50), "bad checksum"),
    ("the device of unit 3 vanishing", 5, Fault("vanish", unit=3, after=50), "failed"),
]


@pytest.mark.parametrize("what,lines,fault,named", FAULTS, ids=[f[0] for f in FAULTS])
def test_a_line_fault_stops_the_run_cleanly(what, lines, fault, named, make_emulator,
                                            softarm_exe, tmp_path):
    emu = make_emulator(f"emulator.lines={lines}")
    out = tmp_path / "run.mcap"
    cmd = [softarm_exe, "train", "--steps", "40", "--seed", "3", "--out", str(out)]
    for s in serial_sets(emu):
        cmd += ["--set", s]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # the fault comes once a step is recorded, however long the first one took on a busy
    # machine: a fault before the first step leaves no recording to check
    while not _has_a_step(out) and proc.poll() is None:
        time.sleep(0.2)
    emu.inject(fault)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 2, stdout[-2000:] + stderr
    line, safe, _ = _fault_lines(stderr, out)
    assert named in line, line
    unit = fault.unit
    assert f"unit {unit}" in line, line
    # the safe state: confirmed by every other unit, and the faulty one is named
    others = [j for j in range(5) if j != unit - 1]
    assert safe.startswith(f"safe state: units {', '.join(str(j + 1) for j in others)} "
                           f"confirmed the home pressures") and \
        f"NOT confirmed by unit {unit}: " in safe and "arm.watchdog_s" in safe, safe
    held = emu.commanded_psi()
    assert held[others] == pytest.approx([HOME[j] for j in others], abs=0.02), what
    kinds = _recording_reads(out)
    assert kinds.get(GroundTruthEvent, 0) >= 2


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "Ctrl-C"])
def test_a_signal_mid_run_ends_in_the_safe_state(sig, make_emulator, softarm_exe, tmp_path):
    emu = make_emulator("emulator.lines=5")
    out = tmp_path / "run.mcap"
    cmd = [softarm_exe, "train", "--steps", "500", "--out", str(out)]
    for s in serial_sets(emu):
        cmd += ["--set", s]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # mid-run is after a learning step: 400 wire messages were a proxy for it that a
        # loaded machine spends in the first settle's encoder polls (the emulator's
        # physics runs in wall time), and a signal before the first step records
        # nothing, by design. The deadline is a guard against a run that never steps.
        deadline = time.monotonic() + 180
        while not (len(emu.wire_log) >= 400 and _has_a_step(out)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert proc.poll() is None
        assert _has_a_step(out)
        assert abs(emu.commanded_psi() - np.asarray(HOME)).max() > 1.0  # it is away from home
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "stopped early" in stdout  # the summary is the result: stdout
    assert "stopped early" not in stderr and "stopping after the current move" in stderr
    assert emu.commanded_psi() == pytest.approx(HOME, abs=0.02)
    rec = open_recording(out)
    assert not rec.truncated
    kinds = _recording_reads(out)
    # everything a simulator run records: targets, moves, commands, both frames of every
    # observation, ground truth (here the encoders'), step summaries, the network
    for kind in (Target, Move, StepSummary, NetworkSnapshot):
        assert kinds.get(kind, 0) >= 1, kind
    assert kinds[Observation] == kinds[GroundTruthEvent]
    evs = list(rec.events())
    obs = [e for e in evs if isinstance(e, Observation)]
    assert all(f.shape == (350, 565) and f.dtype == np.uint8 for o in obs for f in o.frames)
    assert sum(o.u is not None for o in obs) >= len(obs) - 1  # the lights were found
    gts = [e for e in evs if isinstance(e, GroundTruthEvent)]
    assert {g.source for g in gts} == {"encoders"}
    assert all(len(g.measured_pressures_psi) == 5 and len(g.lights_mm) == 2 for g in gts)
    summaries = [e for e in evs if isinstance(e, StepSummary)]
    assert all(s.final_error_mm is not None for s in summaries)
    ts = [e.t_s for e in evs]
    assert ts == sorted(ts) and ts[-1] > 5.0  # the arm's clock: unit time, s


def test_the_emulator_killed_mid_session(softarm_exe, tmp_path):
    emu = subprocess.Popen([softarm_exe, "emulate", "--set", "emulator.lines=5"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port, url1, url2 = (emu.stdout.readline().strip() for _ in range(3))
        assert port.count(",") == 4 and url1.endswith("/camera1.mjpg"), (port, url1)
        out = tmp_path / "run.mcap"
        train = subprocess.Popen(
            [softarm_exe, "train", "--steps", "500", "--out", str(out), "--arm", "serial",
             "--port", port, "--camera1", url1, "--camera2", url2],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 60
        while not _has_a_step(out) and time.monotonic() < deadline:
            time.sleep(0.2)
        emu.kill()  # SIGKILL: no goodbye on the line
        _, stderr = train.communicate(timeout=60)
    finally:
        for p in (emu,):
            if p.poll() is None:
                p.kill()
    assert train.returncode == 2, stderr
    line, safe, _ = _fault_lines(stderr, out)
    # the port fails, or first falls silent: a SIGKILLed process frees its memory before
    # its files close, and on a loaded machine the line can be quiet for the three tries
    # of a request (CI with a sweep beside it: "unit 1 on /dev/pts/1: no reply (request
    # R, 3 tries of 0.35 s)") before the kernel hangs the pseudo-terminal up. Either way
    # the port is gone by the safe state, below.
    assert ("failed" in line or "gone" in line or "stopped delivering" in line
            or "no reply" in line), line
    assert safe.startswith("safe state: NOT confirmed by any unit: units 1, 2, 3, 4, 5: "
                           "serial port gone;") and "watchdog" in safe, safe
    # the cause once: the ports' own error is not repeated for every unit
    why = re.search(r"\((.*)\)", line).group(1) if "(" in line else line
    assert stderr.count(why) == 1, stderr
    _recording_reads(out)


class _Relay(http.server.ThreadingHTTPServer):
    """An HTTP server that relays one emulator camera stream until ``cut`` is set, then
    drops every connection: a camera whose stream stops mid-run."""

    daemon_threads = True

    def __init__(self, url: str) -> None:
        self.url, self.cut = url, threading.Event()
        relay = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - http.server's name
                with urllib.request.urlopen(relay.url, timeout=10) as src:
                    self.send_response(200)
                    self.send_header("Content-Type", src.headers["Content-Type"])
                    self.end_headers()
                    while not relay.cut.is_set():
                        chunk = src.read1(65536)
                        if not chunk:
                            return
                        self.wfile.write(chunk)

            def log_message(self, *args):
                pass

        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()

    @property
    def address(self) -> str:
        return f"http://127.0.0.1:{self.server_port}/camera2.mjpg"


def test_a_camera_stream_that_stops_mid_run(make_emulator, softarm_exe, tmp_path):
    emu = make_emulator("emulator.lines=5", "camera2.read_timeout_s=1.0")
    relay = _Relay(emu.camera_urls[1])
    out = tmp_path / "run.mcap"
    sets = [s for s in serial_sets(emu) if not s.startswith("camera2.source")]
    cmd = [softarm_exe, "train", "--steps", "500", "--seed", "3", "--out", str(out),
           "--set", f'camera2.source="{relay.address}"', "--set", "camera2.read_timeout_s=1.0"]
    for s in sets:
        cmd += ["--set", s]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while not _has_a_step(out) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
        relay.cut.set()
        _, stderr = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
        relay.shutdown()
    assert proc.returncode == 2, stderr
    line, safe, _ = _fault_lines(stderr, out)
    assert line.startswith(f"error: camera 2 ({relay.address}): stopped delivering frames"), line
    assert safe == ("safe state: reached: all five units confirmed the home pressures, "
                    "gripper open"), safe
    assert emu.commanded_psi() == pytest.approx(HOME, abs=0.02)
    _recording_reads(out)


class _NotFound(http.server.BaseHTTPRequestHandler):
    def do_GET(self):  # noqa: N802 - http.server's name
        self.send_error(404)

    def log_message(self, *args):
        pass


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("case", ["refused", "404"])
def test_a_camera_that_does_not_open_says_why(case, make_emulator, softarm_exe, tmp_path):
    emu = make_emulator("emulator.lines=5")
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _NotFound)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    port = _free_port() if case == "refused" else srv.server_port
    url = f"http://127.0.0.1:{port}/camera2.mjpg"
    sets = [s for s in serial_sets(emu) if not s.startswith("camera2.source")]
    try:
        res = _train(softarm_exe, sets + [f'camera2.source="{url}"'], tmp_path / "run.mcap")
    finally:
        srv.shutdown()
    assert res.returncode == 2, res.stderr
    line = _one_error_line(res.stderr)
    why = (f"connection refused: nothing listens at 127.0.0.1:{port}" if case == "refused"
           else f"the server at 127.0.0.1:{port} answered HTTP 404 Not Found")
    assert line == f"error: camera 2 ({url}): {why}", line
    assert "did not open within" not in res.stderr
    for noise in ("[http @", "WARN:", "[ERROR:"):
        assert noise not in res.stderr, res.stderr
    assert not (tmp_path / "run.mcap").exists()  # no step: nothing kept
    assert emu.commanded_psi() == pytest.approx(HOME, abs=0.02)


def test_softarm_emulate_prints_its_device_and_cameras_and_stops_on_sigint(softarm_exe):
    emu = subprocess.Popen([softarm_exe, "emulate"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        lines = [emu.stdout.readline().strip() for _ in range(3)]
        assert Path(lines[0]).exists() and lines[0].startswith("/dev/")
        import urllib.request

        jpeg = urllib.request.urlopen(lines[1].replace(".mjpg", ".jpg"), timeout=10).read()
        assert jpeg[:2] == b"\xff\xd8"
        emu.send_signal(signal.SIGINT)
        assert emu.wait(timeout=20) == 0
        assert "Traceback" not in emu.stderr.read()
    finally:
        if emu.poll() is None:
            emu.kill()
    assert sys.executable  # the same interpreter ran both


def test_a_network_trained_on_the_simulator_is_evaluated_on_the_serial_arm(
        make_emulator, softarm_exe, tmp_path):
    import json

    run = tmp_path / "sim.mcap"
    res = CliRunner().invoke(app, ["train", "--steps", "3", "--out", str(run)])
    assert res.exit_code == 0, res.output
    emu = make_emulator("emulator.lines=5")
    n0 = len(emu.wire_log)
    cmd = [softarm_exe, "evaluate", str(run), "--targets", "1", "--json", "--arm", "serial",
           "--port", emu.port_option, "--camera1", emu.camera_urls[0],
           "--camera2", emu.camera_urls[1]]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    stats = json.loads(res.stdout)
    assert stats["targets"] == 1 and stats["final_error_mm"]["median"] is not None
    assert len(emu.wire_log) - n0 > 30  # it really drove the serial arm
    assert emu.commanded_psi() == pytest.approx(HOME, abs=0.02)  # and left it safe

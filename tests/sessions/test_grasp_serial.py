"""Grasping through the serial arm, end to end: `softarm grasp train` and `softarm grasp
demo` with `--arm serial` against the emulator (real pseudo-terminals, MJPEG cameras over
HTTP, the workcell on its control channel), the operator's prompts answered through a
real pty as a person would, `--yes`, and a line fault in the middle of a grasp."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from softarm_cli.arm.serial.emulator import Fault
from softarm_cli.config import Config
from softarm_cli.experiments import EXPERIMENTS
from softarm_cli.record.events import (CylinderTruth, GraspTrial, GroundTruthEvent,
                                       GripperCommand, StepSummary)
from softarm_cli.record.reader import open_recording

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("grasp_net")]
HOME = np.asarray(Config().arm.home_pressure_psi)
# the line at 115200 baud on both ends: what is tested is the protocol, the prompts and the
# judgement, not the paper rig's 9600 baud (docs/results.md has a demo run at 9600)
LINE = ["arm.baud=115200"]


@pytest.fixture
def emulator():
    """An emulator hosting the workcell (the demo's placement rule), stopped afterwards."""
    from softarm_cli.arm.factory import make_emulator
    from softarm_cli.config import load_config

    started = []

    def make(*sets: str):
        cfg = load_config(None, ["emulator.workcell=true", *LINE, *sets])
        emu = make_emulator(cfg, place=EXPERIMENTS.get("grasp-demo").place).start()
        started.append(emu)
        return emu

    yield make
    for emu in started:
        emu.stop()


def _arm_args(emu) -> list[str]:
    return ["--arm", "serial", "--port", emu.port_option, "--camera1", emu.camera_urls[0],
            "--camera2", emu.camera_urls[1], *(a for s in LINE for a in ("--set", s))]


def _post(url: str) -> dict:
    req = urllib.request.Request(url, data=b"", method="POST")
    with urllib.request.urlopen(req, timeout=60) as r:
        return json.loads(r.read())


def _trials(out: Path) -> list[GraspTrial]:
    return list(open_recording(out).events(kinds=(GraspTrial,)))


def test_grasp_train_runs_through_the_serial_arm(emulator, softarm_exe, tmp_path):
    emu = emulator()
    out = tmp_path / "grasp.mcap"
    res = subprocess.run([softarm_exe, "grasp", "train", "--steps", "3", "--out", str(out),
                          *_arm_args(emu)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr
    rec = open_recording(out)
    steps = list(rec.events(kinds=(StepSummary,)))
    assert [s.step for s in steps] == [0, 1, 2]
    assert all(np.isfinite(s.orientation_coarse_error_px) for s in steps)
    truths = list(rec.events(kinds=(GroundTruthEvent,)))
    assert truths and {t.source for t in truths} == {"encoders"}
    assert "arm.backend = \"serial\"" in rec.config_toml or "backend = \"serial\"" in rec.config_toml
    assert emu.commanded_psi() == pytest.approx(HOME, abs=0.02)  # the safe state


def test_grasp_demo_with_yes_runs_through_the_emulator(emulator, grasp_net, softarm_exe,
                                                      tmp_path):
    emu = emulator()
    out = tmp_path / "demo.mcap"
    res = subprocess.run([softarm_exe, "grasp", "demo", "--net", str(grasp_net), "--trials",
                          "1", "--seed", "2", "--out", str(out), "--yes", "--workcell-url",
                          emu.workcell_url, *_arm_args(emu)],
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("trial")]
    assert len(lines) == 1 and "judged by the cameras" in res.stdout, res.stdout
    assert "ground truth: " in res.stdout  # the channel's truth, beside the cameras'
    trials = _trials(out)
    assert [t.step for t in trials] == [0]
    for t in trials:
        assert t.judged_by == "cameras"
        assert t.truth_success is not None  # the channel's ground truth, recorded beside
    rec = open_recording(out)
    placed = [e for e in rec.events(kinds=(CylinderTruth,)) if e.label == "placed"]
    assert len(placed) == 1 + sum(t.redraws for t in trials)
    assert {e.source for e in rec.events(kinds=(GroundTruthEvent,))} == {"encoders"}
    assert emu.commanded_psi() == pytest.approx(HOME, abs=0.02)
    assert not emu.gripper_closed  # the demo parks with the gripper open, nothing held


class _Pty:
    """A command on a real pseudo-terminal: what it writes, and answers typed into it."""

    def __init__(self, cmd: list[str]) -> None:
        self.pid, self.fd = pty.fork()
        if self.pid == 0:  # the child: the command, its stdin, stdout and stderr the pty
            os.execvp(cmd[0], cmd)
        self.text = ""

    def expect(self, pattern: str, timeout_s: float = 600.0) -> str:
        """Read until ``pattern`` appears after what was already matched; the text read."""
        start = len(self.text)
        end = time.monotonic() + timeout_s
        while pattern not in self.text[start:]:
            if time.monotonic() > end:
                raise AssertionError(f"{pattern!r} never came; got:\n{self.text[-3000:]}")
            r, _, _ = select.select([self.fd], [], [], 1.0)
            if r:
                try:
                    data = os.read(self.fd, 65536)
                except OSError:
                    raise AssertionError(f"ended before {pattern!r}:\n{self.text[-3000:]}")
                self.text += data.decode(errors="replace")
        return self.text[start:]

    def type(self, line: str) -> None:
        os.write(self.fd, line.encode() + b"\r")

    def wait(self) -> int:
        while True:  # drain what is left, then reap
            try:
                r, _, _ = select.select([self.fd], [], [], 1.0)
                if r:
                    data = os.read(self.fd, 65536)
                    if not data:
                        break
                    self.text += data.decode(errors="replace")
            except OSError:
                break
        _, status = os.waitpid(self.pid, 0)
        os.close(self.fd)
        return os.waitstatus_to_exitcode(status)


def test_the_operator_places_and_takes_the_cylinder_at_the_prompts(emulator, grasp_net,
                                                                   softarm_exe, tmp_path):
    emu = emulator()
    out = tmp_path / "demo.mcap"
    term = _Pty([softarm_exe, "grasp", "demo", "--net", str(grasp_net), "--trials", "2",
                 "--seed", "2", "--out", str(out), "--workcell-url", emu.workcell_url,
                 *_arm_args(emu)])
    try:
        prompt = term.expect("press Enter")
        # the picture: both cameras, the learned workspace marked
        assert "camera 1" in prompt and "camera 2" in prompt and "+" in prompt, prompt
        assert "inside the region" in prompt
        # the person puts the cylinder down (here through the emulator's channel) ...
        _post(f"{emu.workcell_url}/place?seed=7")
        term.type("")  # ... and presses Enter
        while True:  # redrawn placements are asked again, with the reason
            seen = term.expect("press Enter")
            if "Take hold of it" in seen or "trial   0" in seen:
                break
            assert "could not use that placement" in seen, seen
            _post(f"{emu.workcell_url}/place?seed={8 + seen.count('could not')}")
            term.type("")
        if "Take hold of it" in seen:
            assert emu.gripper_closed  # the gripper holds it until the person has it
            _post(f"{emu.workcell_url}/remove")
            term.type("")
            term.expect("trial   0")
        term.expect("press Enter")  # trial 1's placement: the person stops the demo here
        term.type("q")
        code = term.wait()
    finally:
        if term.pid:
            try:
                os.kill(term.pid, 9)
            except ProcessLookupError:
                pass
    assert code == 0, term.text[-3000:]
    assert "stopped early" in term.text and "Traceback" not in term.text, term.text[-3000:]
    trials = _trials(out)
    assert [t.step for t in trials] == [0]
    assert trials[0].judged_by == "cameras" and trials[0].truth_success is not None
    assert not emu.gripper_closed


def test_a_line_fault_in_the_middle_of_a_grasp_leaves_the_safe_state_and_the_recording(
        emulator, grasp_net, softarm_exe, tmp_path):
    emu = emulator()
    out = tmp_path / "demo.mcap"
    proc = subprocess.Popen([softarm_exe, "grasp", "demo", "--net", str(grasp_net), "--trials",
                             "2", "--seed", "2", "--out", str(out), "--yes", "--workcell-url",
                             emu.workcell_url, *_arm_args(emu)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def fault_after_the_first_trial() -> None:
        # once trial 0 is in the file, unit 2 goes silent a few hundred requests into trial 1
        while proc.poll() is None:
            try:
                if _trials(out):
                    emu.inject(Fault("silent", unit=2, after=300))
                    return
            except Exception:  # noqa: BLE001 - the file is still being written
                pass
            time.sleep(0.5)

    watcher = threading.Thread(target=fault_after_the_first_trial, daemon=True)
    watcher.start()
    stdout, stderr = proc.communicate(timeout=900)
    assert proc.returncode == 2, stdout[-2000:] + stderr
    assert "Traceback" not in stderr
    errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "unit 2" in errors[0], stderr
    lines = stderr.splitlines()
    i = lines.index(errors[0])
    safe, recorded = lines[i + 1], lines[i + 2]
    assert safe.startswith("safe state: units 1, 3, 4, 5 confirmed the home pressures"), safe
    assert "NOT confirmed by unit 2" in safe
    # the gripper as it was: kept closed when the fault came while it held the cylinder
    grip = "gripper kept closed" if emu.gripper_closed else "gripper open"
    assert grip in safe, safe
    trials = _trials(out)
    assert recorded.startswith(f"recorded: steps 0..{trials[-1].step} in {out}"), recorded
    assert emu.commanded_psi()[[0, 2, 3, 4]] == pytest.approx(HOME[[0, 2, 3, 4]], abs=0.02)
    closes = [e for e in open_recording(out).events(kinds=(GripperCommand,))]
    assert closes  # the file holds the trial's events up to the fault

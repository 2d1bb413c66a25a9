"""The ``Arm`` contract every backend keeps, run against each backend in ``BACKENDS``.

To add a backend append ``(name, factory, clock_slack_s)`` where ``factory(cfg)``
returns a fresh arm and ``clock_slack_s`` is how far past a requested rest or settle
timeout its clock may run (the simulator steps in control periods; a serial arm learns
the time by reading the units, one read of the line at a time). Besides the protocol,
a backend is expected to expose ``last_command`` (the most recent ``PressureCommand``
it sent, including the one of ``safe_stop``) so that the safe state can be checked
from outside. Both refuse a command outside the limits with ArmError (neither clamps
silently).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from softarm_cli.arm.protocol import Arm, Frames, PressureCommand, SettleResult
from softarm_cli.arm.factory import make_arm, make_emulator
from softarm_cli.arm.serial.emulator import Emulator
from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config, pressure_step_psi
from softarm_cli.errors import ArmError

# one xdist worker for this module: its module fixture (backend, factory and slack) is then built
# once, not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("arm-contract")

_EMULATORS: list[Emulator] = []


def _serial_over_emulator(cfg):
    """A SerialArm on a fresh emulator's pseudo-terminal (a port has one owner at a time)."""
    emu = make_emulator(cfg, seed=0).start()
    _EMULATORS.append(emu)
    r = dataclasses.replace
    cfg = r(cfg, arm=r(cfg.arm, backend="serial", port=emu.ports[0]),
            camera1=r(cfg.camera1, source=emu.camera_urls[0]),
            camera2=r(cfg.camera2, source=emu.camera_urls[1]))
    return make_arm(cfg)


def _wrapped_sim(cfg):
    """The simulator inside both built-in arm wrappers, already in effect (arm/wrappers.py):
    a wrapper is an Arm and keeps the whole contract."""
    wrappers = ('[{kind = "knock-camera", camera = 1, dx_px = 4.0, dy_px = -3.0, at_s = 0.0}, '
                '{kind = "replace-tube", joint = 2, force_scale = 1.3, at_s = 0.0}]')
    wrapped = load_config(None, [f"arm.wrappers={wrappers}"])
    arm = make_arm(dataclasses.replace(cfg, arm=wrapped.arm), seed=0)
    assert type(arm).__name__ == "ReplaceTube" and type(arm.arm).__name__ == "KnockCamera"
    return arm


BACKENDS = [
    ("sim", lambda cfg: SimArm(cfg, seed=0), 0.02),
    ("sim-wrapped", _wrapped_sim, 0.02),
    # its clock is the wall clock: how far a rest overruns is the machine's load (17 s
    # once on a loaded CI run), not the backend's, so the bound only catches a rest or
    # settle that does not return
    ("serial-emulated", _serial_over_emulator, 60.0),
]


@pytest.fixture(scope="module", autouse=True)
def _stop_emulators():
    yield
    while _EMULATORS:
        _EMULATORS.pop().stop()


@pytest.fixture(scope="module")
def cfg():
    return load_config(None)


@pytest.fixture(scope="module", params=BACKENDS, ids=[b[0] for b in BACKENDS])
def backend(request):
    return request.param


@pytest.fixture(scope="module")
def factory(backend):
    return backend[1]


@pytest.fixture(scope="module")
def slack(backend):
    return backend[2]


@pytest.fixture(scope="module")
def arm(factory, cfg):
    """One arm shared by the tests that do not care about its state."""
    a = factory(cfg)
    yield a
    a.close()


def test_is_an_arm(arm, cfg):
    assert isinstance(arm, Arm)
    assert arm.n_joints == 5
    assert arm.pressure_max_psi == cfg.arm.pressure_max_psi


def test_command_returns_quantised_pressures_in_range(arm, cfg):
    lsb = pressure_step_psi(cfg)
    levels = 2 ** cfg.arm.pressure_bits - 1
    want = [31.234, 40.0, 44.5, 28.77, 30.0]
    sent = arm.command(want)
    assert isinstance(sent, PressureCommand)
    assert len(sent.pressures_psi) == 5 and len(sent.counts) == 5
    for w, q, c, tot in zip(want, sent.pressures_psi, sent.counts, cfg.arm.total_pressure_psi):
        assert 0 <= c <= levels
        assert q == pytest.approx(c * lsb, abs=1e-9)
        assert 0.0 <= q <= tot
        assert abs(q - w) <= lsb / 2 + 1e-9
    assert math.isfinite(sent.t_s)


@pytest.mark.parametrize("bad", [
    [30.0] * 4,
    [30.0] * 6,
    [30.0, float("nan"), 30.0, 30.0, 30.0],
    [30.0, 30.0, -0.5, 30.0, 30.0],
    [30.0, 30.0, 30.0, 61.0, 30.0],
    [30.0, 30.0, 30.0, 30.0, float("inf")],
    ["a", 30.0, 30.0, 30.0, 30.0],
])
def test_bad_commands_raise_arm_error_with_one_line(arm, bad):
    with pytest.raises(ArmError) as err:
        arm.command(bad)
    msg = str(err.value)
    assert msg and "\n" not in msg


def test_settle_returns_a_settle_result(arm, cfg, slack):
    arm.command(list(cfg.arm.home_pressure_psi))
    res = arm.settle()
    assert isinstance(res, SettleResult)
    assert isinstance(res.settled, bool)
    assert 0.0 <= res.duration_s <= cfg.settle.timeout_s + slack
    assert res.residual_speed_deg_s >= 0.0


def test_capture_gives_two_uint8_frames_of_the_configured_size(arm, cfg, slack):
    frames = arm.capture()
    assert isinstance(frames, Frames)
    assert len(frames.images) == 2
    for img, cam in zip(frames.images, (cfg.camera1, cfg.camera2)):
        assert isinstance(img, np.ndarray)
        assert img.dtype == np.uint8
        assert img.shape == (cam.height_px, cam.width_px)
        assert img.max() > cfg.vision.threshold  # the lights are in view
    assert 0.0 <= arm.now() - frames.t_s <= slack


def test_clock_advances(arm, cfg, slack):
    t0 = arm.now()
    p = list(cfg.arm.home_pressure_psi)
    p[1] += 3.0
    arm.command(p)
    arm.settle()
    t1 = arm.now()
    assert t1 > t0
    arm.rest(2.5)
    assert t1 + 2.5 - 0.02 <= arm.now() <= t1 + 2.5 + slack


def test_ground_truth_when_reported_is_complete(arm):
    gt = arm.ground_truth()
    if gt is None:
        pytest.skip("backend reports no ground truth")
    assert len(gt.joint_angles_deg) == 5 and len(gt.lights_mm) == 2
    assert all(math.isfinite(v) for p in gt.lights_mm for v in p)
    if gt.source == "simulator":
        assert len(gt.tube_temperature_c) == 5 and len(gt.lights_px) == 4
        assert all(math.isfinite(v) for p in gt.lights_px for v in p)
    else:  # a real arm reports its encoders and measured pressures, and says so
        assert gt.source == "encoders"
        assert len(gt.measured_pressures_psi) == 5


def test_safe_stop_leaves_home_pressures_and_close_is_idempotent(factory, cfg):
    arm = factory(cfg)
    try:
        arm.command([40.0, 45.0, 20.0, 35.0, 25.0])
        arm.settle()
        arm.safe_stop()
        home = arm.command(list(cfg.arm.home_pressure_psi)).pressures_psi  # what home quantises to
        arm.command([40.0, 45.0, 20.0, 35.0, 25.0])
        arm.safe_stop()
        assert arm.last_command.pressures_psi == pytest.approx(home)
        arm.safe_stop()  # again: still fine
    finally:
        arm.close()
        arm.close()
    arm.safe_stop()  # never raises, even closed
    with pytest.raises(ArmError):
        arm.command(list(cfg.arm.home_pressure_psi))

"""SerialArm (built by arm/factory.py) against the emulator on real pseudo-terminals:
handshake, limits on the wire, slew ramps, retries, faults, the safe state and the
watchdog."""

from __future__ import annotations

import time

import numpy as np
import pytest

from softarm_cli.arm.limits import pressure_limits
from softarm_cli.arm.serial import protocol as sp
from softarm_cli.arm.factory import make_arm
from softarm_cli.arm.serial.emulator import Fault
from softarm_cli.config import Config
from softarm_cli.errors import ArmError

from .conftest import host_config

HOME = np.asarray(Config().arm.home_pressure_psi)  # where connect and the safe state send the arm

FAST = ["arm.reply_margin_s=0.05"]  # a missing reply is noticed quickly in these tests


def _pressure_lines(emu, since: int) -> list[sp.SetPressures]:
    reqs = [sp.decode_request(line) for line in list(emu.wire_log)[since:]]
    return [r for r in reqs if isinstance(r, sp.SetPressures)]


def test_connect_identifies_every_unit_then_goes_home(make_emulator):
    emu = make_emulator()
    arm = make_arm(host_config(emu))
    try:
        reqs = [sp.decode_request(line) for line in emu.wire_log]
        for kind in (sp.Identify, sp.SetWatchdog, sp.ReadState, sp.SetPressures):
            assert sorted(r.unit for r in reqs if isinstance(r, kind))[:5] == [1, 2, 3, 4, 5]
        # the handshake comes first, and the watchdog is set before any pressure
        first_p = next(i for i, r in enumerate(reqs) if isinstance(r, sp.SetPressures))
        assert all(isinstance(r, sp.Identify) for r in reqs[:5])
        assert {r.unit for r in reqs[:first_p] if isinstance(r, sp.SetWatchdog)} == {1, 2, 3, 4, 5}
        wd = [r for r in reqs if isinstance(r, sp.SetWatchdog)][0]
        assert wd.timeout_ms == 2000
        assert emu.commanded_psi() == pytest.approx(HOME, abs=0.02)
    finally:
        arm.close()


def test_a_unit_that_does_not_answer_is_named(make_emulator):
    emu = make_emulator()
    emu.inject(Fault("silent", unit=3))
    t0 = time.monotonic()
    with pytest.raises(ArmError) as err:
        make_arm(host_config(emu, *FAST))
    msg = str(err.value)
    assert "unit 3" in msg and "identity handshake" in msg and "3 tries" in msg, msg
    assert "\n" not in msg
    assert time.monotonic() - t0 < 3.0
    # nothing was commanded, so nothing needs venting: no pressure ever went out
    assert _pressure_lines(emu, 0) == []


def test_out_of_range_pressures_never_reach_the_wire(make_emulator):
    sets = ["arm.total_pressure_psi=[70.0, 60.0, 60.0, 60.0, 60.0]", "arm.slew_max_psi=12.0"]
    emu = make_emulator(*sets)
    cfg = host_config(emu, *sets)
    lo, hi = pressure_limits(cfg.arm)
    assert lo[0] == 10.0  # tube 2 of joint 1 would pass 60 psi below 10 psi on tube 1
    lsb = cfg.arm.pressure_max_psi / (2 ** cfg.arm.pressure_bits - 1)
    arm = make_arm(cfg)
    try:
        for bad in ([9.0, 30, 30, 30, 30], [30, 61.0, 30, 30, 30], [30, 30, -1.0, 30, 30],
                    [30, 30, 30, float("nan"), 30], [30, 30, 30, 30]):
            n = len(emu.wire_log)
            with pytest.raises(ArmError):
                arm.command(bad)
            assert _pressure_lines(emu, n) == [], bad  # refused on the host: nothing sent
        n = len(emu.wire_log)
        rng = np.random.default_rng(3)
        prev = np.array(arm.last_command.pressures_psi)
        for _ in range(3):
            want = rng.uniform(lo, hi)
            want[0] = lo[0] if _ % 2 else hi[0]  # the edges of the allowed range
            sent = arm.command(want)
            # nearest count, or the next one inside when the nearest is outside the limits
            assert np.abs(np.array(sent.pressures_psi) - want).max() <= lsb + 1e-9
        lines = _pressure_lines(emu, n)
        per_unit: dict[int, list] = {}
        for r in lines:
            c1, c2 = r.counts
            j = r.unit - 1
            assert lo[j] - 1e-9 <= c1 * lsb <= hi[j] + 1e-9
            assert 0 <= c2 * lsb <= cfg.arm.pressure_max_psi + 1e-9
            per_unit.setdefault(r.unit, []).append(c1 * lsb)
        for u, ps in per_unit.items():
            steps = np.abs(np.diff([prev[u - 1]] + ps))
            assert steps.max() <= 12.0 + lsb, (u, steps.max())  # the slew limit
        assert max(len(v) for v in per_unit.values()) > 3  # big changes went out as ramps
    finally:
        arm.close()


def test_a_short_burst_of_line_faults_is_retried(make_emulator):
    emu = make_emulator()
    arm = make_arm(host_config(emu, *FAST))
    try:
        for f in (Fault("nak", unit=2, count=1), Fault("badsum", unit=4, count=1),
                  Fault("garbage", unit=1, count=1), Fault("truncate", unit=5, count=1)):
            emu.inject(f)
        sent = arm.command([32.0, 44.0, 46.0, 30.0, 30.0])
        assert sent.pressures_psi[1] == pytest.approx(44.0, abs=0.02)
        assert arm.retries_used >= 4
        time.sleep(0.05)
        assert emu.commanded_psi() == pytest.approx(sent.pressures_psi, abs=1e-9)
    finally:
        arm.close()


def test_a_nak_storm_stops_the_arm_and_the_others_still_get_the_safe_state(make_emulator):
    emu = make_emulator()
    arm = make_arm(host_config(emu, *FAST))
    arm.command([32.0, 44.0, 46.0, 33.0, 30.0])
    emu.inject(Fault("nak", unit=2))
    with pytest.raises(ArmError) as err:
        arm.command([34.0, 45.0, 47.0, 34.0, 30.0])
    assert "unit 2" in str(err.value) and "NAK 01" in str(err.value)
    with pytest.raises(ArmError) as err:
        arm.close()
    msg, (safe,) = str(err.value), err.value.__notes__  # the cause, then the safe state
    assert "unit 2" in msg and "NAK 01" in msg and "confirmed" not in msg, msg
    assert safe.startswith("safe state: units 1, 3, 4, 5 confirmed the home pressures, "
                           "gripper open; NOT confirmed by unit 2: "), safe
    assert "\n" not in msg
    held = emu.commanded_psi()
    assert held[[0, 2, 3, 4]] == pytest.approx(HOME[[0, 2, 3, 4]], abs=0.02)
    assert held[1] != pytest.approx(HOME[1], abs=0.5)  # unit 2 never heard it


def test_a_closed_gripper_is_kept_closed_in_the_safe_state(make_emulator):
    # it may hold the cylinder: a fault or an exit must not drop it from height
    emu = make_emulator()
    arm = make_arm(host_config(emu, *FAST))
    arm.command([32.0, 44.0, 46.0, 33.0, 30.0])
    arm.set_gripper(True)
    assert emu.gripper_closed
    emu.inject(Fault("silent", unit=3))
    with pytest.raises(ArmError) as err:
        arm.command([34.0, 45.0, 47.0, 34.0, 30.0])
    with pytest.raises(ArmError):
        arm.close()
    (safe,) = err.value.__notes__
    assert safe.startswith("safe state: units 1, 2, 4, 5 confirmed the home pressures, "
                           "gripper kept closed"), safe
    assert emu.gripper_closed  # confirmed closed, never opened
    held = emu.commanded_psi()
    assert held[[0, 1, 3, 4]] == pytest.approx(HOME[[0, 1, 3, 4]], abs=0.02)
    # and a new connection leaves it as the units report it
    emu.clear_faults()
    again = make_arm(host_config(emu, *FAST))
    assert emu.gripper_closed
    again.set_gripper(False)
    again.close()
    assert not emu.gripper_closed


def test_settle_watches_the_encoders_and_ground_truth_is_marked(make_emulator):
    emu = make_emulator()
    # the emulator runs its physics in wall time: on a loaded machine the swing takes
    # longer than settle's default 6 s, so the timeout is far off; settled (not timed
    # out) is what shows the encoders were watched
    arm = make_arm(host_config(emu, "settle.timeout_s=120"))
    try:
        before = arm.ground_truth()
        sent = arm.command([30.0, 46.0, 48.0, 30.0, 30.0])
        res = arm.settle()
        assert res.settled and res.residual_speed_deg_s < 0.2
        assert 0.2 <= res.duration_s < 120.0
        gt = arm.ground_truth()
        assert gt.source == "encoders" and before.source == "encoders"
        assert gt.joint_angles_deg[1] > before.joint_angles_deg[1] + 5  # the upper arm swung out
        assert gt.measured_pressures_psi == pytest.approx(sent.pressures_psi, abs=0.15)
        assert len(gt.lights_mm) == 2 and gt.tube_temperature_c == () and gt.lights_px == ()
        assert gt.gripper_mm[0] > before.gripper_mm[0] + 50  # out along +x, mm
    finally:
        arm.close()


def test_the_watchdog_vents_when_the_host_goes_silent(make_emulator):
    wd = ["arm.watchdog_s=0.8"]  # well above a settle poll (0.23 s) on a busy machine
    emu = make_emulator(*wd)
    arm = make_arm(host_config(emu, *wd))
    try:
        arm.command([40.0, 45.0, 47.0, 36.0, 24.0])
        arm.settle()
        assert emu.tube_pressures_psi() == pytest.approx([40.0, 45.0, 47.0, 36.0, 24.0], abs=0.1)
        time.sleep(2.0)  # the host says nothing for > 0.8 s of wall time
        assert emu.tube_pressures_psi() == pytest.approx(HOME, abs=0.1)  # vented
        assert all(n >= 1 for n in emu.vented().values())
        with pytest.raises(ArmError) as err:
            arm.settle()
        assert "watchdog vented" in str(err.value)
    finally:
        arm.close()  # the safe state still goes out
    assert emu.commanded_psi() == pytest.approx(HOME, abs=0.02)
    # and the fault, on its way out, says so under its cause
    assert err.value.__notes__ == ["safe state: reached: all five units confirmed the home "
                                   "pressures, gripper open"]


def test_the_device_vanishing_is_an_arm_error_and_close_says_the_safe_state_failed(make_emulator):
    emu = make_emulator()
    arm = make_arm(host_config(emu, *FAST))
    emu.vanish()
    with pytest.raises(ArmError) as err:
        arm.command([32.0, 44.0, 46.0, 30.0, 30.0])
    assert "failed" in str(err.value) or "gone" in str(err.value)
    with pytest.raises(ArmError) as err:
        arm.close()
    (safe,) = err.value.__notes__
    assert safe.startswith("safe state: NOT confirmed by any unit: units 1, 2, 3, 4, 5: serial "
                           "port gone;") and "watchdog" in safe, safe
    arm.close()  # idempotent


def test_five_lines_one_unit_each(make_emulator):
    emu = make_emulator("emulator.lines=5")
    assert len(emu.ports) == 5
    arm = make_arm(host_config(emu))
    try:
        t0 = time.monotonic()
        arm.command([32.0, 44.0, 46.0, 30.0, 30.0])
        parallel = time.monotonic() - t0
        assert parallel < 0.12  # five 30-byte exchanges side by side, not one after another
        assert arm.settle().settled
    finally:
        arm.close()

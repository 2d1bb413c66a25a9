"""``SerialArm``: a SoftArm on servo-drive units (SDUs) over RS-232, behind the ``Arm`` protocol.

Lines are opened with ``serial.serial_for_url``, so a device path (``/dev/ttyUSB0``, a
pseudo-terminal of ``softarm emulate``) and pyserial URLs (``socket://``, ``loop://``,
``spy://``) all work. ``arm.port`` is one shared line (units addressed 1-5) or a list of
five, one line per unit as on the paper's rig; requests on different lines travel in
parallel.

What the host guarantees before a byte leaves it:

- a command outside each tube's allowed range (``arm/limits.py``, the rule the
  simulator uses) is refused with ArmError, like ``SimArm``; what is sent is passed
  through ``clamp_pressures`` once more and quantised inside the limits, so an
  out-of-range count never reaches the wire;
- no command changes a tube-1 pressure by more than ``arm.slew_max_psi``: larger
  changes go out as a ramp of commands, each acknowledged before the next.

Timing: a request waits for its reply for the line time of both (10 bits a byte at
``arm.baud``) plus ``arm.reply_margin_s``, and is tried ``1 + arm.retries`` times on no
reply, a bad checksum, a garbled or truncated reply, or a checksum NAK. Other NAKs (out
of range, unknown command) are the unit refusing, reported at once.

The arm's clock is the units' own (the ms tick of each ``R`` reply), so the settle rule
(``settle.velocity_deg_s`` for ``settle.hold_s``, at most ``settle.timeout_s``) runs on
arm time, also against the time-scaled emulator. Calls block on the line (wall time).

Safe state: ``safe_stop`` ramps every unit it can still reach to the home pressures,
trying every unit even when one fails, and leaves the gripper as it is: an open one is
confirmed open, a closed one is confirmed closed (it may hold an object, which must not
fall from the height of a reach; a person takes it and opens it, docs/real-arm.md);
``close`` then closes the ports and, after a fault, raises ArmError with the cause and
one more line on the safe state: reached, or which units did not confirm it. Every
unit is also told (``W``) to vent to the home pressures by itself after
``arm.watchdog_s`` of silence; a vent does not move the gripper's valves. Connecting
does not switch the gripper either: it stays as the units report it.
"""

from __future__ import annotations

import math
import termios
import time
from typing import Callable, Sequence

import numpy as np
import serial

from softarm_cli.arm.cameras import CameraPair
from softarm_cli.arm.limits import check_pressures, clamp_pressures, pressure_counts, pressure_limits
from softarm_cli.arm.protocol import Frames, GroundTruth, PressureCommand, SettleResult
from softarm_cli.arm.serial import protocol as sp
from softarm_cli.config import Config
from softarm_cli.errors import ArmError, add_line

# what a port that went away raises (pyserial's own, the OS's, and tcflush's)
_PORT_ERRORS = (serial.SerialException, OSError, termios.error)
_REPLY_BYTES = {"I": sp.MAX_FRAME_BYTES, "R": 40}  # longest reply per command; others 16


class _Failure(Exception):
    """One request that did not get a good reply (retryable unless ``final``)."""

    def __init__(self, message: str, final: bool = False) -> None:
        super().__init__(message)
        self.final = final


class _Line:
    """One serial port and the units on it."""

    def __init__(self, url: str, units: list[int], baud: int) -> None:
        self.url = url
        self.units = units
        self.dead: str | None = None  # why the port stopped working
        self.splitter = sp.LineSplitter()
        try:
            self.ser = serial.serial_for_url(url, baudrate=baud, timeout=0.01, write_timeout=2.0,
                                             exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ArmError(f"cannot open serial port {url} ({_why(exc)}); `softarm ports` lists "
                           "the ports (on Linux the user needs the dialout group)") from None

    def close(self) -> None:
        try:
            self.ser.close()
        except Exception:  # noqa: BLE001 - a vanished device may fail to close
            pass


def _why(exc: BaseException) -> str:
    if isinstance(exc, termios.error) and len(exc.args) == 2:
        return str(exc.args[1])  # (errno, text)
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


class SerialArm:
    """A SoftArm on five SDUs. Implements ``softarm_cli.arm.protocol.Arm``.

    ``kinematics(angles_deg) -> (lights_mm, chain_mm)`` places the lights and links for
    the ground truth (``arm/factory.py`` passes the configured geometry's).

    Connecting (blocks ~0.9 s at 9600 baud on one shared line): opens the ports,
    identifies every unit, sets its watchdog, reads its state, opens both cameras, then
    ramps to the home pressures with the gripper open. Extras: ``last_command``, ``wire_requests``
    (requests sent), ``retries_used``, ``units_failed_safe`` (after ``safe_stop``)."""

    n_joints = 5

    def __init__(self, cfg: Config, kinematics: Callable) -> None:
        a = cfg.arm
        # joint angles (deg) -> (lights (2, 3), chain (5, 3)) in mm: the rig's geometry
        self._kinematics = kinematics
        self.cfg = cfg
        self.pressure_max_psi = float(a.pressure_max_psi)
        self._bits = int(a.pressure_bits)
        self._levels = 2 ** self._bits - 1
        self._lsb = self.pressure_max_psi / self._levels
        self._total = np.asarray(a.total_pressure_psi, dtype=float)
        self._home = np.asarray(a.home_pressure_psi, dtype=float)
        self._lo, self._hi = pressure_limits(a)
        self._byte_s = sp.byte_time_s(a.baud)
        self._margin = float(a.reply_margin_s)
        self._tries = 1 + int(a.retries)
        self._slew = float(a.slew_max_psi)
        self._gripper_unit = int(a.gripper_unit)
        self.last_command: PressureCommand | None = None
        self.wire_requests = 0
        self.retries_used = 0
        self.units_failed_safe: dict[int, str] = {}
        self._fault: str | None = None
        self._fault_exc: ArmError | None = None  # the fault raised; close() adds the safe state
        self._closed = False
        self._commanded = False  # a P went out: the watchdog now guards every unit
        self._sent_psi = self._home.copy()
        self._tick0: dict[int, int] = {}
        self._tick_last: dict[int, int] = {}
        self._angles = np.zeros(5)
        self._measured = self._home.copy()
        self._gripper_closed = False
        self._sync: tuple | None = None  # (wall, arm s) of unit 1's first and last read
        self._now = 0.0
        self._heard_wall: dict[int, float] = {}  # when each unit last answered (monotonic s)
        self._cameras: CameraPair | None = None
        ports = [a.port] if isinstance(a.port, str) else list(a.port)
        groups = [[1, 2, 3, 4, 5]] if len(ports) == 1 else [[u] for u in range(1, 6)]
        self._lines: list[_Line] = []
        try:
            for url, units in zip(ports, groups):
                self._lines.append(_Line(url, units, a.baud))
            self._line_of = {u: ln for ln in self._lines for u in ln.units}
            self._connect()
            self._cameras = CameraPair(cfg)
            self._ramp(self._home, tolerate=False)
        except BaseException:
            self._abandon()
            raise

    # -------------------------------------------------------------- the wire
    def _timeout(self, req_bytes: int, command: str) -> float:
        return (req_bytes + _REPLY_BYTES.get(command, 16) + 2) * self._byte_s + self._margin

    def _read_reply(self, ln: _Line, req: sp.Request, deadline: float) -> sp.Reply:
        """The reply to ``req`` on ``ln`` before ``deadline`` (monotonic s); raises _Failure."""
        while True:
            late = time.monotonic() >= deadline
            try:  # the port's read timeout is 10 ms: the deadline is checked that often
                # past the deadline, only what already arrived counts (other lines' replies
                # wait in their buffers while one line is read)
                data = ln.ser.read(ln.ser.in_waiting) if late else \
                    ln.ser.read(max(1, ln.ser.in_waiting))
            except _PORT_ERRORS as exc:
                ln.dead = _why(exc)
                hint = "" if "disconnected" in ln.dead else "; the device vanished?"
                raise _Failure(f"serial port {ln.url} failed ({ln.dead}){hint}",
                               final=True) from None
            for line in ln.splitter.feed(data):
                try:
                    reply = sp.decode_reply(line)
                except sp.ProtocolError as exc:
                    if exc.code == sp.ERR_CHECKSUM:
                        raise _Failure("bad checksum in the reply") from None
                    raise _Failure(f"garbled reply ({exc})") from None
                if reply.unit != req.unit or reply.command != req.command:
                    continue  # a late answer to an earlier try
                if isinstance(reply, sp.Nak):
                    if reply.code == sp.ERR_CHECKSUM:
                        raise _Failure("the unit heard a bad checksum (NAK 01)")
                    raise _Failure(f"the unit refused it: {reply.reason} (NAK {reply.code:02d})",
                                   final=True)
                return reply
            if late:
                pending = ln.splitter.pending
                if pending:
                    raise _Failure(f"truncated reply {pending[:40]!r}")
                raise _Failure("no reply")

    def _exchange(self, reqs: Sequence[sp.Request], tolerate: bool = False
                  ) -> tuple[dict[int, sp.Reply], dict[int, str]]:
        """Send every request and collect its reply (blocks on the line). One request per
        line is in flight at a time; lines work in parallel. Returns (replies, failures)
        by unit; without ``tolerate`` the first failure raises ArmError."""
        replies: dict[int, sp.Reply] = {}
        failures: dict[int, str] = {}
        queue = list(reqs)
        while queue:
            batch, rest, busy = [], [], set()
            for r in queue:
                ln = self._line_of[r.unit]
                if id(ln) in busy or ln.dead is not None:
                    (rest if ln.dead is None else batch).append(r)
                    continue
                busy.add(id(ln))
                batch.append(r)
            queue = rest
            todo = {}
            for r in batch:
                ln = self._line_of[r.unit]
                if ln.dead is not None:
                    failures[r.unit] = f"serial port {ln.url} is gone ({ln.dead})"
                else:
                    todo[r.unit] = (r, sp.encode_request(r), "")
            for attempt in range(self._tries):
                if not todo:
                    break
                if attempt:
                    self.retries_used += len(todo)
                started = {}
                for unit, (r, raw, _) in list(todo.items()):
                    ln = self._line_of[unit]
                    try:
                        ln.ser.reset_input_buffer()
                        ln.splitter = sp.LineSplitter()
                        ln.ser.write(raw)
                        self.wire_requests += 1
                        started[unit] = time.monotonic()
                    except _PORT_ERRORS as exc:
                        ln.dead = _why(exc)
                        failures[unit] = f"serial port {ln.url} failed ({ln.dead})"
                        del todo[unit]
                for unit, t0 in started.items():
                    r, raw, _ = todo[unit]
                    ln = self._line_of[unit]
                    try:
                        replies[unit] = self._read_reply(ln, r, t0 + self._timeout(len(raw),
                                                                                   r.command))
                        self._heard_wall[unit] = time.monotonic()
                        del todo[unit]
                    except _Failure as f:
                        todo[unit] = (r, raw, str(f))
                        if f.final:
                            failures[unit] = str(f)
                            del todo[unit]
            for unit, (r, raw, why) in todo.items():
                budget = self._timeout(len(raw), r.command)
                failures[unit] = (f"{why} (request {r.command}, {self._tries} tries of "
                                  f"{budget:.2f} s)")
            if failures and not tolerate:
                break  # the rest of a shared line's queue waits for the safe state instead
        if not tolerate:  # a safe stop goes on regardless of what the units say
            for reply in replies.values():
                self._note_flags(reply)
        if failures and not tolerate:
            unit = min(failures)
            ln = self._line_of[unit]
            self._fail(f"serial arm: unit {unit} on {ln.url}: {failures[unit]}")
        return replies, failures

    def _fail(self, message: str) -> None:
        """Raise the fault ``message`` as ArmError, kept so that ``close`` can add the
        safe state it reached to it."""
        self._fault = message
        self._fault_exc = ArmError(message)
        raise self._fault_exc

    def _note_flags(self, reply: sp.Reply) -> None:
        if reply.flags & sp.FLAG_VENTED and self._commanded and not isinstance(reply, sp.Nak):
            self._fail(f"serial arm: unit {reply.unit}'s watchdog vented it (the host was "
                       f"silent for more than arm.watchdog_s = {self.cfg.arm.watchdog_s:g} "
                       "s); the arm is no longer where it was commanded")

    # -------------------------------------------------------------- connect
    def _connect(self) -> None:
        units = list(range(1, 6))
        replies, failures = self._exchange([sp.Identify(u) for u in units], tolerate=True)
        if failures:
            u = min(failures)
            self._fault = (f"serial arm: unit {u} did not answer the identity handshake on "
                           f"{self._line_of[u].url} ({failures[u]}); check its power, cable, "
                           f"address and arm.baud = {self.cfg.arm.baud}")
            raise ArmError(self._fault)
        for u in units:
            ident = replies[u]
            if not isinstance(ident, sp.Identity) or ident.model != sp.MODEL \
                    or ident.version != sp.PROTOCOL_VERSION:
                raise ArmError(f"serial arm: unit {u} is not an {sp.MODEL} speaking protocol "
                               f"version {sp.PROTOCOL_VERSION}: {ident}")
            if ident.bits != self._bits:
                raise ArmError(f"serial arm: unit {u} has a {ident.bits}-bit pressure command; "
                               f"arm.pressure_bits = {self._bits} is configured")
        neutral = self._counts(self._home)
        self._exchange([sp.SetWatchdog(u, int(round(self.cfg.arm.watchdog_s * 1000)),
                                       (int(neutral[0][u - 1]), int(neutral[1][u - 1])))
                        for u in units])
        self._read_all()
        # the ramp to home starts where the tubes are
        self._sent_psi = np.clip(self._measured, self._lo, self._hi)

    def _read_all(self, units: Sequence[int] = (1, 2, 3, 4, 5)) -> None:
        """Read the state of ``units`` (blocks ~47 ms a unit at 9600 baud on one line)."""
        replies, _ = self._exchange([sp.ReadState(u) for u in units])
        for u, st in replies.items():
            assert isinstance(st, sp.State)
            last = self._tick_last.get(u)
            tick = st.tick_ms
            if last is not None:  # unwrap the 32-bit ms counter
                tick += (last - last % sp.TICK_MODULUS)
                if tick < last:
                    tick += sp.TICK_MODULUS
            self._tick0.setdefault(u, tick)
            self._tick_last[u] = tick
            if u == 1:  # when the unit read its clock: before the reply crossed the line
                sample = (self._heard_wall[1] - 37 * self._byte_s,
                          (tick - self._tick0[1]) / 1000.0)
                self._sync = (sample if self._sync is None else self._sync[0], sample)
            if u == self._gripper_unit:
                self._gripper_closed = bool(st.flags & sp.FLAG_GRIPPER_CLOSED)
            self._angles[u - 1] = st.angle_deg
            self._measured[u - 1] = sp.counts_to_psi(st.measured_counts[0],
                                                     self.pressure_max_psi, self._bits)

    # -------------------------------------------------------------- commands
    def _check_open(self) -> None:
        if self._closed:
            raise ArmError("the serial arm is closed; connect again")

    def _counts(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """DAC counts of both tubes for tube-1 pressures ``p`` (psi), inside the limits."""
        c1 = pressure_counts(self.cfg.arm, p)
        c2 = np.clip(np.rint((self._total - c1 * self._lsb) / self._lsb), 0,
                     self._levels).astype(int)
        return c1, c2

    def _send_once(self, p: np.ndarray, units: Sequence[int], tolerate: bool) -> dict[int, str]:
        p = clamp_pressures(self.cfg.arm, p)  # the one rule, once more at the wire
        c1, c2 = self._counts(p)
        _, failures = self._exchange([sp.SetPressures(u, (int(c1[u - 1]), int(c2[u - 1])))
                                      for u in units], tolerate=tolerate)
        self._commanded = True
        ok = [u - 1 for u in units if u not in failures]
        self._sent_psi[ok] = c1[ok] * self._lsb
        self.last_command = PressureCommand(
            t_s=self.now(), pressures_psi=tuple(float(x) for x in self._sent_psi),
            counts=tuple(int(round(x / self._lsb)) for x in self._sent_psi))
        return failures

    def _ramp(self, target: np.ndarray, tolerate: bool) -> dict[int, str]:
        """Go to ``target`` (psi) in steps of at most arm.slew_max_psi (blocks on the line)."""
        start = self._sent_psi.copy()
        n = max(1, int(math.ceil(np.abs(target - start).max() / self._slew - 1e-9)))
        units = list(range(1, 6))
        failed: dict[int, str] = {}
        for k in range(1, n + 1):
            failed.update(self._send_once(start + (target - start) * k / n, units, tolerate))
            units = [u for u in units if u not in failed]
        return failed

    def command(self, pressures_psi: Sequence[float]) -> PressureCommand:
        """Set every joint's tube-1 pressure (psi); tube 2 gets ``total - p``. Blocks for
        the line (~160 ms at 9600 baud on one shared line, more for a ramp). Raises
        ArmError for a wrong length, a non-number or a value outside the limits (nothing
        is sent then), or when a unit does not acknowledge."""
        self._check_open()
        self._ramp(check_pressures(self.cfg.arm, pressures_psi, self.n_joints), tolerate=False)
        assert self.last_command is not None
        return self.last_command

    def set_gripper(self, closed: bool) -> None:
        """Switch the gripper valves (unit ``arm.gripper_unit``); blocks ~25 ms."""
        self._check_open()
        self._exchange([sp.SetGripper(self._gripper_unit, bool(closed))])
        self._gripper_closed = bool(closed)

    # -------------------------------------------------------------- sensing
    def now(self) -> float:
        """The arm's clock (s since connecting): unit 1's tick at its last read, carried
        forward at the rate its ticks have run against the wall clock since connecting
        (1 on hardware; the time scale on the emulator). Monotonic. (Each unit's own
        ticks time its own encoder in ``settle``.)"""
        if self._sync is None:
            return 0.0
        (w0, a0), (w1, a1) = self._sync
        rate = (a1 - a0) / (w1 - w0) if w1 - w0 > 0.2 and a1 > a0 else 1.0
        self._now = max(self._now, a1 + (time.monotonic() - w1) * rate)
        return self._now

    def _unit_time(self, u: int) -> float:
        return self._tick_last[u] / 1000.0

    def settle(self) -> SettleResult:
        """Read the encoders until every joint is slower than settle.velocity_deg_s over
        at least settle.hold_s of arm time, or settle.timeout_s runs out (blocks)."""
        self._check_open()
        st = self.cfg.settle
        self._read_all()
        t_start = self.now()
        units = range(1, 6)
        prev = [(self._angles[u - 1], self._unit_time(u)) for u in units]
        still_since: float | None = None
        speed = math.inf
        wall_prev = time.monotonic()
        while True:
            t_prev = self.now()
            self._read_all()
            t = self.now()
            now = [(self._angles[u - 1], self._unit_time(u)) for u in units]
            if any(b[1] <= a[1] for a, b in zip(prev, now)):
                # a unit whose clock stands still is hung (or starved of CPU, for the emulator)
                stuck = time.monotonic() - wall_prev
                if stuck > max(5.0, st.timeout_s):
                    self._fail(f"serial arm: the units' clocks stood still for {stuck:.0f} s "
                               "of wall time")
                continue
            wall_prev = time.monotonic()
            # each joint's speed on its own unit's clock, deg/s of arm time
            speed = max(abs(b[0] - a[0]) / (b[1] - a[1]) for a, b in zip(prev, now))
            prev = now
            if speed < st.velocity_deg_s:
                still_since = t_prev if still_since is None else still_since
                if t - still_since >= st.hold_s:
                    return SettleResult(True, t - t_start, speed)
            else:
                still_since = None
            if t - t_start >= st.timeout_s:
                return SettleResult(False, t - t_start, speed)

    def capture(self) -> Frames:
        """A fresh frame from each camera (one taken after this call; blocks ~0.1-0.2 s)."""
        self._check_open()
        assert self._cameras is not None
        try:
            images = self._cameras.grab()
        except ArmError as exc:
            self._fault, self._fault_exc = str(exc), exc  # close() adds the safe state to it
            raise
        return Frames(t_s=self.now(), images=images)

    def rest(self, duration_s: float) -> None:
        """Hold the pressures for ``duration_s`` of arm time, reading the units meanwhile
        (which also keeps their watchdogs fed). Blocks."""
        self._check_open()
        if not math.isfinite(duration_s) or duration_s < 0:
            raise ArmError(f"rest duration must be a finite number of seconds >= 0, "
                           f"got {duration_s!r}")
        end = self.now() + duration_s
        feed = self.cfg.arm.watchdog_s / 4  # every unit hears the host at least this often
        while self.now() < end:
            stale = [u for u in range(1, 6)
                     if time.monotonic() - self._heard_wall.get(u, 0.0) > feed]
            if stale:
                self._read_all(stale)
                continue
            (w0, a0), (w1, a1) = self._sync
            rate = (a1 - a0) / (w1 - w0) if w1 - w0 > 0.2 and a1 > a0 else 1.0
            oldest = min(self._heard_wall.values())
            time.sleep(max(0.0, min((end - self.now()) / rate,
                                    feed - (time.monotonic() - oldest))))
        self._read_all((1,))  # the clock from the unit again

    def ground_truth(self) -> GroundTruth:
        """What the real arm reports: encoder angles and measured tube pressures from the
        last read, and (forward kinematics of those angles through the configured links)
        the lights, gripper and chain in mm. Marked ``source = "encoders"``; no
        temperatures and no projected pixels."""
        self._check_open()
        lights, chain = self._kinematics(self._angles)
        return GroundTruth(
            t_s=self.now(), joint_angles_deg=tuple(float(x) for x in self._angles),
            tube_temperature_c=(), lights_mm=tuple(tuple(map(float, p)) for p in lights),
            lights_px=(), gripper_mm=tuple(float(v) for v in lights.mean(axis=0)),
            joint_positions_mm=tuple(tuple(map(float, p)) for p in chain),
            source="encoders", measured_pressures_psi=tuple(float(x) for x in self._measured))

    # -------------------------------------------------------------- safety
    def safe_stop(self) -> None:
        """Ramp every reachable unit to the home pressures and confirm the gripper as it is
        (open stays open, closed stays closed: it may hold an object), trying every unit
        even if one fails (``units_failed_safe`` says which and why). Never raises."""
        if self._closed or not getattr(self, "_lines", None):
            return
        failed: dict[int, str] = {}
        try:
            failed.update(self._ramp(self._home.copy(), tolerate=True))
            if self._gripper_unit not in failed:
                _, f = self._exchange([sp.SetGripper(self._gripper_unit, self._gripper_closed)],
                                      tolerate=True)
                failed.update(f)
        except Exception as exc:  # noqa: BLE001 - a safe stop must not fail the caller
            for u in range(1, 6):
                failed.setdefault(u, _why(exc))
        self.units_failed_safe = failed

    def _abandon(self) -> None:
        """Connect failed part-way: safe state where anything was commanded, close ports."""
        if self._commanded:
            self.safe_stop()
        if self._cameras is not None:
            self._cameras.close()
        for ln in self._lines:
            ln.close()
        self._closed = True

    def safe_state_line(self) -> str:
        """One line on the safe state after ``safe_stop``: reached (every unit confirmed
        the home pressures, gripper open), or which units confirmed it and which did not
        and why (a unit whose port is gone is said once, not with the port's error again)."""
        failed = self.units_failed_safe
        grip = ("gripper kept closed (it may hold an object: support it, then open the "
                "gripper)" if self._gripper_closed else "gripper open")
        if not failed:
            return f"safe state: reached: all five units confirmed the home pressures, {grip}"
        ok = [u for u in range(1, 6) if u not in failed]
        why: dict[str, list[int]] = {}
        for u, text in sorted(failed.items()):
            ln = getattr(self, "_line_of", {}).get(u)
            why.setdefault("serial port gone" if ln is not None and ln.dead else text,
                           []).append(u)
        causes = "; ".join(f"{_units(us)}: {text}" for text, us in why.items())
        if ok:
            gripper = "" if self._gripper_unit in failed else f", {grip}"
            head = f"{_units(ok)} confirmed the home pressures{gripper}; NOT confirmed by "
        else:
            head = "NOT confirmed by any unit: "
        return (f"safe state: {head}{causes}; a unit that hears nothing vents to its home "
                f"pressures by itself after arm.watchdog_s = {self.cfg.arm.watchdog_s:g} s")

    def close(self) -> None:
        """Safe-stop, close the cameras and ports. Idempotent. After a fault of this arm
        (a unit or a camera) :meth:`safe_state_line` is added under the fault's ArmError
        (``errors.add_line``: it is usually on its way out, and the CLI prints it). When
        a unit did not confirm the safe state, raises ArmError (once, after closing
        everything): the fault's message, or that the safe state was not confirmed, with
        that line under it."""
        if self._closed:
            return
        self.safe_stop()
        self._abandon()
        if not (self._fault or self.units_failed_safe):
            return
        line = self.safe_state_line()
        if self._fault_exc is not None:
            add_line(self._fault_exc, line)
        if self.units_failed_safe:
            exc = ArmError(self._fault or "serial arm: the safe state was not confirmed")
            add_line(exc, line)
            raise exc

    def __enter__(self) -> "SerialArm":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _units(units: Sequence[int]) -> str:
    return f"unit {units[0]}" if len(units) == 1 else f"units {', '.join(map(str, units))}"


def list_ports() -> list[dict]:
    """The serial ports pyserial finds: device, description, hardware id."""
    from serial.tools import list_ports as lp

    return [{"device": p.device, "description": p.description, "hwid": p.hwid}
            for p in sorted(lp.comports(), key=lambda p: p.device)]

"""``softarm emulate``: the simulated SoftArm behind pseudo-terminals that speak the SDU
protocol, and its two cameras as MJPEG streams over HTTP on 127.0.0.1.

Threads (all daemons, all stopped by ``Emulator.stop``):

- the plant: owns the simulated arm (a ``SimArm`` that ``arm/factory.py`` builds, so
  this backend imports no other) (MuJoCo and its renderer live in one thread). It
  advances simulated time at ``emulator.time_scale`` simulated seconds per wall second,
  applies the tube commands the units received, vents a unit whose watchdog ran out,
  and renders both cameras ``emulator.fps`` times per wall second;
- one per line (``emulator.lines``: one shared line for units 1-5, or one each): reads
  requests from the pty master and answers for its units. The line is paced in wall
  time at ``arm.baud``: a request counts as received only once its bytes could have
  arrived (10 bits a byte), and a reply leaves one byte time per byte;
- the HTTP server: ``/camera1.mjpg`` and ``/camera2.mjpg`` (multipart/x-mixed-replace,
  boundary ``FRAME``), ``/camera1.jpg`` and ``/camera2.jpg`` for one frame, and, with a
  workcell hosted (``emulator.workcell``), its control channel under ``/workcell``
  (``channel.py``, docs/workcell-channel.md).

The workcell (a ``SimWorkcell`` that ``arm/factory.py`` builds around the plant) lives
in the plant thread too: the HTTP handler queues a command and waits for its result
(WORKCELL_TIMEOUT_S at most); the plant runs it between two advances, then publishes
fresh frames before it answers, so a frame fetched after the reply shows the new scene.
Simulated time stands still while a command runs, except the physics a command runs
itself (a knocked cylinder coming to rest).

The unit clock in every ``R`` reply is simulated time (ms), so the host's settle rule
runs on the arm's own time. The watchdog counts wall time: it guards against a silent
host, and a host's silence is wall time.

Faults for tests (``inject``): garbage instead of replies, truncated replies, NAK storms,
bad checksums, a silent unit, or the whole device vanishing.
"""

from __future__ import annotations

import collections
import errno
import json
import os
import pty
import queue
import random
import select
import socket
import threading
import time
import tty
from dataclasses import dataclass
from typing import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np

from softarm_cli import __version__
from softarm_cli.arm.limits import clamp_pressures, pressure_limits
from softarm_cli.arm.protocol import MISHAPS
from softarm_cli.arm.serial import channel as ch
from softarm_cli.arm.serial import protocol as sp
from softarm_cli.config import Config
from softarm_cli.errors import ArmError, ConfigError

FAULT_KINDS = ("garbage", "truncate", "nak", "badsum", "silent", "vanish")
WORKCELL_TIMEOUT_S = 60.0  # wall time a channel request waits for the plant's result
NO_WORKCELL = ("this emulator hosts no workcell; start it with `softarm emulate --workcell` "
               "(emulator.workcell = true)")


@dataclass
class Fault:
    """A misbehaviour of the emulated line. ``unit`` None: any unit. It starts after
    ``after`` more requests have been heard on the line and affects ``count`` replies
    (None: all from then on). ``vanish`` closes the device instead of replying."""

    kind: str
    unit: int | None = None
    after: int = 0
    count: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault {self.kind!r}: allowed {', '.join(FAULT_KINDS)}")


class _Unit:
    """One servo-drive unit's state (guarded by the emulator's lock)."""

    def __init__(self, number: int, home_counts: tuple[int, int], watchdog_ms: int) -> None:
        self.number = number
        self.counts = home_counts
        self.neutral = home_counts
        self.watchdog_ms = watchdog_ms
        self.armed = False  # a P command since the last vent: the watchdog guards it
        self.vented = False
        self.vent_count = 0
        self.heard_wall = time.monotonic()
        self.requests = 0


class _FrameHub:
    """Latest JPEG of each camera; HTTP handlers wait for the next one."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.jpeg: list[bytes | None] = [None, None]
        self.seq = 0

    def publish(self, jpegs: list[bytes]) -> None:
        with self._cond:
            self.jpeg = list(jpegs)
            self.seq += 1
            self._cond.notify_all()

    def wait_after(self, seq: int, timeout_s: float) -> tuple[int, list[bytes | None]]:
        with self._cond:
            self._cond.wait_for(lambda: self.seq > seq, timeout=timeout_s)
            return self.seq, list(self.jpeg)


class _Job:
    """A workcell command waiting for the plant thread, and its outcome."""

    def __init__(self, command: ch.Command) -> None:
        self.command = command
        self.done = threading.Event()
        self.cancelled = False  # the requester gave up: not to be run any more
        self.reply: dict | None = None
        self.error: ch.ChannelError | None = None


class Emulator:
    """The simulated arm on pseudo-terminals plus MJPEG cameras. ``start()`` returns once
    the arm is built and the first frames are served (blocks ~1-2 s).

    ``make_workcell(arm)``: builds the workcell around the plant (in the plant thread);
    None hosts none (the channel then answers 404)."""

    def __init__(self, cfg: Config, make_plant: Callable[[], object],
                 make_workcell: Callable[[object], object] | None = None) -> None:
        self.cfg = cfg
        # builds the simulated arm, in the plant thread (its GL context lives there)
        self._make_plant = make_plant
        self._make_workcell = make_workcell
        self._jobs: queue.Queue[_Job] = queue.Queue()
        self.seed = cfg.run.seed
        ec = cfg.emulator
        self.time_scale = float(ec.time_scale)
        self.byte_s = sp.byte_time_s(cfg.arm.baud)
        self.bits = int(cfg.arm.pressure_bits)
        self.levels = 2 ** self.bits - 1
        self.pmax = float(cfg.arm.pressure_max_psi)
        self._lo, self._hi = pressure_limits(cfg.arm)
        self._total = np.asarray(cfg.arm.total_pressure_psi, dtype=float)
        home = np.asarray(cfg.arm.home_pressure_psi, dtype=float)
        wd_ms = int(round(cfg.arm.watchdog_s * 1000))
        self.units = {j + 1: _Unit(j + 1, self._pair_counts(home[j], j), wd_ms) for j in range(5)}
        self._cmd_psi = home.copy()
        self._gripper_closed = False
        self._dirty = True
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._plant_error: BaseException | None = None
        self._state = (np.zeros(5), home.copy(), 0.0)  # angles deg, valve psi, sim time s
        self._faults: list[Fault] = []
        # every line the units received, as it arrived (what a line analyser would show)
        self.wire_log: collections.deque[bytes] = collections.deque(maxlen=100_000)
        self._rng = random.Random(self.seed)
        self.hub = _FrameHub()
        groups = [[1, 2, 3, 4, 5]] if ec.lines == 1 else [[u] for u in range(1, 6)]
        self._lines: list[dict] = []
        for g in groups:
            master, slave = pty.openpty()
            tty.setraw(slave)  # no echo, no line discipline: bytes pass as sent
            self._lines.append({"units": g, "master": master, "slave": slave,
                                "path": os.ttyname(slave), "rx_free": 0.0, "closed": False,
                                "heard": 0})
        self._threads: list[threading.Thread] = []
        self._http: ThreadingHTTPServer | None = None

    # ------------------------------------------------------------------ public
    @property
    def ports(self) -> list[str]:
        """The pseudo-terminal device path of each line."""
        return [ln["path"] for ln in self._lines]

    @property
    def port_option(self) -> str:
        """What ``--port`` takes: the one path, or the five joined by commas."""
        return ",".join(self.ports)

    @property
    def camera_urls(self) -> tuple[str, str]:
        assert self._http is not None, "start() first"
        port = self._http.server_address[1]
        return (f"http://127.0.0.1:{port}/camera1.mjpg", f"http://127.0.0.1:{port}/camera2.mjpg")

    @property
    def hosts_workcell(self) -> bool:
        return self._make_workcell is not None

    @property
    def gripper_closed(self) -> bool:
        """Whether the gripper's valves are in the closed position now."""
        with self._lock:
            return self._gripper_closed

    @property
    def workcell_url(self) -> str | None:
        """Base URL of the workcell control channel (``http://127.0.0.1:PORT/workcell``),
        None when no workcell is hosted."""
        assert self._http is not None, "start() first"
        if not self.hosts_workcell:
            return None
        return f"http://127.0.0.1:{self._http.server_address[1]}{ch.PREFIX}"

    def workcell(self, command: ch.Command, timeout_s: float = WORKCELL_TIMEOUT_S) -> dict:
        """Carry out a channel command in the plant thread and return its JSON reply
        (blocks until done, ``timeout_s`` of wall time at most). ChannelError: no
        workcell (404), the scene refuses (409), the plant stopped (503), too slow (504)."""
        if not self.hosts_workcell:
            raise ch.ChannelError(404, NO_WORKCELL)
        if command.name == "help":
            return ch.help_json()
        job = _Job(command)
        self._jobs.put(job)
        deadline = time.monotonic() + timeout_s
        while not job.done.wait(0.1):
            if self._plant_error is not None or self._stop.is_set():
                job.cancelled = True
                why = f" ({self._plant_error})" if self._plant_error is not None else ""
                raise ch.ChannelError(503, f"{command.label}: the emulated arm stopped{why}")
            if time.monotonic() > deadline:
                job.cancelled = True
                raise ch.ChannelError(504, f"{command.label}: the emulated arm did not carry it "
                                      f"out within {timeout_s:g} s")
        if job.error is not None:
            raise job.error
        assert job.reply is not None
        return job.reply

    def start(self, timeout_s: float = 60.0) -> "Emulator":
        """Build the plant, then serve the cameras and the lines (blocks until the plant
        is ready). ConfigError with one line when emulator.http_port is taken."""
        port = self.cfg.emulator.http_port
        if port:
            # before the plant is built (seconds): a taken port is known at once
            with socket.socket() as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server
                try:
                    probe.bind(("127.0.0.1", port))
                except OSError as exc:
                    raise ConfigError(self._port_line(port, exc)) from None
        plant = threading.Thread(target=self._plant, name="emulator-plant", daemon=True)
        plant.start()
        self._threads.append(plant)
        if not self._ready.wait(timeout_s):
            self.stop()
            raise RuntimeError("the emulated arm did not start")
        if self._plant_error is not None:
            self.stop()
            raise self._plant_error
        try:
            self._http = ThreadingHTTPServer(("127.0.0.1", port), _handler(self))
        except OSError as exc:  # taken since the probe
            self.stop()
            raise ConfigError(self._port_line(port, exc)) from None
        self._http.daemon_threads = True
        t = threading.Thread(target=self._http.serve_forever, kwargs={"poll_interval": 0.1},
                             name="emulator-http", daemon=True)
        t.start()
        self._threads.append(t)
        for ln in self._lines:
            t = threading.Thread(target=self._serve_line, args=(ln,), name="emulator-line",
                                 daemon=True)
            t.start()
            self._threads.append(t)
        return self

    @staticmethod
    def _port_line(port: int, exc: OSError) -> str:
        why = "in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
        return (f"emulator.http_port = {port}: cannot serve the cameras on 127.0.0.1:{port} "
                f"({why}); choose a free port, or 0 for any free one")

    def stop(self) -> None:
        """Stop every thread and close the devices (idempotent; blocks < 1 s)."""
        self._stop.set()
        if self._http is not None:
            self._http.shutdown()
            self._http.server_close()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        for ln in self._lines:
            self._close_line(ln)

    def inject(self, fault: Fault) -> None:
        """Start misbehaving (see ``Fault``)."""
        with self._lock:
            self._faults.append(fault)

    def clear_faults(self) -> None:
        with self._lock:
            self._faults.clear()

    def vanish(self) -> None:
        """The device disappears (USB adapter pulled): every line is closed."""
        for ln in self._lines:
            self._close_line(ln)

    def tube_pressures_psi(self) -> np.ndarray:
        """Measured tube-1 pressure of each joint now (psi)."""
        with self._lock:
            return self._state[1].copy()

    def commanded_psi(self) -> np.ndarray:
        """The tube-1 pressure each unit is holding (psi): the last P, or neutral after a vent."""
        with self._lock:
            return self._cmd_psi.copy()

    def vented(self) -> dict[int, int]:
        """How often each unit's watchdog vented."""
        with self._lock:
            return {n: u.vent_count for n, u in self.units.items()}

    def sim_time_s(self) -> float:
        with self._lock:
            return self._state[2]

    # ------------------------------------------------------------------ plant
    def _pair_counts(self, p1_psi: float, j: int) -> tuple[int, int]:
        c1 = sp.psi_to_counts(p1_psi, self.pmax, self.bits)
        c2 = sp.psi_to_counts(self._total[j] - p1_psi, self.pmax, self.bits)
        return c1, c2

    def _plant(self) -> None:
        cell = None
        try:
            arm = self._make_plant()
            if self._make_workcell is not None:
                cell = self._make_workcell(arm)
            self._publish_frames(arm)
            self._snapshot(arm)
        except BaseException as exc:  # noqa: BLE001 - reported by start()
            self._plant_error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            self._run_plant(arm, cell)
        except Exception as exc:  # noqa: BLE001 - the lines go silent; run_emulator reports it
            self._plant_error = exc
            self.vanish()
        finally:
            if cell is not None:
                cell.close()
            arm.close()

    def _run_jobs(self, arm, cell) -> bool:
        """Carry out the queued workcell commands (in the plant thread); after any that
        changes the scene, take a snapshot and publish frames before answering. Returns
        whether any ran."""
        ran = False
        while True:
            try:
                job = self._jobs.get_nowait()
            except queue.Empty:
                break
            if job.cancelled:
                continue
            ran = True
            try:
                job.reply = self._execute(cell, job.command)
            except ArmError as exc:
                # a centre or tilt place_at refuses is a bad argument; the rest is the
                # scene refusing (nothing to knock over, no placement rule)
                bad_arg = "centre_mm" in job.command.args
                job.error = ch.ChannelError(400 if bad_arg else 409,
                                            f"{job.command.label}: {exc}")
            except Exception as exc:  # noqa: BLE001 - told to the requester, plant goes on
                job.error = ch.ChannelError(500, f"{job.command.label}: "
                                            f"{type(exc).__name__}: {exc}")
            if job.command.name != "state":
                self._snapshot(arm)
                self._publish_frames(arm)
            job.done.set()
        return ran

    @staticmethod
    def _execute(cell, cmd: ch.Command) -> dict:
        """One channel command on the workcell (plant thread; blocks for its physics)."""
        if cmd.name == "place":
            if "seed" in cmd.args:
                placed = cell.place(cmd.args["seed"], cmd.args["reachable"])
            else:
                placed = cell.place_at(cmd.args["centre_mm"], cmd.args["tilt_deg"])
            return ch.placement_json(placed)
        if cmd.name == "remove":
            cell.remove()
        elif cmd.name in MISHAPS:
            cell.disturb(cmd.name)
        elif cmd.name != "state":
            raise AssertionError(cmd)
        return ch.state_json(cell.cylinder_pose(), cell.pads_touching())

    def _run_plant(self, arm, cell=None) -> None:
        """The plant loop (blocks until stop): commands in, time on, frames out."""
        period = self.cfg.plant.control_period_s
        wall0, sim0 = time.monotonic(), arm.now()
        frame_dt = 1.0 / self.cfg.emulator.fps
        next_frame = wall0 + frame_dt
        while not self._stop.is_set():
            if cell is not None and self._run_jobs(arm, cell):
                # the arm's time stood still while the command ran (an operator's action
                # is instantaneous for the plant): no catching up on that wall time
                wall0, sim0 = time.monotonic(), arm.now()
                next_frame = wall0 + frame_dt
            now = time.monotonic()
            self._watchdogs(now)
            with self._lock:
                cmd = self._cmd_psi.copy() if self._dirty else None
                grip = self._gripper_closed
                self._dirty = False
            if cmd is not None:
                arm.command(cmd)
                arm.set_gripper(grip)
            lag = sim0 + (now - wall0) * self.time_scale - arm.now()
            if lag >= period:
                # at most 0.1 s of arm time between looks at the lines' commands
                arm.advance(min(lag, 0.1))
                self._snapshot(arm)
            else:
                time.sleep(max(0.0005, (period - lag) / self.time_scale))
            if now >= next_frame:
                self._publish_frames(arm)
                next_frame = max(next_frame + frame_dt, now)

    def _snapshot(self, arm) -> None:
        state = (arm.joint_angles_deg(), arm.tubes.valve_psi, arm.now())
        with self._lock:
            self._state = state

    def _publish_frames(self, arm) -> None:
        frames = arm.capture()
        q = [cv2.IMWRITE_JPEG_QUALITY, int(self.cfg.emulator.jpeg_quality)]
        self.hub.publish([cv2.imencode(".jpg", img, q)[1].tobytes() for img in frames.images])

    def _watchdogs(self, now: float) -> None:
        with self._lock:
            for u in self.units.values():
                if u.armed and (now - u.heard_wall) * 1000.0 > u.watchdog_ms:
                    u.armed = False
                    u.vented = True
                    u.vent_count += 1
                    u.counts = u.neutral
                    p = self._cmd_psi.copy()
                    p[u.number - 1] = sp.counts_to_psi(u.neutral[0], self.pmax, self.bits)
                    self._cmd_psi = clamp_pressures(self.cfg.arm, p)
                    self._dirty = True

    # ------------------------------------------------------------------ lines
    def _close_line(self, ln: dict) -> None:
        if ln["closed"]:
            return
        ln["closed"] = True
        for k in ("master", "slave"):
            try:
                os.close(ln[k])
            except OSError:
                pass

    def _serve_line(self, ln: dict) -> None:
        splitter = sp.LineSplitter()
        while not self._stop.is_set() and not ln["closed"]:
            try:
                ready, _, _ = select.select([ln["master"]], [], [], 0.05)
                if not ready:
                    continue
                data = os.read(ln["master"], 4096)
            except OSError:
                if ln["closed"]:
                    return
                time.sleep(0.01)  # no host has the device open
                continue
            t_rx = time.monotonic()
            for line in splitter.feed(data):
                # the request is in only once its bytes could have crossed the line
                done = max(t_rx, ln["rx_free"]) + len(line) * self.byte_s
                ln["rx_free"] = done
                _sleep_until(done)
                try:
                    self._answer(ln, line)
                except OSError:
                    return  # the device was closed under us

    def _answer(self, ln: dict, line: bytes) -> None:
        self.wire_log.append(line)
        try:
            req = sp.decode_request(line, max_count=self.levels)
        except sp.ProtocolError as exc:
            if exc.unit in ln["units"]:
                self._reply(ln, exc.unit, sp.Nak(exc.unit, exc.command,
                                                  self._flags(exc.unit), exc.code))
            return  # an unreadable address: not ours to answer
        if req.unit not in ln["units"]:
            return
        with self._lock:
            ln["heard"] += 1
            fault = self._active_fault(ln, req.unit)
        if fault is not None and fault.kind in ("silent", "vanish", "nak"):
            # the unit is dead, gone, or claims the request arrived garbled: it does nothing
            if fault.kind == "vanish":
                self._close_line(ln)
            elif fault.kind == "nak":
                self._reply(ln, req.unit, sp.Nak(req.unit, req.command, self._flags(req.unit),
                                                 sp.ERR_CHECKSUM))
            return
        self._reply(ln, req.unit, self._serve(req), fault)

    def _flags(self, unit: int) -> int:
        u = self.units[unit]
        f = sp.FLAG_VENTED if u.vented else 0
        if unit == self.cfg.arm.gripper_unit and self._gripper_closed:
            f |= sp.FLAG_GRIPPER_CLOSED
        return f

    def _serve(self, req: sp.Request) -> sp.Reply:
        with self._lock:
            u = self.units[req.unit]
            u.heard_wall = time.monotonic()
            u.requests += 1
            j = req.unit - 1
            if isinstance(req, sp.Identify):
                return sp.Identity(req.unit, self._flags(req.unit), sp.MODEL,
                                   sp.PROTOCOL_VERSION, self.bits, f"emulator-{__version__}")
            if isinstance(req, sp.ReadState):
                angles, valve, t = self._state
                m = self._pair_counts(float(valve[j]), j)
                return sp.State(req.unit, self._flags(req.unit), m,
                                int(round(angles[j] * sp.ENCODER_COUNTS_PER_DEG)),
                                int(round(t * 1000.0)) % sp.TICK_MODULUS)
            if isinstance(req, sp.SetWatchdog):
                if not self._pair_ok(req.neutral_counts, j):
                    return sp.Nak(req.unit, "W", self._flags(req.unit), sp.ERR_OUT_OF_RANGE)
                u.watchdog_ms, u.neutral = req.timeout_ms, req.neutral_counts
                return sp.Ack(req.unit, "W", self._flags(req.unit))
            if isinstance(req, sp.SetPressures):
                flags = self._flags(req.unit)  # a vent is reported on this reply too
                if not self._pair_ok(req.counts, j):
                    return sp.Nak(req.unit, "P", flags, sp.ERR_OUT_OF_RANGE)
                u.counts, u.armed, u.vented = req.counts, True, False
                p = self._cmd_psi.copy()
                p[j] = sp.counts_to_psi(req.counts[0], self.pmax, self.bits)
                self._cmd_psi = clamp_pressures(self.cfg.arm, p)
                self._dirty = True
                return sp.Ack(req.unit, "P", flags)
            if isinstance(req, sp.SetGripper):
                if req.unit != self.cfg.arm.gripper_unit:
                    return sp.Nak(req.unit, "G", self._flags(req.unit), sp.ERR_UNSUPPORTED)
                self._gripper_closed = req.closed
                self._dirty = True
                return sp.Ack(req.unit, "G", self._flags(req.unit))
        raise AssertionError(req)

    def _pair_ok(self, counts: tuple[int, int], j: int) -> bool:
        """Both tubes within the unit's range, and summing to the joint's total (the
        emulated plant holds each joint's stiffness fixed), to one count each."""
        p1, p2 = (sp.counts_to_psi(c, self.pmax, self.bits) for c in counts)
        lsb = self.pmax / self.levels
        return (self._lo[j] - lsb <= p1 <= self._hi[j] + lsb and 0 <= p2 <= self.pmax
                and abs(p1 + p2 - self._total[j]) <= 2 * lsb)

    def _reply(self, ln: dict, unit: int, reply: sp.Reply, fault: Fault | None = None) -> None:
        """Send ``reply``, damaged on the way by ``fault`` (garbage, truncate, badsum)."""
        data = encode = sp.encode_reply(reply)
        if fault is not None:
            if fault.kind == "garbage":
                data = bytes(self._rng.choice(b"$*,0123456789ABCDEFNAR\r\n\x00\xff")
                             for _ in range(len(encode)))
            elif fault.kind == "truncate":
                data = encode[:len(encode) // 2]
            elif fault.kind == "badsum":
                bad = (int(encode[-4:-2], 16) ^ 0x5A)
                data = encode[:-4] + f"{bad:02X}".encode() + b"\r\n"
        self._write_paced(ln, data)

    def _active_fault(self, ln: dict, unit: int) -> Fault | None:
        for f in self._faults:
            if f.unit is not None and f.unit != unit:
                continue
            if f.after > 0:
                f.after -= 1
                continue
            if f.count is not None:
                if f.count <= 0:
                    continue
                f.count -= 1
            return f
        return None

    def _write_paced(self, ln: dict, data: bytes) -> None:
        """Write ``data`` one byte time per byte (blocks for its line time)."""
        t0 = time.monotonic() + self.byte_s  # the unit's turnaround: one byte time
        sent = 0
        while sent < len(data):
            due = min(len(data), int((time.monotonic() - t0) / self.byte_s) + 1)
            if due > sent:
                os.write(ln["master"], data[sent:due])
                sent = due
            else:
                _sleep_until(t0 + sent * self.byte_s)


def _sleep_until(t: float) -> None:
    dt = t - time.monotonic()
    if dt > 0:
        time.sleep(dt)


def _handler(emu: Emulator):
    class Handler(BaseHTTPRequestHandler):
        """MJPEG streams and single frames of the two emulated cameras; the workcell's
        control channel under /workcell."""

        def log_message(self, *args) -> None:  # quiet: the emulator prints only its paths
            pass

        def do_POST(self) -> None:  # noqa: N802 - http.server's name
            n = int(self.headers.get("Content-Length") or 0)
            if n > 0:
                self.rfile.read(min(n, 1 << 16))  # a body means nothing here: read, ignore
            if not ch.is_channel_path(self.path):
                self._json(404, ch.error_json(f"no POST {self.path} here; the workcell "
                                              f"channel is under {ch.PREFIX}/"))
                return
            self._workcell("POST")

        def _workcell(self, method: str) -> None:
            allow = None
            try:
                if not emu.hosts_workcell:  # before parsing: the most useful message
                    raise ch.ChannelError(404, NO_WORKCELL)
                reply, status = emu.workcell(ch.parse_request(method, self.path)), 200
            except ch.ChannelError as exc:
                reply, status, allow = ch.error_json(exc.message), exc.status, exc.allow
            self._json(status, reply, allow)

        def _json(self, status: int, obj: dict, allow: str | None = None) -> None:
            body = (json.dumps(obj) + "\n").encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            if allow:
                self.send_header("Allow", allow)
            self.end_headers()
            try:
                self.wfile.write(body)
            except (BrokenPipeError, ConnectionResetError):
                pass  # the requester gave up

        def do_GET(self) -> None:  # noqa: N802 - http.server's name
            if ch.is_channel_path(self.path):
                self._workcell("GET")
                return
            routes = {"/camera1.mjpg": (0, True), "/camera2.mjpg": (1, True),
                      "/camera1.jpg": (0, False), "/camera2.jpg": (1, False)}
            if self.path not in routes:
                self.send_error(404, "try /camera1.mjpg or /camera2.mjpg")
                return
            cam, stream = routes[self.path]
            seq, jpegs = emu.hub.wait_after(0, 5.0)
            if not stream:
                self._one(jpegs[cam])
                return
            self.send_response(200)
            self.send_header("Cache-Control", "no-cache, private")
            self.send_header("Pragma", "no-cache")
            self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=FRAME")
            self.end_headers()
            try:
                while not emu._stop.is_set():
                    jpeg = jpegs[cam]
                    if jpeg is not None:
                        self.wfile.write(b"--FRAME\r\nContent-Type: image/jpeg\r\n"
                                         + f"Content-Length: {len(jpeg)}\r\n\r\n".encode()
                                         + jpeg + b"\r\n")
                        self.wfile.flush()
                    seq, jpegs = emu.hub.wait_after(seq, 1.0)
            except (BrokenPipeError, ConnectionResetError):
                pass

        def _one(self, jpeg: bytes | None) -> None:
            if jpeg is None:
                self.send_error(503, "no frame yet")
                return
            self.send_response(200)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(jpeg)))
            self.end_headers()
            self.wfile.write(jpeg)

    return Handler


def run_emulator(emu: Emulator, say=print) -> None:
    """Start ``emu`` and serve until interrupted (blocks): print the device path(s), both
    camera URLs and, with a workcell, the control channel's base URL, one per line.
    Ctrl-C or SIGTERM stop it."""
    import signal

    emu.start()
    stopped = threading.Event()

    def handler(signum, frame):  # noqa: ARG001
        stopped.set()

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        say(emu.port_option)
        for url in emu.camera_urls:
            say(url)
        if emu.workcell_url is not None:
            say(emu.workcell_url)
        while not stopped.wait(0.2):
            if emu._plant_error is not None:
                raise ArmError(f"the emulated arm stopped ({emu._plant_error}); its lines are "
                               "closed")
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        emu.stop()


__all__ = ["Emulator", "Fault", "FAULT_KINDS", "run_emulator"]

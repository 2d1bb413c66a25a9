"""The servo-drive-unit (SDU) line protocol: pure encode/decode, bytes in, typed messages out.

No I/O and no clock: ``SerialArm`` (arm.py) and the emulator (emulator.py) do the
talking; this module only turns messages into bytes and bytes back into messages.
docs/serial-protocol.md is the human description (grammar, examples, error codes,
timing budget); this module is the executable one.

A frame is one ASCII line, NMEA-style, so a person can follow it on a terminal:

    $<unit><command>[,<field>...]*<checksum>\\r\\n     request (host -> unit)
    $<unit>A<command>,<flags>[,<field>...]*<ck>\\r\\n   ACK (unit -> host)
    $<unit>N<command>,<flags>,<code>*<ck>\\r\\n         NAK (unit -> host)

``unit`` is one digit 1..9 (joint number), ``command`` one upper-case letter,
``checksum`` two upper-case hex digits: the XOR of every byte between ``$`` and
``*``. ``flags`` are two hex digits (``FLAG_*``). Pressures travel as integer counts
of the drive's 11-bit DAC (0 .. 2**bits - 1 over 0 .. pressure_max psi); the encoder
as signed centidegrees; the unit's clock as milliseconds mod 2**32 (8 hex digits).
"""

from __future__ import annotations

from dataclasses import dataclass

PROTOCOL_VERSION = 1
MODEL = "SDU"
ENCODER_COUNTS_PER_DEG = 100  # centidegrees: 0.01 deg resolution
TICK_MODULUS = 2 ** 32  # the unit clock (ms) wraps here
MAX_FRAME_BYTES = 64  # no valid frame is longer; a longer run without CR LF is garbage
BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit

# flag bits of every reply
FLAG_VENTED = 0x01  # the watchdog vented this unit since its last P command
FLAG_GRIPPER_CLOSED = 0x02  # the gripper valves are in the closed position (unit 5)

# NAK codes
ERR_CHECKSUM = 1
ERR_UNKNOWN_COMMAND = 2
ERR_BAD_ARGUMENT = 3
ERR_OUT_OF_RANGE = 4
ERR_UNSUPPORTED = 5
ERROR_NAMES = {
    ERR_CHECKSUM: "bad checksum",
    ERR_UNKNOWN_COMMAND: "unknown command",
    ERR_BAD_ARGUMENT: "malformed argument",
    ERR_OUT_OF_RANGE: "value out of range",
    ERR_UNSUPPORTED: "not supported by this unit",
}

WATCHDOG_MIN_MS = 50
WATCHDOG_MAX_MS = 60_000


class ProtocolError(ValueError):
    """A line that is not a valid frame. ``code`` is the NAK code a unit would answer with
    (``ERR_CHECKSUM`` or ``ERR_BAD_ARGUMENT``...), ``unit`` the address if it was readable."""

    def __init__(self, message: str, code: int, unit: int | None = None,
                 command: str = "?") -> None:
        super().__init__(message)
        self.code = code
        self.unit = unit
        self.command = command


# ------------------------------------------------------------------------- requests


@dataclass(frozen=True)
class Identify:
    """``I``: who are you? Answered by an ``Identity``."""

    unit: int
    command = "I"


@dataclass(frozen=True)
class SetWatchdog:
    """``W,<ms>,<c1>,<c2>``: vent to the neutral counts (c1, c2) after ``timeout_ms`` of
    silence from the host."""

    unit: int
    timeout_ms: int
    neutral_counts: tuple[int, int]
    command = "W"


@dataclass(frozen=True)
class SetPressures:
    """``P,<c1>,<c2>``: tube 1 and tube 2 pressure commands, DAC counts."""

    unit: int
    counts: tuple[int, int]
    command = "P"


@dataclass(frozen=True)
class ReadState:
    """``R``: measured tube pressures, encoder and unit clock. Answered by a ``State``."""

    unit: int
    command = "R"


@dataclass(frozen=True)
class SetGripper:
    """``G,<0|1>``: gripper valves open (0) or closed (1). Only the unit that has them."""

    unit: int
    closed: bool
    command = "G"


Request = Identify | SetWatchdog | SetPressures | ReadState | SetGripper
COMMANDS = {"I": Identify, "W": SetWatchdog, "P": SetPressures, "R": ReadState, "G": SetGripper}


# ---------------------------------------------------------------------------- replies


@dataclass(frozen=True)
class Ack:
    """A plain acknowledgement (``W``, ``P``, ``G``)."""

    unit: int
    command: str
    flags: int


@dataclass(frozen=True)
class Identity:
    """ACK of ``I``: model name, protocol version, DAC bits, firmware text."""

    unit: int
    flags: int
    model: str
    version: int
    bits: int
    firmware: str
    command = "I"


@dataclass(frozen=True)
class State:
    """ACK of ``R``: measured tube pressures (counts), encoder (centidegrees), clock (ms)."""

    unit: int
    flags: int
    measured_counts: tuple[int, int]
    encoder_cdeg: int
    tick_ms: int
    command = "R"

    @property
    def angle_deg(self) -> float:
        return self.encoder_cdeg / ENCODER_COUNTS_PER_DEG


@dataclass(frozen=True)
class Nak:
    """The unit refused a request, with an ``ERR_*`` code."""

    unit: int
    command: str
    flags: int
    code: int

    @property
    def reason(self) -> str:
        return ERROR_NAMES.get(self.code, f"error code {self.code:02d}")


Reply = Ack | Identity | State | Nak


# -------------------------------------------------------------------------- framing


def checksum(body: bytes) -> int:
    """XOR of the bytes between ``$`` and ``*``."""
    c = 0
    for b in body:
        c ^= b
    return c


def frame(body: str) -> bytes:
    """``$body*CK\\r\\n`` for an ASCII body."""
    raw = body.encode("ascii")
    return b"$" + raw + b"*" + f"{checksum(raw):02X}".encode() + b"\r\n"


def _unframe(line: bytes) -> tuple[int | None, str]:
    """The body of one complete line (with or without CR LF); raises ProtocolError."""
    line = line.rstrip(b"\r\n")
    if not line.startswith(b"$") or len(line) < 6 or line[-3:-2] != b"*":
        raise ProtocolError(f"not a frame: {line[:40]!r}", ERR_BAD_ARGUMENT)
    body = line[1:-3]
    unit = body[0] - 0x30 if body[:1].isdigit() else None
    try:
        want = int(line[-2:].decode("ascii"), 16)
    except (UnicodeDecodeError, ValueError):
        raise ProtocolError(f"checksum is not two hex digits: {line[-2:]!r}", ERR_CHECKSUM,
                            unit) from None
    if checksum(body) != want:
        raise ProtocolError(f"bad checksum in {line[:40]!r}: computed {checksum(body):02X}",
                            ERR_CHECKSUM, unit)
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError(f"non-ASCII bytes in {line[:40]!r}", ERR_BAD_ARGUMENT, unit) from None
    if unit is None or unit == 0:
        raise ProtocolError(f"no unit address 1..9 in {text!r}", ERR_BAD_ARGUMENT)
    return unit, text


def _int(text: str, lo: int, hi: int, what: str, unit: int, cmd: str, base: int = 10) -> int:
    try:
        v = int(text, base)
    except ValueError:
        raise ProtocolError(f"{what} {text!r} is not a number", ERR_BAD_ARGUMENT, unit,
                            cmd) from None
    if not lo <= v <= hi:
        raise ProtocolError(f"{what} {v} is outside {lo}..{hi}", ERR_OUT_OF_RANGE, unit, cmd)
    return v


def _check_unit(unit: int) -> None:
    if not 1 <= unit <= 9:
        raise ValueError(f"unit address {unit} is outside 1..9")


def encode_request(req: Request) -> bytes:
    """The bytes of one request line. Raises ValueError for a value the grammar cannot
    carry (the host's limits come first; this is the last line of defence)."""
    _check_unit(req.unit)
    u = req.unit
    if isinstance(req, Identify):
        return frame(f"{u}I")
    if isinstance(req, ReadState):
        return frame(f"{u}R")
    if isinstance(req, SetGripper):
        return frame(f"{u}G,{int(bool(req.closed))}")
    if isinstance(req, SetPressures):
        c1, c2 = (int(c) for c in req.counts)
        if not (0 <= c1 <= 9999 and 0 <= c2 <= 9999):
            raise ValueError(f"pressure counts {req.counts} do not fit the 4-digit field")
        return frame(f"{u}P,{c1:04d},{c2:04d}")
    if isinstance(req, SetWatchdog):
        c1, c2 = (int(c) for c in req.neutral_counts)
        if not WATCHDOG_MIN_MS <= req.timeout_ms <= WATCHDOG_MAX_MS:
            raise ValueError(f"watchdog {req.timeout_ms} ms is outside "
                             f"{WATCHDOG_MIN_MS}..{WATCHDOG_MAX_MS}")
        if not (0 <= c1 <= 9999 and 0 <= c2 <= 9999):
            raise ValueError(f"neutral counts {req.neutral_counts} do not fit the 4-digit field")
        return frame(f"{u}W,{int(req.timeout_ms)},{c1:04d},{c2:04d}")
    raise TypeError(f"not a request: {req!r}")


def decode_request(line: bytes, max_count: int = 9999) -> Request:
    """The request of one line (the unit's side). Raises ProtocolError with the NAK code
    to answer; counts above ``max_count`` are ERR_OUT_OF_RANGE."""
    unit, text = _unframe(line)
    if len(text) < 2:
        raise ProtocolError(f"no command in {text!r}", ERR_UNKNOWN_COMMAND, unit)
    cmd = text[1]
    fields = text[2:].split(",")[1:] if len(text) > 2 else []
    if len(text) > 2 and text[2] != ",":
        raise ProtocolError(f"expected ',' after the command in {text!r}", ERR_BAD_ARGUMENT,
                            unit, cmd)
    want = {"I": 0, "R": 0, "G": 1, "P": 2, "W": 3}
    if cmd not in want:
        raise ProtocolError(f"unknown command {cmd!r}", ERR_UNKNOWN_COMMAND, unit, cmd)
    if len(fields) != want[cmd]:
        raise ProtocolError(f"command {cmd} takes {want[cmd]} fields, got {len(fields)}",
                            ERR_BAD_ARGUMENT, unit, cmd)
    if cmd == "I":
        return Identify(unit)
    if cmd == "R":
        return ReadState(unit)
    if cmd == "G":
        return SetGripper(unit, bool(_int(fields[0], 0, 1, "gripper state", unit, cmd)))
    if cmd == "P":
        return SetPressures(unit, (_int(fields[0], 0, max_count, "tube 1 counts", unit, cmd),
                                   _int(fields[1], 0, max_count, "tube 2 counts", unit, cmd)))
    return SetWatchdog(unit, _int(fields[0], WATCHDOG_MIN_MS, WATCHDOG_MAX_MS, "watchdog ms",
                                  unit, cmd),
                       (_int(fields[1], 0, max_count, "neutral tube 1 counts", unit, cmd),
                        _int(fields[2], 0, max_count, "neutral tube 2 counts", unit, cmd)))


def encode_reply(reply: Reply) -> bytes:
    """The bytes of one reply line (the unit's side)."""
    _check_unit(reply.unit)
    u, f = reply.unit, reply.flags & 0xFF
    if isinstance(reply, Nak):
        return frame(f"{u}N{reply.command},{f:02X},{reply.code:02d}")
    if isinstance(reply, Identity):
        return frame(f"{u}AI,{f:02X},{reply.model},{reply.version},{reply.bits},{reply.firmware}")
    if isinstance(reply, State):
        m1, m2 = reply.measured_counts
        return frame(f"{u}AR,{f:02X},{m1:04d},{m2:04d},{reply.encoder_cdeg:+05d},"
                     f"{reply.tick_ms % TICK_MODULUS:08X}")
    if isinstance(reply, Ack):
        return frame(f"{u}A{reply.command},{f:02X}")
    raise TypeError(f"not a reply: {reply!r}")


def decode_reply(line: bytes) -> Reply:
    """The reply of one line (the host's side). Raises ProtocolError for a bad checksum
    (``code == ERR_CHECKSUM``) or anything else that is not a well-formed reply."""
    unit, text = _unframe(line)
    if len(text) < 3 or text[1] not in "AN":
        raise ProtocolError(f"not a reply: {text!r}", ERR_BAD_ARGUMENT, unit)
    kind, cmd = text[1], text[2]
    fields = text[3:].split(",")
    if fields[0] != "" or len(fields) < 2:
        raise ProtocolError(f"reply without flags: {text!r}", ERR_BAD_ARGUMENT, unit, cmd)
    fields = fields[1:]
    flags = _int(fields[0], 0, 0xFF, "flags", unit, cmd, base=16)
    if kind == "N":
        if len(fields) != 2:
            raise ProtocolError(f"NAK without one error code: {text!r}", ERR_BAD_ARGUMENT,
                                unit, cmd)
        return Nak(unit, cmd, flags, _int(fields[1], 0, 99, "error code", unit, cmd))
    if cmd == "I":
        if len(fields) != 5:
            raise ProtocolError(f"identity needs 5 fields: {text!r}", ERR_BAD_ARGUMENT, unit, cmd)
        return Identity(unit, flags, fields[1], _int(fields[2], 0, 999, "version", unit, cmd),
                        _int(fields[3], 1, 16, "bits", unit, cmd), fields[4])
    if cmd == "R":
        if len(fields) != 5:
            raise ProtocolError(f"state needs 5 fields: {text!r}", ERR_BAD_ARGUMENT, unit, cmd)
        return State(unit, flags,
                     (_int(fields[1], 0, 9999, "tube 1 counts", unit, cmd),
                      _int(fields[2], 0, 9999, "tube 2 counts", unit, cmd)),
                     _int(fields[3], -99999, 99999, "encoder", unit, cmd),
                     _int(fields[4], 0, TICK_MODULUS - 1, "tick", unit, cmd, base=16))
    if len(fields) != 1:
        raise ProtocolError(f"ACK of {cmd} takes only flags: {text!r}", ERR_BAD_ARGUMENT,
                            unit, cmd)
    return Ack(unit, cmd, flags)


class LineSplitter:
    """Cuts a byte stream into candidate frames (pure: feed bytes, get lines).

    A frame starts at ``$`` and ends at LF. Bytes before a ``$`` and runs longer than
    ``MAX_FRAME_BYTES`` without an end are garbage: counted in ``garbage_bytes`` and
    dropped, so line noise cannot wedge the reader."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.garbage_bytes = 0

    def feed(self, data: bytes) -> list[bytes]:
        self._buf += data
        lines = []
        while True:
            start = self._buf.find(b"$")
            if start < 0:
                self.garbage_bytes += len(self._buf)
                self._buf.clear()
                break
            if start:
                self.garbage_bytes += start
                del self._buf[:start]
            nxt = self._buf.find(b"$", 1)
            end = self._buf.find(b"\n")
            if 0 <= nxt < (end if end >= 0 else len(self._buf)):
                # a new frame starts before this one ended: the first was truncated
                self.garbage_bytes += nxt
                del self._buf[:nxt]
                continue
            if end < 0:
                if len(self._buf) > MAX_FRAME_BYTES:
                    self.garbage_bytes += len(self._buf)
                    self._buf.clear()
                break
            lines.append(bytes(self._buf[:end + 1]))
            del self._buf[:end + 1]
        return lines

    @property
    def pending(self) -> bytes:
        """Bytes of a frame begun but not ended."""
        return bytes(self._buf)


# -------------------------------------------------------------------------- helpers


def byte_time_s(baud: int) -> float:
    """Seconds one byte takes on the line (8N1: 10 bits), e.g. 1.04 ms at 9600 baud."""
    return BITS_PER_BYTE / float(baud)


def psi_to_counts(psi: float, pressure_max_psi: float, bits: int) -> int:
    """Nearest DAC count of a pressure (psi) over 0 .. pressure_max_psi."""
    levels = 2 ** bits - 1
    return int(min(levels, max(0, round(psi / pressure_max_psi * levels))))


def counts_to_psi(counts: int, pressure_max_psi: float, bits: int) -> float:
    """The pressure (psi) of a DAC count."""
    return counts * pressure_max_psi / (2 ** bits - 1)

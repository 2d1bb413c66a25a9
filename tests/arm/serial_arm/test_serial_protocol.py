"""The SDU line protocol, pure: every message through bytes and back, and bad lines."""

from __future__ import annotations

import pytest

from softarm_cli.arm.serial import protocol as sp

REQUESTS = [
    sp.Identify(1),
    sp.SetWatchdog(2, 2000, (1024, 1023)),
    sp.SetPressures(3, (1535, 512)),
    sp.ReadState(4),
    sp.SetGripper(5, True),
    sp.SetGripper(5, False),
]

REPLIES = [
    sp.Identity(1, 0, "SDU", 1, 11, "emulator-0.1.0"),
    sp.Ack(2, "W", 0),
    sp.Ack(3, "P", sp.FLAG_VENTED),
    sp.State(4, 0, (1024, 1023), -4512, 0xFFFFFFFF),
    sp.State(4, 0, (0, 2047), 9000, 0),
    sp.Ack(5, "G", sp.FLAG_GRIPPER_CLOSED),
    sp.Nak(3, "P", 0, sp.ERR_OUT_OF_RANGE),
]


@pytest.mark.parametrize("req", REQUESTS, ids=repr)
def test_requests_round_trip(req):
    line = sp.encode_request(req)
    assert line.startswith(b"$") and line.endswith(b"\r\n") and line.isascii()
    assert sp.decode_request(line, max_count=2047) == req


@pytest.mark.parametrize("reply", REPLIES, ids=repr)
def test_replies_round_trip(reply):
    line = sp.encode_reply(reply)
    assert len(line) <= sp.MAX_FRAME_BYTES
    assert sp.decode_reply(line) == reply


def test_lines_a_person_can_read():
    # the examples of docs/serial-protocol.md
    assert sp.encode_request(sp.SetPressures(2, (1535, 512))) == b"$2P,1535,0512*66\r\n"
    assert sp.encode_request(sp.ReadState(3)) == b"$3R*61\r\n"
    assert sp.encode_reply(sp.State(3, 0, (1024, 1023), 2288, 0x1A2F3)) == \
        b"$3AR,00,1024,1023,+2288,0001A2F3*27\r\n"
    assert sp.checksum(b"3R") == ord("3") ^ ord("R")


def test_bad_checksum_is_its_own_error_with_the_unit():
    line = bytearray(sp.encode_request(sp.SetPressures(2, (1535, 512))))
    line[5] = ord("6")  # 1535 -> 1635 on the way
    with pytest.raises(sp.ProtocolError) as err:
        sp.decode_request(bytes(line))
    assert err.value.code == sp.ERR_CHECKSUM and err.value.unit == 2
    with pytest.raises(sp.ProtocolError) as err:
        sp.decode_reply(b"$2AP,00*00\r\n")
    assert err.value.code == sp.ERR_CHECKSUM


@pytest.mark.parametrize("body,code", [
    ("1X", sp.ERR_UNKNOWN_COMMAND),
    ("1P,1024", sp.ERR_BAD_ARGUMENT),
    ("1P,1024,abcd", sp.ERR_BAD_ARGUMENT),
    ("1P,3000,0100", sp.ERR_OUT_OF_RANGE),  # above 2**11 - 1
    ("1W,10,1024,1023", sp.ERR_OUT_OF_RANGE),  # watchdog below its minimum
    ("1G,2", sp.ERR_OUT_OF_RANGE),
])
def test_requests_a_unit_refuses_carry_their_nak_code(body, code):
    with pytest.raises(sp.ProtocolError) as err:
        sp.decode_request(sp.frame(body), max_count=2047)
    assert err.value.code == code and err.value.unit == 1


def test_the_encoder_refuses_what_the_grammar_cannot_carry():
    with pytest.raises(ValueError):
        sp.encode_request(sp.SetPressures(1, (10000, 0)))
    with pytest.raises(ValueError):
        sp.encode_request(sp.SetPressures(0, (1, 1)))
    with pytest.raises(ValueError):
        sp.encode_request(sp.SetWatchdog(1, 1, (1, 1)))


def test_splitter_drops_garbage_and_truncated_frames():
    s = sp.LineSplitter()
    good = sp.encode_reply(sp.Ack(1, "P", 0))
    lines = s.feed(b"\x00\xffnoise" + good[:5])
    assert lines == [] and s.garbage_bytes == 7 and s.pending == good[:5]
    # a truncated frame is cut off by the next '$'
    assert s.feed(good) == [good]
    assert s.garbage_bytes == 12
    # a run without an end is dropped once longer than any frame
    assert s.feed(b"$" + b"1" * sp.MAX_FRAME_BYTES) == []
    assert s.pending == b""
    assert s.feed(good[:4]) == [] and s.feed(good[4:]) == [good]


def test_timing_budget_at_9600_baud():
    bt = sp.byte_time_s(9600)
    assert bt == pytest.approx(1.0417e-3, rel=1e-3)
    p = len(sp.encode_request(sp.SetPressures(1, (1024, 1023))))
    ack = len(sp.encode_reply(sp.Ack(1, "P", 0)))
    r = len(sp.encode_request(sp.ReadState(1)))
    st = len(sp.encode_reply(sp.State(1, 0, (1024, 1023), -4512, 0)))
    assert (p, ack, r, st) == (18, 12, 8, 37)  # docs/serial-protocol.md's budget
    assert 5 * (p + ack) * bt == pytest.approx(0.156, abs=0.002)
    assert 5 * (r + st) * bt == pytest.approx(0.234, abs=0.002)


def test_counts_and_psi():
    assert sp.psi_to_counts(60.0, 60.0, 11) == 2047
    assert sp.psi_to_counts(-1.0, 60.0, 11) == 0
    assert sp.counts_to_psi(2047, 60.0, 11) == 60.0
    c = sp.psi_to_counts(31.234, 60.0, 11)
    assert abs(sp.counts_to_psi(c, 60.0, 11) - 31.234) <= 60.0 / 2047 / 2

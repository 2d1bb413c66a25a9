"""A real recording's end damaged on purpose: every byte of its last 4 KB (summary,
index records, footer, magic) flipped in turn, and the file cut at every record
boundary. Each copy opens without a traceback and reads back every learning step that
is on disk (the chunks are intact); a damaged summary is named in one warning and the
file is read linearly instead. A sample goes through the real `softarm report` and
`softarm evaluate`."""

from __future__ import annotations

import json
import struct
import subprocess

import pytest

from softarm_cli.errors import SoftarmError
from softarm_cli.record.events import StepSummary
from softarm_cli.record.reader import MCAP_MAGIC, open_recording

# one xdist worker for this module, so that its module fixture (short_run) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("footer-fuzz")

STEPS = 2
TAIL = 4096


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, train_run):
    """A 2-step run without camera frames (its summary is most of its last 4 KB)."""
    return train_run(tmp_path_factory.mktemp("fuzz") / "short.mcap", STEPS,
                     "record.camera_frames=false")


def _footer_flip(data: bytes) -> bytearray:
    """The issue's repro: bit 2 of the footer's summary_start flipped."""
    d = bytearray(data)
    d[len(d) - 8 - 29 + 15] ^= 4
    return d


def _read_all(path, snapshot: bool = True) -> tuple[list[int], list[str], bool, list]:
    """What a command reads: the steps, the snapshots' index (and the final snapshot
    itself, unless ``snapshot`` is False), the warnings. A SoftarmError from loading the
    snapshot is a clean one-line refusal and allowed; anything else fails the test."""
    rec = open_recording(path)
    steps = [s.step for s in rec.events(kinds=(StepSummary,))]
    snaps = rec.snapshots()
    if snapshot:
        try:
            rec.load_snapshot("final")
        except SoftarmError:
            pass
    return steps, rec.warnings, rec.truncated, snaps


def _record_ends(data: bytes) -> list[int]:
    """The offsets at which each top-level record of an MCAP file ends."""
    ends, pos = [], len(MCAP_MAGIC)
    while pos + 9 <= len(data) - len(MCAP_MAGIC):
        length = struct.unpack("<Q", data[pos + 1:pos + 9])[0]
        pos += 9 + length
        ends.append(pos)
    return ends


@pytest.mark.slow
def test_every_flipped_byte_of_the_last_4kb_reads_every_step(short_run, tmp_path):
    data = short_run.read_bytes()
    assert len(data) > TAIL
    want = list(range(STEPS))
    want_snaps = open_recording(short_run).snapshots()
    assert want_snaps
    damaged = tmp_path / "flipped.mcap"
    damaged.write_bytes(data)
    linear = 0
    # one copy, each byte flipped in place and put back after its read (rewriting the
    # whole file per byte was an eighth of the test's time); the reader sees exactly
    # the file with byte i flipped, as a fresh copy would be
    with open(damaged, "r+b", buffering=0) as f:
        for i in range(len(data) - TAIL, len(data)):
            f.seek(i)
            f.write(bytes([data[i] ^ 0xFF]))
            # the snapshots' index, not their arrays: the data section is intact, so every
            # snapshot must still be found (decoding one is the next test's)
            steps, warnings, truncated, snaps = _read_all(damaged, snapshot=False)
            f.seek(i)
            f.write(data[i:i + 1])
            assert steps == want and snaps == want_snaps, (i, warnings)
            assert not truncated, (i, warnings)  # closed, only damaged: not "cut off"
            if any("read the file linearly" in w for w in warnings):
                linear += 1
    assert damaged.read_bytes() == data  # every flip was put back
    # most of the tail is the summary: its CRC catches the flip, the linear read follows
    assert linear > TAIL // 2


def test_the_footer_flip_of_the_issue_falls_back_to_the_linear_read(short_run, tmp_path):
    damaged = tmp_path / "f.mcap"
    damaged.write_bytes(_footer_flip(short_run.read_bytes()))
    steps, warnings, truncated, snaps = _read_all(damaged)
    assert steps == list(range(STEPS)) and not truncated
    assert snaps == open_recording(short_run).snapshots()
    (w,) = [w for w in warnings if "linearly" in w]
    assert str(damaged) in w and ("footer" in w or "summary" in w), w


def test_a_cut_at_every_record_boundary_reads_a_prefix(short_run, tmp_path):
    data = short_run.read_bytes()
    ends = _record_ends(data)
    assert len(ends) > 10
    cut = tmp_path / "cut.mcap"
    prev: list[int] = []
    for end in ends:
        cut.write_bytes(data[:end])
        try:
            steps, _w, truncated, _snaps = _read_all(cut)
        except SoftarmError as exc:  # before the first message: one line, no traceback
            assert "no readable messages" in str(exc)
            assert not prev
            continue
        assert truncated
        assert steps == list(range(len(steps))) and len(steps) >= len(prev)
        prev = steps
    assert prev == list(range(STEPS))


@pytest.mark.parametrize("command", [["report", "--json"], ["evaluate", "--targets", "2"]])
def test_commands_on_a_flipped_footer_run_with_a_warning(softarm_exe, short_run, tmp_path,
                                                         command):
    damaged = tmp_path / "f.mcap"
    damaged.write_bytes(_footer_flip(short_run.read_bytes()))
    args = [softarm_exe, command[0], str(damaged), *command[1:]]
    res = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    assert any(ln.startswith("warning: ") and "linearly" in ln
               for ln in res.stderr.splitlines()), res.stderr
    if command[0] == "report":
        assert json.loads(res.stdout.strip().splitlines()[-1])["recording"] == str(damaged)

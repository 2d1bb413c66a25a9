"""Files cut off by a killed process: read back with truncated=True, every complete
learning step intact, nothing invented."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from mcap.reader import make_reader

from softarm_cli.errors import RecordingError
from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder


def _assert_prefix(read, written, assert_same):
    """``read`` is ``written[:len(read)]``, event by event."""
    assert len(read) <= len(written)
    for i, (a, b) in enumerate(zip(written, read)):
        assert_same(a, b, f"event {i}")


def _step_summaries(events):
    return [e.step for e in events if isinstance(e, ev.StepSummary)]


@pytest.mark.parametrize("chunk_size", [64 << 20, 300_000])
def test_copy_taken_while_recording_after_a_step(tmp_path, make_run, assert_same, chunk_size):
    """The recorder is still open (as if killed now) right after step 1's StepSummary
    and part of step 2; chunk_size 300 kB also closes chunks in the middle of steps."""
    events = make_run(steps=4, seed=3, final=False)
    cut_at = next(i for i, e in enumerate(events) if isinstance(e, ev.Target) and e.step == 2)
    live = tmp_path / "live.mcap"
    rec = McapRecorder(live, "k = 1", {"seed": 3}, chunk_size=chunk_size,
                       frames="png")
    for e in events[:cut_at + 4]:  # step 2's target and its first move, unfinished
        rec.emit(e)
    copy = tmp_path / "killed.mcap"
    shutil.copyfile(live, copy)
    rec.close()

    r = open_recording(copy)
    assert r.truncated
    assert r.warnings and "cut off" in r.warnings[0]
    assert r.config_toml == "k = 1" and r.run_info["seed"] == "3"
    read = list(r.events())
    _assert_prefix(read, events, assert_same)
    assert _step_summaries(read) == [0, 1]
    flushed = max(i for i, e in enumerate(events[:cut_at]) if isinstance(e, ev.StepSummary))
    assert len(read) >= flushed + 1  # everything up to the last flush
    assert [s for s, _ in r.snapshots()] == [0]
    assert r.load_snapshot("final").step == 0  # falls back to the periodic one


def test_finished_file_cut_in_its_last_chunk(tmp_path, make_run, assert_same, write_run):
    events = make_run(steps=4, seed=4, final=False, snapshot_every=0)
    events = events[:-1]  # end with step 3's StepSummary: its chunk is the last one
    assert isinstance(events[-1], ev.StepSummary)
    path = write_run(tmp_path / "full.mcap", events, chunk_size=64 << 20)
    with open(path, "rb") as f:
        last = max(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:last.chunk_start_offset + last.chunk_length // 2])

    r = open_recording(cut)
    assert r.truncated
    read = list(r.events())
    _assert_prefix(read, events, assert_same)
    # a chunk closes at each StepSummary and after each observation's frames: steps 0-2
    # are complete, and of step 3 everything up to its last observation is read
    assert _step_summaries(read) == [0, 1, 2]
    last_obs = max(i for i, e in enumerate(events) if isinstance(e, ev.Observation))
    assert events[last_obs].step == 3
    assert len(read) == last_obs + 1
    # what is lost: the last chunk, what step 3 recorded after its last observation
    assert [type(e) for e in events[last_obs + 1:]] == [ev.GroundTruthEvent, ev.Move,
                                                         ev.StepSummary]


def test_cut_anywhere_reads_a_prefix_or_refuses(tmp_path, make_run, assert_same, write_run):
    """Cut a finished file at many byte offsets: either RecordingError (nothing readable
    yet) or a truncated recording whose events are a prefix of what was written."""
    events = make_run(steps=3, seed=5, frame_shape=(40, 60))
    path = write_run(tmp_path / "small.mcap", events, chunk_size=20_000)
    data = path.read_bytes()
    cuts = sorted(set(np.linspace(1, len(data) - 1, 40).astype(int).tolist()) | {8, 9, 100})
    lengths = []
    for n in cuts:
        p = tmp_path / f"cut{n}.mcap"
        p.write_bytes(data[:n])
        try:
            r = open_recording(p)
        except RecordingError as exc:
            assert "no readable messages" in str(exc) or "not an MCAP" in str(exc)
            lengths.append(0)
            continue
        assert r.truncated
        read = list(r.events())
        _assert_prefix(read, events, assert_same)
        lengths.append(len(read))
    assert lengths == sorted(lengths)  # a longer piece never yields fewer events
    assert lengths[0] == 0 and lengths[-1] > 0


def test_cut_before_the_first_step_has_no_messages(tmp_path):
    live = tmp_path / "early.mcap"
    rec = McapRecorder(live, "k = 1", {}, frames="png")
    rec.emit(ev.Note(0, 0, 0.0, "info", "only buffered, never flushed"))
    shutil.copyfile(live, tmp_path / "early-copy.mcap")
    rec.close()
    with pytest.raises(RecordingError, match="no readable messages"):
        open_recording(tmp_path / "early-copy.mcap")

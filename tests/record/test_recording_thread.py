"""The recorder's writer thread: events are written in emit order, the queue is bounded,
a StepSummary returns only once its step is on disk, and a write that fails on the
thread is raised on the caller's thread (next emit, flush or close) as one
RecordingError. The files are real files; the disk that fills up and the disk that
stalls are small real file classes around them."""

from __future__ import annotations

import errno
import io
import threading
import time

import numpy as np
import pytest

from softarm_cli.errors import RecordingError
from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder


class FillingDisk(io.RawIOBase):
    """A real file that takes ``budget`` bytes, then fails every write with ENOSPC."""

    def __init__(self, path, budget: int) -> None:
        # unbuffered, as a raw stream is: what is written reaches the OS at once
        self._f = open(path, "xb", buffering=0)
        self.left = budget

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:
        n = len(data)
        if n > self.left:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.left -= n
        return self._f.write(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        if not self.closed:
            super().close()  # flushes first
            self._f.close()


class StallingDisk(FillingDisk):
    """A real file whose writes wait while ``gate`` is closed (a disk that stalls)."""

    def __init__(self, path) -> None:
        super().__init__(path, budget=1 << 40)
        self.gate = threading.Event()
        self.gate.set()
        self.waiting = threading.Event()  # a write is held at the gate

    def write(self, data) -> int:
        if not self.gate.is_set():
            self.waiting.set()
            self.gate.wait()
        return super().write(data)


def _until(cond, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def _observations(n: int, seed: int = 0) -> list[ev.Observation]:
    rng = np.random.default_rng(seed)
    return [ev.Observation(0, i, 0.1 * i, "fine",
                           tuple(rng.integers(0, 256, (60, 80), dtype=np.uint8) for _ in range(2)),
                           (), None, None, True, 0.5)
            for i in range(n)]


def test_a_full_disk_is_raised_on_the_callers_thread(tmp_path, make_run):
    events = make_run(steps=6, seed=2, final=False, frame_shape=(60, 80))
    path = tmp_path / "full.mcap"
    rec = McapRecorder(path, "k = 1", {}, file=FillingDisk(path, 120_000), chunk_size=10_000)
    with pytest.raises(RecordingError) as err:
        for e in events:
            rec.emit(e)
    msg = str(err.value)
    assert "\n" not in msg and f"the disk holding {path} is full" in msg, msg
    assert rec.failed
    # the same error for every later write; close() only closes the file then
    with pytest.raises(RecordingError) as again:
        rec.emit(ev.Note(0, 0, 0.0, "info", "after the failure"))
    assert str(again.value) == msg
    rec.flush()
    rec.close()
    last = int(msg.rsplit("readable up to step ", 1)[1])
    read = open_recording(path)
    assert read.truncated
    assert [s.step for s in read.events(kinds=(ev.StepSummary,))] == list(range(last + 1))
    assert 0 <= last < 5


def test_a_failure_on_the_thread_after_the_last_emit_is_raised_by_flush_or_close(tmp_path):
    # the header fits, the first chunk does not: only the thread sees the write fail
    for ending in ("flush", "close"):
        path = tmp_path / f"{ending}.mcap"
        disk = FillingDisk(path, 0)
        disk.left = 1 << 40
        rec = McapRecorder(path, "k = 1", {}, file=disk)
        disk.left = 100
        for obs in _observations(3):
            rec.emit(obs)  # queued: nothing written yet
        with pytest.raises(RecordingError, match="is full.*holds no complete learning step"):
            getattr(rec, ending)()
        rec.close()  # reported already: just closes the file


def test_the_queue_is_bounded_and_the_order_kept(tmp_path, assert_same):
    path = tmp_path / "stall.mcap"
    disk = StallingDisk(path)
    rec = McapRecorder(path, "k = 1", {}, file=disk, chunk_size=1000, queue_events=4,
                       frames="png")
    assert rec.backlog == 0
    disk.gate.clear()  # from now on the writer thread stalls at its first write
    events = _observations(20)
    returned = []

    def session():
        for e in events:
            rec.emit(e)
            returned.append(e)

    t = threading.Thread(target=session)
    t.start()
    try:
        assert _until(lambda: disk.waiting.is_set() and rec.backlog == 4)
        time.sleep(0.3)  # give a runaway emit the time to show itself
        # one event held in the stalled write, four queued, the sixth emit blocked
        assert rec.backlog == 4 and len(returned) == 5 and t.is_alive()
    finally:
        disk.gate.set()
        t.join(30)
    assert not t.is_alive() and len(returned) == 20
    rec.close()
    read = list(open_recording(path).events())
    assert len(read) == len(events)
    for i, (a, b) in enumerate(zip(events, read)):
        assert_same(a, b, f"event {i}")


def test_a_step_summary_returns_when_its_step_is_on_disk(tmp_path):
    path = tmp_path / "durable.mcap"
    disk = StallingDisk(path)
    rec = McapRecorder(path, "k = 1", {}, file=disk)
    for obs in _observations(2):
        rec.emit(obs)
    disk.gate.clear()
    summary = ev.StepSummary(0, 1, 0.1, 2.5, 1.0, 0.5, 0.7, None, 1, 0, True, 0.9, 0, 0.5, 0.01)
    t = threading.Thread(target=rec.emit, args=(summary,))
    t.start()
    try:
        assert _until(disk.waiting.is_set)
        time.sleep(0.2)
        assert t.is_alive() and rec.steps_written == 0  # held with its chunk
    finally:
        disk.gate.set()
        t.join(30)
    assert not t.is_alive() and rec.steps_written == 1 and rec.last_step == 0
    # the file as a killed process would leave it now: the step is in it
    copy = tmp_path / "killed.mcap"
    copy.write_bytes(path.read_bytes())
    (read,) = open_recording(copy).events(kinds=(ev.StepSummary,))
    assert read == summary
    rec.close()

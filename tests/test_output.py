"""output.FolderLock: a second writer is refused with the holder's pid, also when it
asks in the instant between the holder taking the lock and writing its pid."""

from __future__ import annotations

import fcntl
import os
import threading

import pytest

from softarm_cli.errors import OutputError
from softarm_cli.output import FolderLock


def test_a_second_writer_is_refused_with_the_holders_pid(tmp_path):
    with FolderLock(tmp_path, "a sweep folder", "wait"):
        with pytest.raises(OutputError, match=rf"pid {os.getpid()},"):
            FolderLock(tmp_path, "a sweep folder", "wait")
    FolderLock(tmp_path, "a sweep folder", "wait").release()  # free again


@pytest.mark.parametrize("left", ["", "999999999\n"], ids=["empty", "an earlier holder's pid"])
def test_the_pid_is_read_once_the_holder_has_written_it(tmp_path, left):
    """A holder that has taken the flock but not yet written its pid (the file empty, or
    still naming an earlier holder that no longer runs): the refusal waits for the pid."""
    path = tmp_path / FolderLock.NAME
    path.write_text(left)
    fd = os.open(path, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    late = threading.Timer(0.2, lambda: os.pwrite(fd, f"{os.getpid()}\n".encode().ljust(10), 0))
    late.start()
    try:
        with pytest.raises(OutputError, match=rf"pid {os.getpid()},"):
            FolderLock(tmp_path, "a sweep folder", "wait")
    finally:
        late.join()
        os.close(fd)

"""Files softarm writes: the rule for overwriting (:func:`refuse_existing`: a recording
is never overwritten, nor a command's input, nor anything through a link), exclusive
creation, unique default names, writable folders, a lock on a folder one process writes
(:class:`FolderLock`), and one line for an operating-system error.

A recording is created with ``O_CREAT | O_EXCL`` (:func:`create_exclusive`): the
check that the name is free and the creation are one atomic step, so of two processes
that want the same file exactly one gets it and the other is refused before it
touches anything. Default names carry the second and, when that name is taken, a
counter (:func:`create_unique`). Every ``OSError`` on an output becomes an
:class:`~softarm_cli.errors.OutputError` with one line (:func:`os_error_line`): which
file, what went wrong (disk full, read-only, not a folder, no permission) and where.
All calls block on the file system only.
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import os
import time
from pathlib import Path
from typing import BinaryIO

from softarm_cli.errors import OutputError


def mount_point(path: str | Path) -> Path:
    """The mount point (the disk) that holds ``path`` or its nearest existing parent."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    while not os.path.ismount(p) and p != p.parent:
        p = p.parent
    return p


def os_error_line(exc: OSError, path: str | Path, what: str) -> str:
    """One line for an OSError met while writing ``what`` at ``path``."""
    p = Path(path)
    code = exc.errno
    if code in (errno.ENOSPC, errno.EDQUOT):
        return f"the disk holding {p} is full (mount point {mount_point(p)}): cannot write {what}"
    if code == errno.EROFS:
        return f"cannot write {what} {p}: {mount_point(p)} is mounted read-only"
    if code in (errno.EACCES, errno.EPERM):
        return f"cannot write {what} {p}: permission denied in {p.parent}"
    if code == errno.ENOTDIR or isinstance(exc, FileExistsError) and not p.exists():
        blocker = next((q for q in p.parents if q.exists() and not q.is_dir()), p.parent)
        return f"cannot write {what} {p}: {blocker} is a file, not a folder"
    if code == errno.EISDIR:
        return f"cannot write {what} {p}: it is a folder"
    return f"cannot write {what} {p}: {exc.strerror or exc}"


def prepare_folder(path: str | Path, what: str) -> Path:
    """Create the folder ``path`` will be written into and check that it is writable
    (blocks briefly). Returns ``path``. Raises OutputError with one line."""
    p = Path(path)
    folder = p.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(os_error_line(exc, p, what)) from None
    if not os.access(folder, os.W_OK | os.X_OK):
        code = errno.EROFS if _read_only(folder) else errno.EACCES
        raise OutputError(os_error_line(OSError(code, os.strerror(code)), p, what))
    return p


def _read_only(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


MCAP_MAGIC = b"\x89MCAP0\r\n"


def is_recording(path: str | Path) -> bool:
    """True when ``path`` (followed through links) is an MCAP file, whatever its name."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def refuse_existing(path: str | Path, what: str, force: bool = False,
                    hint: str = "pass --force to overwrite it, or choose another name",
                    inputs: tuple = ()) -> Path:
    """The one rule for every file softarm writes, checked before it writes: a folder is
    refused; so is a dangling symbolic link (it would be written through); an existing
    file unless ``force``. Never overwritten, ``force`` or not: a recording (an MCAP
    file, by its magic bytes, through any link and under any name) and the command's own
    ``inputs``; with ``force``, a link to a file of another kind than ``path``'s suffix
    says. Raises OutputError with one line; returns ``path``."""
    p = Path(path)
    if p.is_symlink() and not p.exists():
        raise OutputError(f"{p} is a symbolic link to {os.readlink(p)}, which does not "
                          "exist; remove the link or choose another name")
    if p.is_dir():
        raise OutputError(f"{p} is a folder; {what} must be a file")
    if not p.exists():
        return p
    real = p.resolve()
    via = f", through the link to {real}" if p.is_symlink() else ""
    for src in inputs:
        try:
            same = os.path.samefile(p, src)
        except OSError:
            same = False
        if same:
            raise OutputError(f"{p} is the input of this command{via}; {what} cannot "
                              "overwrite it: choose another name")
    if is_recording(real):
        raise OutputError(f"{p} already exists and is a recording (an MCAP file{via}); a "
                          "recording is never overwritten, also not with --force: choose "
                          "another name")
    if not force:
        raise OutputError(f"{p} already exists; {hint}")
    if p.is_symlink() and real.suffix.lower() != p.suffix.lower():
        raise OutputError(f"{p} is a symbolic link to {real}, which is not a {p.suffix} "
                          f"file; --force overwrites only a {p.suffix} file: remove the "
                          "link or choose another name")
    return p


def create_exclusive(path: str | Path, what: str,
                     hint: str = "choose another name") -> BinaryIO:
    """Open a new file for writing, atomically refusing one that exists
    (``O_CREAT | O_EXCL``). The folder must exist. Raises OutputError with one line."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        raise OutputError(f"{p} already exists; {hint}") from None
    except OSError as exc:
        raise OutputError(os_error_line(exc, p, what)) from None
    return os.fdopen(fd, "wb")


def create_unique(folder: str | Path, kind: str, suffix: str, what: str,
                  attempts: int = 1000) -> tuple[Path, BinaryIO]:
    """Create ``FOLDER/DATE-TIME-KIND.SUFFIX`` (``...-KIND-2.SUFFIX``, ``-3``, ... when
    that name is taken, also by a process that started in the same second). Returns
    the path and the open file. Raises OutputError with one line."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(folder)
    for n in range(1, attempts + 1):
        p = base / (f"{stamp}-{kind}{suffix}" if n == 1 else f"{stamp}-{kind}-{n}{suffix}")
        try:
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(os_error_line(exc, p, what)) from None
        return p, os.fdopen(fd, "wb")
    raise OutputError(f"{base}: {attempts} {what}s named {stamp}-{kind}* already exist; "
                      "give a name with --out")


def remove_quietly(path: str | Path) -> bool:
    """Delete a file this process created (True when it is gone)."""
    try:
        Path(path).unlink()
        return True
    except FileNotFoundError:
        return True
    except OSError:
        return False


def _holder(fd: int, patience_s: float = 1.0) -> str:
    """The pid in a lock file another process holds. The holder writes it just after it
    takes the lock, so an empty file, or the pid of a process that no longer runs (an
    earlier holder's), is read again for up to ``patience_s``; then "unknown"."""
    deadline = time.monotonic() + patience_s
    while True:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
        if text.isdigit() and _alive(int(text)):
            return text
        if time.monotonic() >= deadline:
            return text or "unknown"
        time.sleep(0.01)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: it runs
        return True
    return True


class FolderLock:
    """An exclusive lock on a folder that one process writes (``flock`` on the file
    ``FOLDER/.lock``, which holds the holder's pid). The kernel releases it when the
    process ends in any way, ``kill -9`` included; :meth:`release` does it sooner."""

    NAME = ".lock"

    def __init__(self, folder: str | Path, what: str, hint: str) -> None:
        """Take the lock, or raise OutputError with one line naming the holder's pid and
        ``hint`` (what to do instead). Never waits for the lock; a holder that has just
        taken it is given up to a second to write its pid. The folder must exist."""
        self.path = Path(folder) / self.NAME
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError(os_error_line(exc, self.path, f"the lock of {what}")) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise OutputError(f"{Path(folder)} is in use by another process (pid {holder}, "
                              f"which holds {self.path}): {what} cannot have two writers; "
                              f"{hint}") from None
        except OSError as exc:
            os.close(fd)
            raise OutputError(os_error_line(exc, self.path, f"the lock of {what}")) from None
        pid = f"{os.getpid()}\n".encode()
        os.pwrite(fd, pid, 0)  # then cut what an earlier holder left: never an empty file
        os.ftruncate(fd, len(pid))
        self._fd: int | None = fd

    def release(self) -> None:
        """Let another process take the folder (the lock file stays: removing it would
        race with one that is opening it)."""
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> "FolderLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()

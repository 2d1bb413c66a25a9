"""The one small error hierarchy. Only ``cli.py`` turns these into messages and exit codes.

Every error carries a one-line message that says what was wrong and what is allowed.
"""


class SoftarmError(Exception):
    """Base of every error softarm raises on purpose (exit code 2 at the CLI)."""


class ConfigError(SoftarmError):
    """A configuration file or ``--set`` override is unreadable, unknown or out of range."""


class UsageError(SoftarmError):
    """A command-line argument is invalid (bad joint number, missing file, ...)."""


class RecordingError(SoftarmError):
    """A recording is missing, not MCAP, truncated beyond use or lacks what is asked of it."""


class ArmError(SoftarmError):
    """The arm (simulated or real) refused a command or stopped answering."""


class ControllerError(SoftarmError):
    """The controller was given a network state it cannot use (a snapshot that is
    incomplete, malformed or made for another configuration)."""


class OutputError(SoftarmError):
    """A file softarm writes cannot be created or written (it exists, the disk is full,
    the folder is read-only or is not a folder)."""


class Interrupted(SoftarmError):
    """A long command stopped by Ctrl-C (SIGINT) or SIGTERM, after keeping what it had
    finished. The message goes on from "stopped " ("by Ctrl-C: ..."). ``signum`` is the
    signal: the CLI prints the one line and exits with
    128 + signum (130, 143), as a shell reports a process a signal ended."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.signum = signum


# A fault in the middle of a run is told in a few lines, each saying one thing: the
# error's own message (the cause, once), then lines added on the way out: the arm's
# safe state ("safe state: ..."), what the recording kept ("recorded: ..."). They ride
# on the exception as PEP 678 notes, so whoever re-raises it keeps them.
def add_line(exc: BaseException, line: str) -> None:
    """Add ``line`` under ``exc``'s message (shown after it, in the order added)."""
    if line not in getattr(exc, "__notes__", ()):
        exc.add_note(line)


def message_lines(exc: BaseException) -> list[str]:
    """What the CLI prints for ``exc``: ``error: MESSAGE``, then each added line."""
    return [f"error: {exc}", *getattr(exc, "__notes__", ())]


def recorded_line(path, steps: int, last_step: int) -> str:
    """The ``recorded:`` line after a run stopped by a fault: the steps the file kept
    (``steps`` of them, consecutive, the last ``last_step``)."""
    first = last_step - steps + 1
    return (f"recorded: steps {first}..{last_step} in {path}, readable "
            f"(`softarm report {path}`)")

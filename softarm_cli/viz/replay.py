"""``softarm replay RUN.mcap``: a recording back into the same Rerun view as the live one.

The recording is read with the record package's reader (``record/reader.py``,
``open_recording``): events in log-time order (the order the session emitted them),
a truncated file (a killed run) up to the last complete learning step, with a
warning. The reader is asked for encoded frames (``events(encoded_frames=True)``), so
camera frames stay as recorded and are never decoded: the H.264 access units of a
``foxglove.CompressedVideo`` go to Rerun as ``VideoStream`` samples (the viewer decodes
them, in sync with the step/move/arm_time timelines like every overlay), the PNG bytes
of a ``foxglove.CompressedImage`` as ``EncodedImage``. That is what makes replay fast and
keeps the .rrd about the size of the MCAP.
Every event then goes through :class:`~softarm_cli.viz.view.RerunView`, the same code
as the live view. Network snapshots are not read: the view draws nothing for them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from softarm_cli import output
from softarm_cli.config import Config, ViewConfig, config_from_toml
from softarm_cli.errors import ConfigError, RecordingError
from softarm_cli.record import events as ev
from softarm_cli.record import topics
from softarm_cli.record.reader import ALL_EVENT_TYPES, Recording, open_recording
from softarm_cli.viz.view import RerunView, default_replay_mode, display_available, parse_mode

REPLAY_BATCH = 64  # rows per entity sent to Rerun as one chunk

# Everything the view draws; snapshots (npz attachments) would only cost reading time.
REPLAY_KINDS = tuple(k for k in ALL_EVENT_TYPES if k is not ev.NetworkSnapshot)


@dataclass
class ReplayResult:
    """What ``replay`` did, for the CLI to report."""

    mode: str
    rrd: Path | None  # the .rrd written (save mode)
    url: str | None  # the web viewer's address (serve mode)
    events: int
    frames: int
    steps: int
    truncated: bool
    seconds: float
    warnings: list[str]  # one line each, for a person (truncation, reader findings)
    message: str  # where the view went and how to open it


def _scene(rec: Recording) -> Config | None:
    """The run's config, or None when the recording has none or it does not load."""
    try:
        toml = rec.config_toml
    except RecordingError:
        return None  # a foreign MCAP file: the view only loses the camera frusta
    if not toml:
        return None
    try:
        return config_from_toml(toml)
    except ConfigError:
        return None  # a config of another version: the view only loses the camera frusta


def replay(path: str | Path, mode: str | None = None, *, web_port: int | None = None,
           grpc_port: int | None = None, view: ViewConfig | None = None,
           hold: bool | float = True, application_id: str = "softarm",
           on_ready=None, force: bool = False) -> ReplayResult:
    """Replay ``path`` into Rerun (blocks until done; in serve mode then until Ctrl-C
    unless ``hold`` is False, or for ``hold`` seconds when it is a number).

    ``mode``: "spawn", "serve" or "save:OUT.rrd"; None picks :func:`default_replay_mode`
    (spawn with a display, else save RUN.rrd beside the recording). "spawn" without a
    display saves RUN.rrd instead. A truncated recording replays what is readable and
    the result carries a warning. An existing .rrd is refused unless ``force``.
    Raises RecordingError, UsageError, OutputError."""
    p = Path(path)
    rec = open_recording(p)  # RecordingError (one line) when missing or not MCAP
    mode = mode or default_replay_mode(p)
    m = parse_mode(mode)
    target = m.path or (p.with_suffix(".rrd") if m.kind == "spawn" and not display_available()
                        else None)
    if target is not None:  # never onto the recording it reads (a recording named .rrd)
        output.refuse_existing(target, "the Rerun view", force, inputs=(p,))
    scene = _scene(rec)
    v = view or (scene.view if scene is not None else ViewConfig())
    info = rec.run_info
    rid = info.get("recording_id") or info.get("start_time") or p.stem
    t0 = time.perf_counter()
    rv = RerunView(mode, v, application_id=application_id, recording_id=str(rid),
                   scene=scene, web_port=web_port, grpc_port=grpc_port,
                   spawn_fallback=p.with_suffix(".rrd"), bounded=False,
                   recording_name=p.name, batch=REPLAY_BATCH, force=force)
    events = 0
    steps = set()
    last = None
    try:
        # An Observation's frames are H.264 or PNG bytes here; log_frame logs them as they are.
        for e in rec.events(REPLAY_KINDS, encoded_frames=True):
            rv.emit(e)
            events += 1
            last = e
            if isinstance(e, ev.StepSummary):
                steps.add(e.step)
        # the reader's findings (cut off, damaged chunk, incomplete observations), as it
        # words them, then where the replay got to
        warnings = list(rec.warnings)
        if events and rv.frames_logged == 0 and rec.message_counts.get(topics.LIGHTS):
            warnings.append(f"{p} holds no camera frames (recorded with record.frames = "
                            "\"none\"): the views show the lights, moves and map only")
        if rec.truncated:
            where = f"step {last.step}, move {last.move}" if last is not None else "the start"
            warn = f"{p} is truncated; replayed what is readable, up to {where}"
            warnings.append(warn)
            if last is not None:
                rv.emit(ev.Note(last.step, last.move, last.t_s, "warning", warn))
        if rv.mode.kind == "serve":
            rv.flush()  # the server must stay up for the browser: no close yet
        else:
            rv.close()
        seconds = time.perf_counter() - t0
        result = ReplayResult(str(rv.mode), rv.mode.path, rv.url, events, rv.frames_logged,
                              len(steps), rec.truncated, seconds, warnings,
                              rv.message or f"replayed {p} into {rv.mode}")
        if on_ready is not None:
            on_ready(result)  # e.g. print the URL before blocking
        if hold is not False:
            # serve mode: until Ctrl-C (or hold seconds); returns at once otherwise
            rv.hold(None if hold is True else float(hold))
        return result
    finally:
        rv.close()

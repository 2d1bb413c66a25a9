"""``softarm replay RUN.mcap``: a recording back into the same Rerun view as the live one.

The recording is read in one pass, in the order it was written (which is the order the
session emitted its events), with the mcap library's streaming reader, so a truncated
file (a killed run) replays up to the last complete chunk and says so. JSON messages
become the event dataclasses through ``record/codec.py`` (the same decoding the record
package uses); camera frames stay the PNG bytes of their ``foxglove.CompressedImage``
and go to Rerun as ``EncodedImage`` without being decoded, which is what makes replay
fast. Every event then goes through :class:`~softarm_cli.viz.view.RerunView`, the
same code as the live view.

An observation's frames are the camera messages whose sequence numbers its lights
message lists (``frame_sequence``); they are written just before it.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from softarm_cli.config import Config, ViewConfig, config_from_toml
from softarm_cli.errors import ConfigError, RecordingError
from softarm_cli.record import codec, topics
from softarm_cli.record import events as ev
from softarm_cli.viz.view import RerunView, default_replay_mode, parse_mode

REPLAY_BATCH = 64  # rows per entity sent to Rerun as one chunk

_TOPIC_CLASSES: dict[str, type] = {
    topics.TARGET: ev.Target,
    topics.MOVE: ev.Move,
    topics.PRESSURE_COMMAND: ev.PressureCommandEvent,
    topics.LIGHTS: ev.Observation,
    topics.GROUND_TRUTH: ev.GroundTruthEvent,
    topics.STEP: ev.StepSummary,
    topics.NEURAL_MAP: ev.NeuralMap,
    topics.NOTE: ev.Note,
}


def decode_event(cls: type, obj: dict, **given):
    """The event of ``cls`` in JSON message ``obj`` (the reader's own rules)."""
    return codec.event_from_json(cls, obj, **given)


@dataclass
class ReplayItem:
    """One event of the recording; ``frames`` holds an Observation's PNG bytes."""

    event: ev.Event
    frames: tuple[bytes, ...] | None = None


@dataclass
class ReplayState:
    """What one pass over a recording found besides the events (filled as it goes)."""

    path: Path
    config_toml: str | None = None
    run_info: dict = field(default_factory=dict)
    truncated: bool = False
    reason: str | None = None  # why reading stopped early


def _records(f, p: Path, state: ReplayState) -> Iterator:
    """The file's MCAP records in order; a damaged or missing tail ends them quietly
    (``state.truncated``). Only reading errors count as a tail: a bad message inside
    a readable chunk is raised by the caller, not hidden as truncation."""
    records = StreamReader(f, validate_crcs=False).records
    seen = 0
    while True:
        try:
            rec = next(records)
        except StopIteration:
            return
        except Exception as exc:  # noqa: BLE001 - EndOfFile, zstd, CRC, bad opcode...
            if seen == 0:
                raise RecordingError(f"{p} is not a readable MCAP recording "
                                     f"({type(exc).__name__}: {exc})") from None
            state.truncated = True
            state.reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            return
        seen += 1
        yield rec


def iter_recording(path: str | Path, state: ReplayState | None = None
                   ) -> Iterator[ReplayItem]:
    """Yield the events of ``path`` in recorded order, frames as PNG bytes (blocks on
    reading). A truncated or damaged tail ends the iteration and sets
    ``state.truncated``. Raises RecordingError when the file is missing or not MCAP."""
    p = Path(path)
    state = state if state is not None else ReplayState(p)
    try:
        f = open(p, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(f"cannot open recording {p}: {exc.strerror}") from exc
    channels: dict[int, str] = {}
    frames: dict[int, bytes] = {}  # sequence -> PNG, until its lights message comes
    with f:
        for rec in _records(f, p, state):
            if isinstance(rec, Message):
                topic = channels.get(rec.channel_id)
                if topic in topics.CAMERA_TOPICS:
                    img = CompressedImage()
                    img.ParseFromString(rec.data)
                    frames[rec.sequence] = img.data
                    continue
                cls = _TOPIC_CLASSES.get(topic)
                if cls is None:
                    continue
                obj = json.loads(rec.data)
                if cls is ev.Observation:
                    pngs = tuple(frames.pop(s, None) for s in obj.get("frame_sequence") or ())
                    yield ReplayItem(decode_event(cls, obj, frames=()), pngs)
                else:
                    yield ReplayItem(decode_event(cls, obj))
            elif isinstance(rec, Channel):
                channels[rec.id] = rec.topic
            elif isinstance(rec, Metadata):
                if rec.name == topics.META_CONFIG:
                    state.config_toml = rec.metadata.get("toml")
                elif rec.name == topics.META_RUN:
                    state.run_info = dict(rec.metadata)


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
    warnings: list[str]  # one line each, for a person (truncation)
    message: str  # where the view went and how to open it


def _scene(toml: str | None) -> Config | None:
    if not toml:
        return None
    try:
        return config_from_toml(toml)
    except ConfigError:
        return None  # a config of another version: the view only loses the camera frusta


def replay(path: str | Path, mode: str | None = None, *, web_port: int | None = None,
           grpc_port: int | None = None, view: ViewConfig | None = None,
           hold: bool | float = True, application_id: str = "softarm",
           on_ready=None) -> ReplayResult:
    """Replay ``path`` into Rerun (blocks until done; in serve mode then until Ctrl-C
    unless ``hold`` is False, or for ``hold`` seconds when it is a number).

    ``mode``: "spawn", "serve" or "save:OUT.rrd"; None picks :func:`default_replay_mode`
    (spawn with a display, else save RUN.rrd beside the recording). "spawn" without a
    display saves RUN.rrd instead. A truncated recording replays what is readable and
    the result carries a warning. Raises RecordingError, UsageError."""
    p = Path(path)
    if not p.exists():
        raise RecordingError(f"recording {p} does not exist")
    mode = mode or default_replay_mode(p)
    parse_mode(mode)
    state = ReplayState(p)
    items = iter_recording(p, state)
    # The config is metadata at the head of the file: read up to the first event so
    # the view can be built with the run's cameras before anything is logged.
    first = next(items, None)
    scene = _scene(state.config_toml)
    v = view or (scene.view if scene is not None else ViewConfig())
    rid = state.run_info.get("recording_id") or state.run_info.get("start_time") or p.stem
    t0 = time.perf_counter()
    rv = RerunView(mode, v, application_id=application_id, recording_id=str(rid),
                   scene=scene, web_port=web_port, grpc_port=grpc_port,
                   spawn_fallback=p.with_suffix(".rrd"), bounded=False,
                   recording_name=p.name, batch=REPLAY_BATCH)
    events = 0
    steps = set()
    last = None
    try:
        for item in itertools.chain([first] if first is not None else [], items):
            e = item.event
            if item.frames is not None:
                rv.log_observation(e, encoded_frames=item.frames)
            else:
                rv.emit(e)
            events += 1
            last = e
            if isinstance(e, ev.StepSummary):
                steps.add(e.step)
        warnings = []
        if state.truncated:
            where = f"step {last.step}, move {last.move}" if last is not None else "the start"
            warn = (f"{p} is truncated ({state.reason}); replayed what is readable, "
                    f"up to {where}")
            warnings.append(warn)
            if last is not None:
                rv.emit(ev.Note(last.step, last.move, last.t_s, "warning", warn))
        if rv.mode.kind == "serve":
            rv.flush()  # the server must stay up for the browser: no close yet
        else:
            rv.close()
        seconds = time.perf_counter() - t0
        result = ReplayResult(str(rv.mode), rv.mode.path, rv.url, events, rv.frames_logged,
                              len(steps), state.truncated, seconds, warnings,
                              rv.message or f"replayed {p} into {rv.mode}")
        if on_ready is not None:
            on_ready(result)  # e.g. print the URL before blocking
        if hold is not False:
            # serve mode: until Ctrl-C (or hold seconds); returns at once otherwise
            rv.hold(None if hold is True else float(hold))
        return result
    finally:
        rv.close()

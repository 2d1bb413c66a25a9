"""The MCAP recorder: an EventSink that writes one run into one MCAP file.

Layout (docs/recording.md has the details): camera frames as ``foxglove.CompressedImage``
(protobuf, PNG) on one topic per camera; every other event type on its own JSON channel
with a JSON Schema; the config and run information as metadata records; network
snapshots as npz attachments. Chunked and zstd-compressed; every message's log_time
and publish_time are the arm's clock (``int(t_s * 1e9)`` ns).

Durability: the recorder calls ``Writer.flush()`` (which closes the chunk in progress
and flushes the file object) after every StepSummary (and every grasp demo trial), so a process that is killed
loses at most the learning step in progress; ``open_recording`` reads such a file
back through its non-seeking fallback. It does not fsync: a killed process keeps what
reached the OS, only a power cut can lose more. A write that fails (the disk is full)
raises one RecordingError saying up to which step the file is readable, and the
recorder writes nothing more: the file ends with the last complete chunk (plus perhaps
a partial record the reader drops), which is what a killed process leaves too.

The file is created with O_EXCL (``softarm_cli.output``): a recording is never
overwritten, and of two processes given the same name only one can write it.

Every call blocks until its data is in the chunk buffer (or on disk, for flushes,
metadata and attachments). Not thread-safe: one session emits from one thread.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import platform
import shlex
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from softarm_cli import output
from softarm_cli.errors import RecordingError
from softarm_cli.record import codec, topics
from softarm_cli.record import events as ev

# Event type -> JSON topic. Observation's JSON part (the lights) goes to LIGHTS, its
# frames to CAMERA_TOPICS; NetworkSnapshot becomes an attachment.
JSON_TOPICS: dict[type, str] = {
    ev.Target: topics.TARGET,
    ev.Move: topics.MOVE,
    ev.PressureCommandEvent: topics.PRESSURE_COMMAND,
    ev.Observation: topics.LIGHTS,
    ev.GroundTruthEvent: topics.GROUND_TRUTH,
    ev.StepSummary: topics.STEP,
    ev.NeuralMapEvent: topics.NEURAL_MAP,
    ev.Note: topics.NOTE,
    ev.CylinderDetection: topics.CYLINDER,
    ev.CylinderTruth: topics.CYLINDER_TRUTH,
    ev.GripperCommand: topics.GRIPPER,
    ev.GraspTrial: topics.GRASP_TRIAL,
}

SNAPSHOT_MEDIA_TYPE = "application/x-npz"
CAMERA_FRAME_IDS = ("camera1", "camera2")

# Distribution names whose versions go into the run record (first installed one wins).
_VERSION_DISTS = {
    "softarm": ("softarm",),
    "mujoco": ("mujoco",),
    "numpy": ("numpy",),
    "opencv": ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless",
               "opencv-contrib-python"),
    "mcap": ("mcap",),
    "rerun": ("rerun-sdk",),
}


def software_versions() -> dict[str, str]:
    """Installed versions of softarm and the libraries a run depends on, read from
    package metadata (no imports). "not installed" when a package is missing."""
    out = {"python": platform.python_version()}
    for key, dists in _VERSION_DISTS.items():
        out[key] = "not installed"
        for dist in dists:
            try:
                out[key] = importlib.metadata.version(dist)
                break
            except importlib.metadata.PackageNotFoundError:
                continue
    return out


def _meta_str(value) -> str:
    """MCAP metadata values are strings: argv lists are shell-joined, others str()'d."""
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
        return shlex.join(value)
    return str(value)


def run_metadata(run_info: dict | None) -> dict[str, str]:
    """The META_RUN record: the caller's ``run_info`` (command line, seed, ...) plus
    ``start_time`` (UTC, ISO 8601) and ``version.<package>`` for each dependency,
    all as strings. Keys the caller gives win over the defaults."""
    info = {"command_line": shlex.join(sys.argv),
            "start_time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "time_base": "log_time = arm clock t_s * 1e9 ns (simulated time for the simulator)"}
    info.update({f"version.{k}": v for k, v in software_versions().items()})
    info.update(run_info or {})
    return {str(k): _meta_str(v) for k, v in info.items()}


def _log_time(t_s: float) -> int:
    ns = int(float(t_s) * 1e9)
    if ns < 0:
        raise RecordingError(f"event time t_s={t_s} s is negative; the arm clock starts at 0")
    return ns


class McapRecorder:
    """EventSink writing one run into one MCAP file (see module doc).

    ``path``: the .mcap file to create; it must not exist (created atomically with
    O_EXCL, parent folders as needed): OutputError otherwise. ``file``: the file
    already created for ``path`` (``output.create_unique``), written instead.
    ``config_toml``: the complete config of the run, stored verbatim.
    Blocks while it creates the file and writes the header and metadata.
    ``run_info``: command line, seed, ... (any values; stored as strings).
    ``chunk_size``: bytes of uncompressed messages before a chunk is closed early.
    """

    def __init__(self, path, config_toml: str, run_info: dict | None = None, *,
                 file: BinaryIO | None = None, chunk_size: int = 1024 * 1024) -> None:
        self.path = Path(path)
        if file is None:
            output.prepare_folder(self.path, "the recording")
            file = output.create_exclusive(
                self.path, "the recording",
                hint="recordings are never overwritten; choose another name (--out)")
        self._file = file
        self._closed = False
        self._failed: RecordingError | None = None
        self._sequence = 0
        self.steps_written = 0  # StepSummaries (GraspTrials) whose chunk reached the OS
        self.last_step: int | None = None  # the step of the last of them
        with self._guard():
            self._start(config_toml, run_info, chunk_size)

    def _start(self, config_toml: str, run_info: dict | None, chunk_size: int) -> None:
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"softarm {software_versions()['softarm']}")
        self._writer.add_metadata(topics.META_CONFIG, {"toml": str(config_toml)})
        self._writer.add_metadata(topics.META_RUN, run_metadata(run_info))

        fds = build_file_descriptor_set(CompressedImage).SerializeToString()
        image_schema = self._writer.register_schema(
            CompressedImage.DESCRIPTOR.full_name, "protobuf", fds)
        self._camera_channels = tuple(
            self._writer.register_channel(topic, "protobuf", image_schema)
            for topic in topics.CAMERA_TOPICS)
        self._json_channels: dict[type, int] = {}
        for cls, topic in JSON_TOPICS.items():
            schema = codec.json_schema(cls)
            sid = self._writer.register_schema(schema["title"], "jsonschema",
                                               codec.dumps(schema))
            self._json_channels[cls] = self._writer.register_channel(topic, "json", sid)
        # The header and metadata reach the disk now; channels follow with the first chunk.
        self._writer.flush()

    # ------------------------------------------------------------------ EventSink

    def emit(self, event: ev.Event) -> None:
        """Record one event. Blocks for PNG encoding (~0.3 ms a frame) and, after a
        StepSummary, for the chunk's zstd compression and the write."""
        if self._failed is not None:
            raise self._failed
        if self._closed:
            raise RecordingError(f"recording {self.path} is closed; no more events can be written")
        cls = type(event)
        if cls not in self._json_channels and cls not in (ev.Observation, ev.NetworkSnapshot):
            raise RecordingError(f"cannot record a {cls.__name__}; recordable events are "
                                 "those of softarm_cli.record.events")
        with self._guard():
            if cls is ev.Observation:
                self._observation(event)
            elif cls is ev.NetworkSnapshot:
                self._snapshot(event)
            else:
                self._json(event)
                if cls is ev.StepSummary or cls is ev.GraspTrial:
                    self._writer.flush()
                    self.steps_written += 1
                    self.last_step = int(event.step)

    def flush(self) -> None:
        """Close the chunk in progress and flush the file (blocks). Everything emitted so
        far survives a killed process."""
        if not self._closed and self._failed is None:
            with self._guard():
                self._writer.flush()

    @property
    def failed(self) -> bool:
        """True once a write failed (disk full, ...): the file then ends where it failed."""
        return self._failed is not None

    def close(self) -> None:
        """Write the summary and index and close the file (blocks). Idempotent. After a
        failed write only the file is closed: what reached the disk stays readable."""
        if self._closed:
            return
        self._closed = True
        if self._failed is not None:
            self._close_file_quietly()
            return
        try:
            with self._guard():
                self._writer.finish()
                self._file.close()
        finally:
            self._close_file_quietly()

    def _close_file_quietly(self) -> None:
        try:
            self._file.close()
        except OSError:
            pass  # the buffered tail could not be written either; the file ends before it

    @contextmanager
    def _guard(self):
        """Turn an OSError of the file (disk full, ...) into one RecordingError that says
        up to which step the file is readable; every later write raises the same."""
        try:
            yield
        except OSError as exc:
            if self.last_step is None:
                kept = "it holds no complete learning step"
            else:
                kept = f"it is readable up to step {self.last_step}"
            self._failed = RecordingError(
                f"{output.os_error_line(exc, self.path, 'the recording')}; the recording "
                f"{self.path} stops there: {kept}")
            raise self._failed from None

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ internals

    def _next_sequence(self) -> int:
        # One counter over all channels and attachments: it is the emit order, which
        # breaks log_time ties on reading and links frames to their observation.
        seq = self._sequence
        self._sequence += 1
        return seq

    def _add(self, channel: int, log_time: int, data: bytes) -> int:
        seq = self._next_sequence()
        self._writer.add_message(channel, log_time=log_time, data=data,
                                 publish_time=log_time, sequence=seq)
        return seq

    def _json(self, event, **extra) -> None:
        payload = codec.dumps(codec.event_json(event, **extra))
        self._add(self._json_channels[type(event)], _log_time(event.t_s), payload)

    def _observation(self, obs: ev.Observation) -> None:
        if len(obs.frames) > len(topics.CAMERA_TOPICS):
            raise RecordingError(f"an observation has {len(obs.frames)} frames; at most "
                                 f"{len(topics.CAMERA_TOPICS)} cameras are recorded")
        log_time = _log_time(obs.t_s)
        # Encode (and validate) everything before writing anything.
        lights = codec.event_json(obs)
        pngs = [codec.encode_png(f) for f in obs.frames]
        stamp = Timestamp(seconds=log_time // 1_000_000_000, nanos=log_time % 1_000_000_000)
        seqs = []
        for i, png in enumerate(pngs):
            msg = CompressedImage(timestamp=stamp, frame_id=CAMERA_FRAME_IDS[i], data=png,
                                  format="png")
            seqs.append(self._add(self._camera_channels[i], log_time, msg.SerializeToString()))
        lights["frame_sequence"] = seqs
        self._add(self._json_channels[ev.Observation], log_time, codec.dumps(lights))

    def _snapshot(self, snap: ev.NetworkSnapshot) -> None:
        log_time = _log_time(snap.t_s)
        seq = self._next_sequence()
        data = codec.encode_snapshot(snap, seq)
        name = (topics.FINAL_SNAPSHOT if snap.final
                else f"{topics.SNAPSHOT_ATTACHMENT_PREFIX}{int(snap.step):06d}.npz")
        # Flush before: attachments bypass the chunk, and the file should hold events in
        # emit order (a cut-off file then loses a suffix, never a middle). Flush after: a
        # snapshot is what a resumed run needs most. Both are rare and cheap.
        self._writer.flush()
        self._writer.add_attachment(create_time=time.time_ns(), log_time=log_time, name=name,
                                    media_type=SNAPSHOT_MEDIA_TYPE, data=data)
        self._writer.flush()

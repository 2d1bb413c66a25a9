"""The MCAP recorder: an EventSink that writes one run into one MCAP file.

Layout (docs/recording.md has the details): camera frames on one topic per camera, as
``foxglove.CompressedVideo`` (protobuf, H.264 Annex B, one access unit per observation,
an IDR keyframe at the first observation of every learning step; ``frames = "video"``,
the default) or ``foxglove.CompressedImage`` (PNG, lossless; ``frames = "png"``); every
other event type on its own JSON channel with a JSON Schema; the config and run
information as metadata records; network snapshots as npz attachments. Chunked and
zstd-compressed; every message's log_time and publish_time are the arm's clock
(``int(t_s * 1e9)`` ns).

Writer thread: ``emit`` checks an event and turns it into JSON-ready values at once (so
an event that cannot be recorded is refused on the caller's thread, and the recorder
stays usable), then hands it to the recorder's own thread, which serialises the JSON,
encodes the frames (H.264 through PyAV, or PNG through OpenCV), adds the messages and
compresses and writes the chunks (libx264, OpenCV, zstd and the file write release the
GIL, so this runs beside the session's physics on the second core). One FIFO queue in emit order, and the sequence numbers
are given at emit: the file is the same as if it had been written on the caller's
thread. The queue holds at most
``queue_events`` events; ``emit`` blocks while it is full, so a writer slower than
the session slows the session down instead of filling memory.

Durability: the recorder calls ``Writer.flush()`` (which closes the chunk in progress
and flushes the file object) after every StepSummary (and every grasp demo trial's
GraspTrial), and after each observation's frames (most of the bytes: their chunk is
compressed beside the next move instead of in the step's closing flush), and ``emit(StepSummary)`` returns only when that flush is done, so a
process that is killed loses at most the learning step in progress; ``open_recording``
reads such a file back through its
non-seeking fallback. ``flush()`` and snapshots wait the same way; ``close()`` writes
everything still queued, then the summary. It does not fsync: a killed process keeps
what reached the OS, only a power cut can lose more. A write that fails (the disk is
full) makes one RecordingError saying up to which step the file is readable; it is
raised on the caller's thread by the next ``emit``, ``flush`` or ``close`` (at the
latest by the step's StepSummary), and the recorder writes nothing more: the file ends
with the last complete chunk (plus perhaps a partial record the reader drops), which
is what a killed process leaves too.

The file is created with O_EXCL (``softarm_cli.output``): a recording is never
overwritten, and of two processes given the same name only one can write it.

Events are kept by reference until written: a caller must not change an emitted
event's frames in place (the arms and cameras hand out a new array per frame). Not
thread-safe for callers: one session emits from one thread.
"""

from __future__ import annotations

import datetime as _dt
import functools
import importlib.metadata
import platform
import queue
import shlex
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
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
    ev.Measurement: topics.MEASUREMENT,
}

SNAPSHOT_MEDIA_TYPE = "application/x-npz"
CAMERA_FRAME_IDS = ("camera1", "camera2")
FRAME_MODES = ("video", "png", "none")  # record.frames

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


_CLOSE = object()  # the writer thread's last job: finish the file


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
    ``frames``: how camera frames are stored (``record.frames``): "video" (H.264 per
    camera, ``foxglove.CompressedVideo``; grey (H, W) frames of a fixed size per camera),
    "png" (lossless ``foxglove.CompressedImage``) or "none": an observation then keeps
    its lights, u and settling, with an empty ``frame_sequence``, and reads back with no
    frames. ``video_options``: keyword arguments of ``codec.VideoEncoder`` (crf, preset,
    gop, threads), for benchmarks.
    ``queue_events``: events accepted but not yet written, at most (>= 1).
    """

    def __init__(self, path, config_toml: str, run_info: dict | None = None, *,
                 file: BinaryIO | None = None, chunk_size: int = 1024 * 1024,
                 frames: str = "video", queue_events: int = 32,
                 video_options: dict | None = None) -> None:
        if int(queue_events) < 1:
            raise ValueError(f"queue_events must be >= 1, got {queue_events!r}")
        if frames not in FRAME_MODES:
            raise ValueError(f"frames must be one of {', '.join(FRAME_MODES)}, got {frames!r}")
        self.path = Path(path)
        self.frames = frames
        self.camera_frames = frames != "none"
        self._video_options = dict(video_options or {})
        # per camera, made at its first frame (on the caller's thread: the size is checked
        # there) and then used on the writer thread only
        self._encoders: list = [None] * len(topics.CAMERA_TOPICS)
        self._video_step: int | None = None  # the step of the last observation encoded
        if file is None:
            output.prepare_folder(self.path, "the recording")
            file = output.create_exclusive(
                self.path, "the recording",
                hint="recordings are never overwritten; choose another name (--out)")
        self._file = file
        self._closed = False
        self._failed: RecordingError | None = None  # set by whichever thread hit it
        self._reported = False  # the failure has been raised to the caller
        self._sequence = 0
        self.steps_written = 0  # StepSummaries (GraspTrials) whose chunk reached the OS
        self.last_step: int | None = None  # the step of the last of them
        self.busy_s = 0.0  # wall seconds the writer thread spent writing (for benchmarks)
        try:
            with self._guard():
                self._start(config_toml, run_info, chunk_size)
        except RecordingError:
            self._close_file_quietly()
            raise
        self._queue: queue.Queue = queue.Queue(maxsize=int(queue_events))
        # a daemon: a process that ends without close() must not hang on it; what it
        # had flushed (every complete step) is on disk already
        self._thread = threading.Thread(target=self._run, name="softarm-recorder",
                                        daemon=True)
        self._thread.start()

    def _start(self, config_toml: str, run_info: dict | None, chunk_size: int) -> None:
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"softarm {software_versions()['softarm']}")
        self._writer.add_metadata(topics.META_CONFIG, {"toml": str(config_toml)})
        self._writer.add_metadata(topics.META_RUN, run_metadata(run_info))

        msg = CompressedVideo if self.frames == "video" else CompressedImage
        fds = build_file_descriptor_set(msg).SerializeToString()
        self._camera_schema = self._writer.register_schema(
            msg.DESCRIPTOR.full_name, "protobuf", fds)
        # video: each camera's channel is registered at its first frame, with the frames'
        # size in its metadata (the stream pads odd sizes); png, none: now, as always
        self._camera_channels: list[int | None] = [
            None if self.frames == "video" else
            self._writer.register_channel(topic, "protobuf", self._camera_schema)
            for topic in topics.CAMERA_TOPICS]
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
        """Record one event. Blocks for the checks and the JSON encoding (well under a
        millisecond), while the queue is full, and after a StepSummary or a
        NetworkSnapshot until it and everything before it is written and flushed."""
        self._raise_failure()
        if self._closed:
            raise RecordingError(f"recording {self.path} is closed; no more events can be written")
        cls = type(event)
        if cls not in self._json_channels and cls not in (ev.Observation, ev.NetworkSnapshot):
            raise RecordingError(f"cannot record a {cls.__name__}; recordable events are "
                                 "those of softarm_cli.record.events")
        if cls is ev.Observation:
            self._submit(self._observation(event))
        elif cls is ev.NetworkSnapshot:
            self._submit(self._snapshot(event), wait=True)
        elif cls is ev.StepSummary or cls is ev.GraspTrial:
            self._submit(functools.partial(self._step_done, self._json(event), int(event.step)),
                         wait=True)
        else:
            self._submit(self._json(event))

    def flush(self) -> None:
        """Write everything emitted so far, close the chunk in progress and flush the
        file (blocks). Everything emitted so far then survives a killed process."""
        if self._closed:
            return
        if self._failed is None:
            self._submit(self._writer.flush, wait=True)
        self._raise_failure(new_only=True)

    @property
    def failed(self) -> bool:
        """True once a write failed (disk full, ...): the file then ends where it failed."""
        return self._failed is not None

    @property
    def backlog(self) -> int:
        """Events handed to the writer thread and not yet taken up by it (<= queue_events)."""
        return self._queue.qsize()

    def close(self) -> None:
        """Write what is still queued, then the summary and index, and close the file
        (blocks). Idempotent. After a failed write only the file is closed: what reached
        the disk stays readable; a failure not raised yet is raised here."""
        if self._closed:
            return
        self._closed = True
        self._submit(_CLOSE, wait=True)
        self._thread.join()

    def _close_file_quietly(self) -> None:
        try:
            self._file.close()
        except OSError:
            pass  # the buffered tail could not be written either; the file ends before it

    @contextmanager
    def _guard(self, writer_thread: bool = False):
        """Turn an OSError of the file (disk full, ...) into one RecordingError that says
        up to which step the file is readable; every later write raises the same. On
        the writer thread anything else that stops a job is turned into it too: nothing
        else there would report it."""
        catch = Exception if writer_thread else OSError
        try:
            yield
        except catch as exc:
            if isinstance(exc, OSError):
                what = output.os_error_line(exc, self.path, "the recording")
            elif isinstance(exc, RecordingError):
                what = str(exc)
            else:
                what = f"writing the recording failed ({type(exc).__name__}: {exc})"
            if self.last_step is None:
                kept = "it holds no complete learning step"
            else:
                kept = f"it is readable up to step {self.last_step}"
            self._failed = RecordingError(
                f"{what}; the recording {self.path} stops there: {kept}")
            raise self._failed from None

    def _raise_failure(self, new_only: bool = False) -> None:
        """Raise the writer's failure (with ``new_only``: unless it was raised before)."""
        if self._failed is not None and not (new_only and self._reported):
            self._reported = True
            raise self._failed

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ the writer thread

    def _submit(self, job, wait: bool = False) -> None:
        """Queue ``job`` (a callable run on the writer thread, or _CLOSE); with ``wait``
        block until it has run, then raise a failure it (or anything before it) met and
        that was not raised yet."""
        done = threading.Event() if wait else None
        while True:
            try:
                self._queue.put((job, done), timeout=0.5)
                break
            except queue.Full:
                if not self._thread.is_alive():  # only at interpreter shutdown
                    raise RecordingError(f"the writer of recording {self.path} has stopped") \
                        from None
        if done is not None:
            done.wait()
            self._raise_failure(new_only=True)

    def _run(self) -> None:
        """The writer thread: run the queued jobs in order until _CLOSE. After a failure
        the jobs are dropped (the file ends where it failed) but still taken off the
        queue, so the caller never blocks on a full one."""
        while True:
            job, done = self._queue.get()
            try:
                if job is _CLOSE:
                    self._finish()
                    return
                if self._failed is None:
                    t0 = time.perf_counter()
                    with self._guard(writer_thread=True):
                        job()
                    self.busy_s += time.perf_counter() - t0
            except RecordingError:
                pass  # kept in self._failed for the caller's thread
            finally:
                if done is not None:
                    done.set()

    def _finish(self) -> None:
        try:
            if self._failed is None:
                with self._guard(writer_thread=True):
                    self._writer.finish()
                    self._file.close()
        except RecordingError:
            pass
        finally:
            self._close_file_quietly()

    def _step_done(self, write_summary, step: int) -> None:
        write_summary()
        self._writer.flush()
        self.steps_written += 1
        self.last_step = step

    # ------------------------------------------------------------------ internals
    # These run on the caller's thread: they check and encode an event and return the
    # job that writes it.

    def _next_sequence(self) -> int:
        # One counter over all channels and attachments: it is the emit order, which
        # breaks log_time ties on reading and links frames to their observation.
        seq = self._sequence
        self._sequence += 1
        return seq

    def _message(self, channel: int, log_time: int, obj: dict):
        """The job that writes the JSON message ``obj``: checked and made JSON-ready here
        (``codec.event_json``), serialised on the writer thread (``json.dumps`` of a
        JSON-ready dict cannot fail; the neural map's ~1600 numbers take milliseconds)."""
        return functools.partial(self._write_json, channel, log_time, obj,
                                 self._next_sequence())

    def _write_json(self, channel: int, log_time: int, obj: dict, sequence: int) -> None:
        self._writer.add_message(channel, log_time=log_time, data=codec.dumps(obj),
                                 publish_time=log_time, sequence=sequence)

    def _json(self, event, **extra):
        return self._message(self._json_channels[type(event)], _log_time(event.t_s),
                             codec.event_json(event, **extra))

    def _observation(self, obs: ev.Observation):
        if len(obs.frames) > len(topics.CAMERA_TOPICS):
            raise RecordingError(f"an observation has {len(obs.frames)} frames; at most "
                                 f"{len(topics.CAMERA_TOPICS)} cameras are recorded")
        log_time = _log_time(obs.t_s)
        # Check everything before anything is queued.
        lights = codec.event_json(obs)
        frames = ([codec.check_frame(f) for f in obs.frames] if self.camera_frames
                  else [])
        if self.frames == "video":
            for i, f in enumerate(frames):
                if self._encoders[i] is None:
                    if f.ndim != 2:
                        raise RecordingError(
                            f"camera {i + 1}: record.frames = \"video\" stores grey (H, W) "
                            f"frames, got {f.shape}; use record.frames = \"png\"")
                    self._encoders[i] = codec.VideoEncoder(f.shape[1], f.shape[0],
                                                           **self._video_options)
                enc = self._encoders[i]
                if f.shape != (enc.height, enc.width):
                    raise RecordingError(
                        f"camera {i + 1}: a {f.shape[1]}x{f.shape[0]} frame after "
                        f"{enc.width}x{enc.height} ones; a video keeps one size per camera")
        # a keyframe at each step's first observation: a reader (or a killed run's file)
        # can start decoding at any step
        keyframe = obs.step != self._video_step
        self._video_step = obs.step
        seqs = [self._sequence + i for i in range(len(frames))]
        lights["frame_sequence"] = seqs
        self._sequence += len(frames)
        write_lights = self._message(self._json_channels[ev.Observation], log_time, lights)
        stamp = (log_time // 1_000_000_000, log_time % 1_000_000_000)
        return functools.partial(self._write_observation, frames, seqs, log_time, stamp,
                                 write_lights, keyframe)

    def _camera_channel(self, i: int, frame) -> int:
        if self._camera_channels[i] is None:
            meta = {topics.CAMERA_WIDTH_KEY: str(frame.shape[1]),
                    topics.CAMERA_HEIGHT_KEY: str(frame.shape[0])}
            self._camera_channels[i] = self._writer.register_channel(
                topics.CAMERA_TOPICS[i], "protobuf", self._camera_schema, metadata=meta)
        return self._camera_channels[i]

    def _write_observation(self, frames, seqs, log_time: int, stamp, write_lights,
                           keyframe: bool) -> None:
        for i, (frame, seq) in enumerate(zip(frames, seqs)):
            ts = Timestamp(seconds=stamp[0], nanos=stamp[1])
            if self.frames == "video":
                msg = CompressedVideo(timestamp=ts, frame_id=CAMERA_FRAME_IDS[i],
                                      data=self._encoders[i].encode(frame, keyframe),
                                      format=codec.VIDEO_FORMAT)
            else:
                msg = CompressedImage(timestamp=ts, frame_id=CAMERA_FRAME_IDS[i],
                                      data=codec.encode_png(frame), format="png")
            self._writer.add_message(self._camera_channel(i, frame), log_time=log_time,
                                     data=msg.SerializeToString(), publish_time=log_time,
                                     sequence=seq)
        write_lights()
        if frames:
            # the frames are ~97 % of the bytes: compressing their chunk now, beside the
            # next move's physics, leaves the step's closing flush only its small tail
            self._writer.flush()

    def _snapshot(self, snap: ev.NetworkSnapshot):
        log_time = _log_time(snap.t_s)
        data = codec.encode_snapshot(snap, self._sequence)
        self._next_sequence()
        name = (topics.FINAL_SNAPSHOT if snap.final
                else f"{topics.SNAPSHOT_ATTACHMENT_PREFIX}{int(snap.step):06d}.npz")
        return functools.partial(self._write_snapshot, log_time, name, data, time.time_ns())

    def _write_snapshot(self, log_time: int, name: str, data: bytes, created_ns: int) -> None:
        # Flush before: attachments bypass the chunk, and the file should hold events in
        # emit order (a cut-off file then loses a suffix, never a middle). Flush after: a
        # snapshot is what a resumed run needs most. Both are rare and cheap.
        self._writer.flush()
        self._writer.add_attachment(create_time=created_ns, log_time=log_time, name=name,
                                    media_type=SNAPSHOT_MEDIA_TYPE, data=data)
        self._writer.flush()

"""Reading a softarm MCAP recording back into the events of ``events.py``.

``open_recording(path)`` checks the file and reads its index; ``Recording.events()``
then streams the events in log-time order (the arm's clock; ties keep the order in
which they were emitted), rebuilt into the same dataclasses the session emitted.

A finished file is read through its summary (``mcap.reader.SeekingReader``), whose
chunk index says where each chunk is and which channels and time range it holds. A file
without a summary -- the process was killed, or the copy was taken while it was still
being written -- or whose footer or summary is damaged (checked against the footer's
summary CRC) is read by the non-seeking fallback: one linear pass over its records
(``mcap.stream_reader.StreamReader``, the parser under ``NonSeekingReader``) that stops
cleanly at the first incomplete record and keeps everything before it. Only complete
chunks hold messages, and the recorder closes a chunk after every learning step, so
such a file yields every learning step up to the last one that finished. The linear
pass notes each chunk's offset, channels and time range itself.

Either way the messages then come from one walk over the chunks in file order, merged
by log time with a heap that holds only the chunks that can still overlap (with a
monotonic clock, one chunk at a time), so the file's frames are never all in memory
(``NonSeekingReader.iter_messages`` with ``log_time_order=True`` would load the whole
file). The order is mcap's own -- (log time, chunk offset, place in the chunk) -- but
keyed by plain tuples: ``SeekingReader.iter_messages`` compares its queue entries in
Python and spent about a quarter of a replay's reading time doing so.

Camera frames: ``foxglove.CompressedImage`` (PNG) messages decode one by one;
``foxglove.CompressedVideo`` (H.264) ones through one decoder per camera, in file
order, from the first keyframe. A damaged chunk is a gap in that stream: the decoder
restarts at the next keyframe (the first observation of the next learning step, at the
latest) and the observations in between are skipped with the other incomplete ones.

Opening reads the file's index (or, when truncated, scans it once, decompressing the
chunks); ``events()`` blocks while it reads and decodes each chunk.
"""

from __future__ import annotations

import heapq
import itertools
import json
import math
import struct
import time
import tomllib
import zipfile
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import zstandard
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from mcap.exceptions import McapError, RecordLengthLimitExceeded
from mcap.reader import SeekingReader
from mcap.records import (Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata,
                          Schema)
from mcap.stream_reader import MAGIC_SIZE, CRCValidationError, StreamReader, breakup_chunk

from softarm_cli.errors import RecordingError, UsageError
from softarm_cli.record import codec, topics
from softarm_cli.record import events as ev

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD_SIZE = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc

# What a cut-off record raises inside the mcap parser.
_CUT_ERRORS = (McapError, struct.error, EOFError, ValueError, UnicodeDecodeError,
               zstandard.ZstdError)
# What a damaged record raises: the above (a CRC mismatch is a ValueError), a length
# field that points elsewhere, an npz whose zip is broken.
_DAMAGE_ERRORS = (*_CUT_ERRORS, RecordingError, KeyError, zipfile.BadZipFile, zlib.error,
                  OSError)
# A file changed this recently may still be growing (its writer flushes every step).
_STILL_WRITING_S = 60.0


def _damage_reason(exc: BaseException) -> str:
    if isinstance(exc, CRCValidationError):
        return "CRC mismatch"
    if isinstance(exc, zstandard.ZstdError):
        return "does not decompress"
    if isinstance(exc, (RecordLengthLimitExceeded, _LengthMismatch)):
        return "bad length field"
    if isinstance(exc, zipfile.BadZipFile):
        return "not a readable npz"
    return type(exc).__name__


class _LengthMismatch(McapError):
    """A record's length field disagrees with the file's index."""


def _step_span(steps: list[int]) -> str:
    return f"step {steps[0]}" if len(steps) == 1 else f"steps {steps[0]}-{steps[-1]}"

# Event type -> the topics it is rebuilt from (NetworkSnapshot: attachments, no topic).
EVENT_TOPICS: dict[type, tuple[str, ...]] = {
    ev.Target: (topics.TARGET,),
    ev.Move: (topics.MOVE,),
    ev.PressureCommandEvent: (topics.PRESSURE_COMMAND,),
    ev.Observation: (topics.LIGHTS, *topics.CAMERA_TOPICS),
    ev.GroundTruthEvent: (topics.GROUND_TRUTH,),
    ev.StepSummary: (topics.STEP,),
    ev.NeuralMapEvent: (topics.NEURAL_MAP,),
    ev.Note: (topics.NOTE,),
    ev.CylinderDetection: (topics.CYLINDER,),
    ev.CylinderTruth: (topics.CYLINDER_TRUTH,),
    ev.GripperCommand: (topics.GRIPPER,),
    ev.GraspTrial: (topics.GRASP_TRIAL,),
    ev.Measurement: (topics.MEASUREMENT,),
    ev.NetworkSnapshot: (),
}
_VIDEO_SCHEMA = CompressedVideo.DESCRIPTOR.full_name
_GAP = ""  # the topic of the marker a damaged chunk leaves in the message stream
_TOPIC_EVENT = {t: cls for cls, ts in EVENT_TOPICS.items() for t in ts
                if t not in topics.CAMERA_TOPICS}
ALL_EVENT_TYPES = tuple(EVENT_TOPICS)


@dataclass(frozen=True)
class _ChunkRef:
    offset: int  # file offset of the Chunk record (its opcode byte)
    start_ns: int
    end_ns: int
    channels: frozenset[int] | None = None  # channel ids of its messages; None: unknown
    length: int | None = None  # bytes of the whole record (from the index); None: unknown


@dataclass(frozen=True)
class _AttachmentRef:
    offset: int  # file offset of the Attachment record
    name: str
    media_type: str
    log_time: int


def _step_of(data: bytes) -> int | None:
    """The step of a StepSummary message (None when it does not parse)."""
    try:
        return int(json.loads(data)["step"])
    except (ValueError, KeyError, TypeError):
        return None


def _is_final_name(name: str) -> bool:
    return name == topics.FINAL_SNAPSHOT


def _is_snapshot_name(name: str) -> bool:
    return name == topics.FINAL_SNAPSHOT or (
        name.startswith(topics.SNAPSHOT_ATTACHMENT_PREFIX) and name.endswith(".npz"))


def open_recording(path) -> Recording:
    """Open a softarm recording for reading (blocks while it reads the index, or scans a
    truncated file once). Raises RecordingError with one line when the file is missing,
    is not MCAP, or holds no readable message."""
    return Recording(path)


class Recording:
    """One recording, opened by ``open_recording``.

    Attributes: ``path``; ``metadata`` (record name -> {key: value}, all strings);
    ``truncated`` (no summary: the file was cut off and read by the linear fallback);
    ``warnings`` (one-line messages for a person: truncation, incomplete observations,
    snapshot fallbacks; the CLI shows them); ``message_counts`` (topic -> messages).
    """

    def __init__(self, path) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncated = False
        self._channels: dict[int, Channel] = {}
        self._schema_names: dict[int, str] = {}  # schema id -> name (foxglove.Compressed...)
        self._chunks: list[_ChunkRef] = []
        self._attachments: list[_AttachmentRef] = []
        self._snapshot_cache: list[tuple[int, int, int, bool, _AttachmentRef]] | None = None
        self._damaged_snapshots: list[str] = []  # attachment names that did not read back
        self.message_counts: dict[str, int] = {}
        self._summary_problem: str | None = None  # a closed file's unusable summary: why

        if not self.path.exists():
            raise RecordingError(f"recording {self.path} does not exist")
        if not self.path.is_file():
            raise RecordingError(f"recording {self.path} is not a file")
        size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            head = f.read(MAGIC_SIZE)
            if not head:
                raise RecordingError(f"recording {self.path} is empty, not an MCAP file")
            if head != MCAP_MAGIC:
                raise RecordingError(f"{self.path} is not an MCAP file (bad magic bytes); "
                                     "recordings are .mcap files written by softarm")
            summary = self._read_summary(f, size)
            if summary is not None:
                try:
                    self._load_indexed(f, summary)
                except _DAMAGE_ERRORS as exc:  # an index that points at damaged records
                    self._summary_problem = (f"its index does not read back "
                                             f"({_damage_reason(exc)})")
                    summary = None
            if summary is None:
                self._reset_index()
                self._scan(f, size)
        if sum(self.message_counts.values()) == 0:
            raise RecordingError(f"{self.path} has no readable messages "
                                 "(it was cut off before the first learning step was written)")

    def __repr__(self) -> str:
        return (f"Recording({str(self.path)!r}, messages={sum(self.message_counts.values())}, "
                f"truncated={self.truncated})")

    # ---------------------------------------------------------------- properties

    @property
    def config_toml(self) -> str:
        """The complete config of the run (TOML text)."""
        rec = self.metadata.get(topics.META_CONFIG)
        if rec is None or "toml" not in rec:
            raise RecordingError(f"{self.path} has no config record ({topics.META_CONFIG!r} "
                                 "metadata); it was not written by softarm")
        if not rec["toml"].strip():
            # the defaults would silently stand in for a config nobody can know
            raise RecordingError(f"{self.path}: its config record ({topics.META_CONFIG!r} "
                                 "metadata) is empty; the run's config is unknown, so it "
                                 "cannot be evaluated or resumed")
        return rec["toml"]

    @property
    def frames(self) -> str:
        """How the camera frames are stored: "video" (H.264), "png", or "none" (no camera
        message)."""
        kinds = {self._camera_kind(cid) for cid, ch in self._channels.items()
                 if ch.topic in topics.CAMERA_TOPICS and self.message_counts.get(ch.topic)}
        return "video" if "video" in kinds else "png" if kinds else "none"

    def _camera_kind(self, channel_id: int) -> str:
        ch = self._channels[channel_id]
        return "video" if self._schema_names.get(ch.schema_id) == _VIDEO_SCHEMA else "png"

    @property
    def run_info(self) -> dict[str, str]:
        """Command line, seed, software versions and start time of the run ({} if absent)."""
        return dict(self.metadata.get(topics.META_RUN, {}))

    # ---------------------------------------------------------------- events

    def events(self, kinds: Iterable[type] | None = None, *,
               encoded_frames: bool = False) -> Iterator[ev.Event]:
        """The recorded events in log-time order, rebuilt into the events.py dataclasses.

        ``kinds``: only these event types (e.g. ``(Move, StepSummary)``). Unless
        Observation is asked for, camera messages are skipped and no PNG is decoded
        (their chunks are still decompressed), which makes such a pass ~7-10x faster.

        ``encoded_frames``: when True, an Observation's ``frames`` are the bytes of its
        camera messages (the ``data`` of each ``foxglove.CompressedImage`` or
        ``foxglove.CompressedVideo``, one per camera, as recorded: PNG files, or H.264
        Annex B access units) instead of decoded uint8 (H, W) arrays; nothing is
        decoded. For passing frames on as they are (``softarm replay`` logs PNG to Rerun
        as ``EncodedImage`` and H.264 as ``VideoStream`` samples); ``codec.decode_png``
        turns a PNG into the array, a ``codec.VideoDecoder`` fed every access unit from a
        keyframe on the video's frames. Everything else about the events is the same.
        Blocks per chunk.
        """
        wanted = ALL_EVENT_TYPES if kinds is None else tuple(kinds)
        for k in wanted:
            if k not in EVENT_TOPICS:
                raise UsageError(f"cannot read events of type {k!r}; the kinds are "
                                 + ", ".join(c.__name__ for c in ALL_EVENT_TYPES))
        want_topics = {t for k in wanted for t in EVENT_TOPICS[k]}
        stream = self._messages(want_topics)
        if ev.NetworkSnapshot in wanted:
            stream = heapq.merge(
                ((m.log_time, m.sequence, 0, (topic, m)) for topic, m in stream),
                ((log_time, seq, 1, ref) for log_time, seq, _step, _final, ref
                 in self._snapshot_index()),
                key=lambda item: item[:3])
        else:
            stream = ((0, 0, 0, item) for item in stream)
        yield from self._decode(stream, encoded_frames)

    def _decode(self, stream, encoded_frames: bool = False) -> Iterator[ev.Event]:
        pending_frames: dict[int, tuple[int, bytes]] = {}  # sequence -> (channel, data)
        decoders: dict[int, codec.VideoDecoder | list] = {}  # video channel -> its decoder
        # (encoded reads: the units since its last keyframe)
        synced: set[int] = set()  # video channels whose decoder follows the stream
        incomplete = 0
        for _t, _seq, source, item in stream:
            if source == 1:
                yield self._read_snapshot(item)
                continue
            topic, msg = item
            if topic == _GAP:  # a damaged chunk: every video restarts at a keyframe
                synced.clear()
                continue
            if topic in topics.CAMERA_TOPICS:
                pending_frames[msg.sequence] = (msg.channel_id, msg.data)
                continue
            cls = _TOPIC_EVENT.get(topic)
            if cls is None:
                continue
            obj = json.loads(msg.data)
            if cls is ev.Observation:
                try:
                    images = [pending_frames.pop(s) for s in obj["frame_sequence"]]
                    frames = tuple(self._frame(cid, data, encoded_frames, decoders, synced)
                                   for cid, data in images)
                except (KeyError, RecordingError):
                    incomplete += 1
                    continue
                yield codec.event_from_json(cls, obj, frames=frames)
            else:
                yield codec.event_from_json(cls, obj)
        if incomplete or pending_frames:
            self._warn(f"{self.path}: skipped {incomplete + len(pending_frames)} incomplete "
                       "observation part(s) (camera frame or lights message missing)")

    def _frame(self, cid: int, data: bytes, encoded: bool, decoders: dict, synced: set):
        """One camera message's frame: its PNG or H.264 bytes (``encoded``) or the uint8
        array. KeyError/RecordingError when it cannot be had (video: no keyframe since a
        gap, or it does not decode): the observation is then incomplete."""
        if self._camera_kind(cid) == "png":
            png = CompressedImage.FromString(data).data
            return png if encoded else codec.decode_png(png)
        unit = CompressedVideo.FromString(data).data
        key = codec.is_keyframe(unit)
        meta = self._channels[cid].metadata
        w, h = meta.get(topics.CAMERA_WIDTH_KEY), meta.get(topics.CAMERA_HEIGHT_KEY)
        w, h = (int(w) if w else None), (int(h) if h else None)
        if cid not in synced:
            if not key:
                raise KeyError(cid)  # its reference frames are in the damaged chunk
            synced.add(cid)
            decoders[cid] = [] if encoded else codec.VideoDecoder(w, h)
        if encoded:
            gop = decoders[cid]
            if key:
                gop.clear()
            out = codec.VideoUnit(unit, tuple(gop), w, h)
            gop.append(unit)
            return out
        try:
            return decoders[cid].decode(unit)
        except RecordingError:
            synced.discard(cid)
            raise

    def _warn(self, text: str) -> None:
        if text not in self.warnings:  # events() may run more than once
            self.warnings.append(text)

    def _messages(self, want_topics: set[str]) -> Iterator[tuple[str, Message]]:
        """(topic, Message) of the wanted topics in (log_time, file order)."""
        ids = {cid for cid, ch in self._channels.items() if ch.topic in want_topics}
        if not ids:
            return
        yield from self._chunk_messages(ids)

    def _chunk_messages(self, ids: set[int]) -> Iterator[tuple[str, Message]]:
        # Chunks in file order; a message may leave the heap once no later chunk can
        # start before it. With a monotonic clock that is one chunk of messages at a time.
        # Ties in log time go by file order (the counter), as in mcap's own reader.
        # A chunk that does not read back (CRC mismatch, undecodable, bad length field)
        # is skipped and the rest read; what it held is named in one warning at the end.
        chunks = [c for c in self._chunks if c.channels is None or not c.channels.isdisjoint(ids)]
        later_start = [math.inf] * (len(chunks) + 1)
        for i in range(len(chunks) - 1, -1, -1):
            later_start[i] = min(chunks[i].start_ns, later_start[i + 1])
        step_ids = {cid for cid, ch in self._channels.items() if ch.topic == topics.STEP}
        steps_in: list[list[int] | None] = []  # per chunk: its StepSummary steps; None: damaged
        damage: dict[int, str] = {}
        heap: list = []
        order = itertools.count()
        size = self.path.stat().st_size
        with open(self.path, "rb") as f:
            for i, ref in enumerate(chunks):
                try:
                    records = breakup_chunk(self._read_record(f, ref.offset, Chunk, ref.length,
                                                              size), validate_crc=True)
                except _DAMAGE_ERRORS as exc:
                    damage[i] = _damage_reason(exc)
                    records = ()
                    # a marker where the chunk was: video decoders restart after it
                    heapq.heappush(heap, (ref.start_ns, next(order),
                                          Message(channel_id=-1, log_time=ref.start_ns, data=b"",
                                                  publish_time=ref.start_ns, sequence=-1)))
                steps: list[int] = []
                for rec in records:
                    if isinstance(rec, Message):
                        if rec.channel_id in step_ids:
                            steps.append(_step_of(rec.data))
                        if rec.channel_id in ids:
                            heapq.heappush(heap, (rec.log_time, next(order), rec))
                steps_in.append(None if i in damage else [s for s in steps if s is not None])
                while heap and heap[0][0] <= later_start[i + 1]:
                    _t, _o, rec = heapq.heappop(heap)
                    yield (_GAP if rec.channel_id == -1
                           else self._channels[rec.channel_id].topic), rec
        if damage:
            self._warn(self._damage_warning(chunks, steps_in, damage))

    def _damage_warning(self, chunks: list[_ChunkRef], steps_in: list, damage: dict) -> str:
        """One line naming every skipped chunk: where, why, which steps and topics."""
        parts, lost_topics = [], set()
        for i, why in damage.items():
            before = [s for got in steps_in[:i] if got for s in got]
            after = [s for got in steps_in[i + 1:] if got for s in got]
            prev = max(before) if before else None
            nxt = min(after) if after else None
            if prev is not None and nxt is not None:
                whole = list(range(prev + 1, nxt))
                lost = (_step_span(whole) + f" and part of step {nxt}" if whole
                        else f"part of step {nxt}")
            elif prev is not None:
                lost = f"the steps after {prev}"
            elif nxt is not None:
                lost = f"the steps before {nxt}"
            else:
                lost = "steps unknown"
            parts.append(f"{lost} lost (chunk at byte {chunks[i].offset}: {why})")
            ids = chunks[i].channels
            if ids is None:
                lost_topics.add("unknown topics")
            else:
                lost_topics.update(self._channels[c].topic for c in ids if c in self._channels)
        n = len(damage)
        return (f"{self.path}: skipped {n} damaged chunk{'s' if n > 1 else ''}, read the "
                f"rest: {'; '.join(parts)}; topics {', '.join(sorted(lost_topics))}")

    # ---------------------------------------------------------------- snapshots

    def snapshots(self) -> list[tuple[int, str]]:
        """(step, attachment name) of every network snapshot, in the order written."""
        return [(step, ref.name) for _t, _s, step, _final, ref in self._snapshot_index()]

    def load_snapshot(self, which: str | int = "final") -> ev.NetworkSnapshot:
        """A network snapshot: ``"final"`` (falls back, with a warning naming its step, to
        the last intact periodic one when the run did not finish or the final one is
        damaged), ``"last"`` (the last intact one written) or a step number (the periodic
        snapshot of that step). RecordingError when no intact one is left."""
        index = self._snapshot_index()
        if not index and not self._damaged_snapshots:
            raise RecordingError(f"{self.path} has no network snapshot{self._why_no_snapshot()}")
        if which == "final":
            finals = [e for e in index if e[3]]
            order = finals[-1:] + [e for e in reversed(index) if not e[3]]
        elif which == "last":
            order = list(reversed(index))
        elif isinstance(which, int) and not isinstance(which, bool):
            at = [e for e in index if e[2] == which]
            if not at:
                steps = ", ".join(str(e[2]) for e in index) or "none"
                raise RecordingError(f"{self.path} has no network snapshot at step {which}; "
                                     f"it has intact ones at steps {steps}")
            order = [e for e in reversed(at) if not e[3]] + [e for e in reversed(at) if e[3]]
        else:
            raise UsageError(f"snapshot {which!r} is not valid; use 'final', 'last' or a "
                             "step number")
        for n, entry in enumerate(order):
            try:
                snap = self._read_snapshot(entry[4])
            except _DAMAGE_ERRORS as exc:
                self._snapshot_damaged(entry[4].name, exc)
                continue
            if which == "final" and not entry[3]:
                final_lost = any(_is_final_name(x) for x in self._damaged_snapshots)
                why = ("its final network snapshot is damaged" if final_lost
                       else "it has no final network snapshot (the run did not finish)")
                self._warn(f"{self.path}: {why}; using the last intact periodic one, "
                           f"saved at step {entry[2]}")
            elif n and which == "last":
                self._warn(f"{self.path}: the last network snapshot is damaged; using the "
                           f"last intact one (step {entry[2]})")
            return snap
        damaged = (f" ({len(self._damaged_snapshots)} damaged: "
                   f"{', '.join(self._damaged_snapshots)})" if self._damaged_snapshots else "")
        raise RecordingError(f"{self.path} has no intact network snapshot{damaged}")

    def _why_no_snapshot(self) -> str:
        """Why a run has none: it ended before its first periodic snapshot (the recorded
        run.snapshot_every) without the final one, i.e. it was killed."""
        steps = self.message_counts.get(topics.STEP, 0)
        try:
            every = tomllib.loads(self.config_toml).get("run", {}).get("snapshot_every")
        except (RecordingError, tomllib.TOMLDecodeError, AttributeError):
            every = None
        if every is None:
            return ""
        return (f": the run recorded {steps} learning step{'s' if steps != 1 else ''} and "
                f"ended before its first periodic snapshot (run.snapshot_every = {every}) "
                "without a final one (it was killed); a run with a smaller "
                "run.snapshot_every keeps snapshots sooner")

    def _snapshot_damaged(self, name: str, exc: BaseException) -> None:
        if name not in self._damaged_snapshots:
            self._damaged_snapshots.append(name)
        self._warn(f"{self.path}: the network snapshot {name} is damaged "
                   f"({_damage_reason(exc)}); skipped it")

    def _snapshot_index(self):
        """[(log_time, sequence, step, final, ref)] of the intact-looking snapshot
        attachments, sorted; damaged ones are skipped with a warning."""
        if self._snapshot_cache is None:
            entries = []
            with open(self.path, "rb") as f:
                for ref in self._attachments:
                    if not _is_snapshot_name(ref.name):
                        continue
                    try:
                        meta = codec.snapshot_meta(self._read_attachment(f, ref).data)
                        entry = (ref.log_time, int(meta["sequence"]), int(meta["step"]),
                                 bool(meta["final"]), ref)
                    except _DAMAGE_ERRORS as exc:
                        self._snapshot_damaged(ref.name, exc)
                        continue
                    entries.append(entry)
            entries.sort(key=lambda e: e[:2])
            self._snapshot_cache = entries
        return self._snapshot_cache

    def _read_snapshot(self, ref: _AttachmentRef) -> ev.NetworkSnapshot:
        with open(self.path, "rb") as f:
            return codec.decode_snapshot(self._read_attachment(f, ref).data)

    def _read_attachment(self, f, ref: _AttachmentRef) -> Attachment:
        """The attachment at ``ref``, its CRC checked (when the writer stored one)."""
        f.seek(ref.offset)
        head = f.read(9)
        if len(head) < 9 or head[0] != 0x09:
            raise _LengthMismatch(f"no attachment record at byte {ref.offset}")
        length = struct.unpack("<Q", head[1:])[0]
        body = f.read(length) if length <= self.path.stat().st_size else b""
        if len(body) != length or length < 4:
            raise _LengthMismatch(f"the attachment at byte {ref.offset} runs past the file")
        stored = struct.unpack("<I", body[-4:])[0]
        if stored and zlib.crc32(body[:-4]) != stored:
            raise CRCValidationError(stored, zlib.crc32(body[:-4]), None)
        return self._read_record(f, ref.offset, Attachment)

    # ---------------------------------------------------------------- opening

    @staticmethod
    def _read_record(f, offset: int, kind: type, length: int | None = None,
                     size: int | None = None):
        """The record at ``offset``; ``length`` (from the index) is checked against the
        record's own length field, and no record may claim more than ``size`` bytes."""
        f.seek(offset)
        if length is not None:
            head = f.read(9)
            if len(head) < 9 or struct.unpack("<Q", head[1:])[0] != length - 9:
                raise _LengthMismatch(f"the record at byte {offset} does not have the "
                                      f"length the index gives ({length} bytes)")
            f.seek(offset)
        record = next(StreamReader(f, skip_magic=True, emit_chunks=True,
                                   record_size_limit=size).records)
        if not isinstance(record, kind):
            raise RecordingError(f"expected a {kind.__name__} record at byte {offset}, "
                                 f"found {type(record).__name__}; the file is damaged")
        return record

    def _read_summary(self, f, size: int):
        """The file's summary, or None when it has none: cut off (no closing magic:
        ``truncated``), written without one, or damaged. A file that ends as a closed
        one does (footer and magic) but whose footer or summary does not check out
        (record framing, where it points, the footer's summary CRC, parsing) is read by
        the linear pass instead; ``_summary_problem`` says why, for its warning."""
        if size < 2 * MAGIC_SIZE + _FOOTER_RECORD_SIZE:
            self.truncated = True
            return None
        footer_at = size - MAGIC_SIZE - _FOOTER_RECORD_SIZE
        f.seek(footer_at)
        tail = f.read()
        opcode, length, start, _offsets, crc = struct.unpack("<BQQQI",
                                                             tail[:_FOOTER_RECORD_SIZE])
        if tail[-MAGIC_SIZE:] != MCAP_MAGIC:
            # cut off -- unless a footer whose summary CRC checks out stands before the
            # end: then the file was closed and only its last bytes are damaged
            framed = opcode == 0x02 and length == _FOOTER_RECORD_SIZE - 9
            if (framed and crc and MAGIC_SIZE <= start <= footer_at
                    and self._summary_crc_ok(f, size, start, crc)):
                self._summary_problem = "its closing magic bytes are damaged"
            else:
                self.truncated = True
            return None
        if opcode != 0x02 or length != _FOOTER_RECORD_SIZE - 9:
            self._summary_problem = "its footer record is damaged"
            return None
        if start == 0:
            return None  # complete, but written without a summary: read linearly
        if not MAGIC_SIZE <= start <= footer_at:
            self._summary_problem = (f"its footer points outside the file (summary at byte "
                                     f"{start} of {size})")
            return None
        if crc and not self._summary_crc_ok(f, size, start, crc):
            self._summary_problem = "its summary section is damaged (CRC mismatch)"
            return None
        try:
            f.seek(0)  # SeekingReader checks the magic where the stream stands
            summary = SeekingReader(f).get_summary()
        except _DAMAGE_ERRORS as exc:
            self._summary_problem = f"its summary does not read back ({_damage_reason(exc)})"
            return None
        if summary is None or not summary.chunk_indexes:
            return None  # complete, but unindexed: read linearly, not truncated
        return summary

    @staticmethod
    def _summary_crc_ok(f, size: int, start: int, crc: int) -> bool:
        """The footer's summary CRC, which covers the summary section and the footer up
        to the CRC itself, matches."""
        f.seek(start)
        return zlib.crc32(f.read(size - MAGIC_SIZE - 4 - start)) == crc

    def _reset_index(self) -> None:
        """Forget what a summary that turned out unusable put in (before the linear pass)."""
        self.metadata.clear()
        self._channels, self._chunks, self._attachments = {}, [], []
        self.message_counts.clear()

    def _load_indexed(self, f, summary) -> None:
        self._channels = dict(summary.channels)
        self._schema_names = {sid: sc.name for sid, sc in summary.schemas.items()}
        f.seek(0)
        for md in SeekingReader(f).iter_metadata():
            self.metadata[md.name] = dict(md.metadata)
        self._chunks = sorted(
            (_ChunkRef(c.chunk_start_offset, c.message_start_time, c.message_end_time,
                       frozenset(c.message_index_offsets) or None, c.chunk_length)
             for c in summary.chunk_indexes), key=lambda c: c.offset)
        self._attachments = [_AttachmentRef(a.offset, a.name, a.media_type, a.log_time)
                             for a in summary.attachment_indexes]
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        for cid, ch in self._channels.items():
            n = counts.get(cid, 0)
            self.message_counts[ch.topic] = self.message_counts.get(ch.topic, 0) + n

    def _scan(self, f, size: int) -> None:
        """One linear pass: channels, chunk offsets, metadata, attachment offsets. Stops
        at the first incomplete record and keeps what came before it."""
        f.seek(0)
        records = StreamReader(f, emit_chunks=True).records
        pos = MAGIC_SIZE
        counts: dict[int, int] = {}
        finished = False
        loose = 0
        while True:
            try:
                rec = next(records)
            except StopIteration:
                finished = True
                break
            except _CUT_ERRORS:
                break  # an incomplete record: the file was cut here
            inner = None
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except _CUT_ERRORS:
                    inner = None  # damaged inside, framed intact: events() skips and names it
            start, pos = pos, f.tell()
            if isinstance(rec, Chunk) and inner is None:
                self._chunks.append(_ChunkRef(start, rec.message_start_time,
                                              rec.message_end_time, None))
            elif isinstance(rec, Chunk):
                in_chunk: set[int] = set()
                for r in inner:
                    if isinstance(r, Channel):
                        self._channels[r.id] = r
                    elif isinstance(r, Schema):
                        self._schema_names[r.id] = r.name
                    elif isinstance(r, Message):
                        counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
                        in_chunk.add(r.channel_id)
                if in_chunk:
                    self._chunks.append(_ChunkRef(start, rec.message_start_time,
                                                  rec.message_end_time, frozenset(in_chunk)))
            elif isinstance(rec, Channel):
                self._channels[rec.id] = rec
            elif isinstance(rec, Schema):
                self._schema_names[rec.id] = rec.name
            elif isinstance(rec, Metadata):
                self.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                self._attachments.append(_AttachmentRef(start, rec.name, rec.media_type,
                                                        rec.log_time))
            elif isinstance(rec, Message):
                loose += 1  # softarm always chunks; a foreign unchunked file
            elif isinstance(rec, (DataEnd, Footer)):
                finished = True
                break
        for cid, n in counts.items():
            topic = self._channels[cid].topic if cid in self._channels else f"channel {cid}"
            self.message_counts[topic] = self.message_counts.get(topic, 0) + n
        if loose:
            self.warnings.append(f"{self.path}: ignored {loose} messages outside chunks")
        if finished and not self.truncated and self._summary_problem:
            self.warnings.append(
                f"{self.path}: {self._summary_problem}; read the file linearly instead: "
                f"{sum(counts.values())} messages in {len(self._chunks)} complete chunks")
        if self.truncated or not finished:
            self.truncated = True
            kept = sum(counts.values())
            tail = (f"dropped the last {size - pos} bytes (an incomplete record)"
                    if size > pos else "the file ends after its last complete record")
            age = time.time() - self.path.stat().st_mtime
            why = (f"it changed {age:.0f} s ago, so the run may still be running"
                   if age < _STILL_WRITING_S else
                   "the run was killed, or its disk filled")
            self.warnings.append(
                f"{self.path} was cut off (no summary; {why}): read {kept} messages in "
                f"{len(self._chunks)} complete chunks; {tail}")


__all__ = ["ALL_EVENT_TYPES", "EVENT_TOPICS", "Recording", "open_recording"]

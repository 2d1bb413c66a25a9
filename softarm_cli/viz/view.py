"""Events -> Rerun: the one code path of the live view (``--view``) and of ``softarm replay``.

:class:`RerunView` is an :class:`~softarm_cli.record.events.EventSink`. It opens its own
``rr.RecordingStream`` (never the global one, so several views can coexist), sends the
layout (a blueprint) before any data, and turns every event into Rerun rows on three
timelines: ``step`` (learning step), ``move`` (index of the observation) and
``arm_time`` (the arm's clock, s). Entity paths are spelled in ``viz/paths.py``.

What goes where: Observation -> both camera frames and the lights vision found;
Target -> the target u in each camera (and in 3D from the ground truth at that
observation), and the last target's reach is cleared; Move -> the positions after
the coarse and fine moves and the path between them, the error per move;
StepSummary -> fine moves, tolerance, coarse and final error per step, the gripper's
trail; NeuralMapEvent -> w_k (x1, y1 in camera 1, x2, y2 in camera 2) and the competitive
Hebbian edges, every ``view.map_every`` steps; GroundTruthEvent -> lights and gripper
in 3D, tube temperatures; PressureCommandEvent -> pressures; Note -> text log; the
grasp demo's CylinderDetection -> the silhouette's outline and axis over each camera's
frame and the triangulated axis in 3D, CylinderTruth -> the cylinder in 3D.

Modes (``--view MODE``):

- ``"spawn"``: start a native viewer and stream to it. Needs a display; see
  :func:`display_available`.
- ``"serve"``: ``rerun --serve-web`` on 127.0.0.1 only (ports from the ViewConfig or
  the arguments): a gRPC proxy the view logs to and the web viewer; open
  :attr:`RerunView.url` in a browser. (The SDK's own servers listen on every
  interface, so the CLI is used.)
- ``"save:PATH.rrd"``: write everything to an .rrd file (``rerun PATH.rrd`` opens it).

Camera frames may be raw ``uint8`` (H, W) arrays (live) or encoded bytes (replay,
straight from the MCAP without decoding): H.264 Annex B access units (a
``record.frames = "video"`` recording), logged as ``VideoStream`` samples, or PNG files
(``"png"``), logged as ``EncodedImage``. Raw frames are H.264-encoded here, one encoder
per camera with a keyframe at every learning step's first observation as the recorder
does, when ``view.encode_frames`` is true (the default; ~1 ms and ~2 kB a frame,
against 198 kB raw), which keeps the viewer's memory and the .rrd small; with encoding
off the entity holds an ``Image``. A camera's stream is either video or PNG, never
both (Rerun shows one or the other per entity).

Memory, with ``view.history_frames = K`` and 1 byte per pixel:
``budget = K x (sum of camera pixels) + 256 MiB`` for the rest (neural maps, curves).

- spawn: the viewer gets ``memory_limit = budget``; beyond it the viewer drops the
  oldest data first (frames and curves alike), so it keeps at least the last K raw
  frames, and many more when frames are PNG-encoded (a 1500-step run fits whole).
- serve: the gRPC proxy's buffer (what a browser that connects late receives) is
  capped at ``SERVED_BUFFER_SHARE x budget``, oldest first, so that the server
  process itself (buffer plus its overhead) stays within ``budget``; the browser's
  viewer then applies its own limit.
- save: the file is the record and keeps every frame (like the MCAP); what is bounded
  is the memory of the logging process (the file sink streams to disk as it goes).

Replay is not bounded this way (``bounded=False``): the point is to scrub the whole run.
"""

from __future__ import annotations

import errno
import math
import os
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence
from urllib.parse import quote

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.encodings import Vec2DBatch, Vec3DBatch

from softarm_cli import output
from softarm_cli.config import CameraConfig, Config, ViewConfig
from softarm_cli.errors import OutputError, UsageError
from softarm_cli.geometry import camera_axes
from softarm_cli.record import codec
from softarm_cli.record.events import (
    CylinderDetection,
    CylinderTruth,
    Event,
    GroundTruthEvent,
    Move,
    NeuralMapEvent,
    Note,
    Observation,
    PressureCommandEvent,
    StepSummary,
    Target,
)
from softarm_cli.viz import paths

BASE_BUDGET_BYTES = 256 * 2**20  # neural maps, curves and the viewer's own caches
# The served viewer's buffer limit, as a share of the budget. Rerun 0.41's gRPC server
# drops the oldest data at its --server-memory-limit, but its RSS runs well above that
# limit (synthetic frames: 64 MiB -> 120-145 MiB, 166 MiB -> 240-277 MiB; a 3000-step
# `softarm train --view serve`: 332 MiB -> 548 MiB and rising 2.6 MB/s, 166 MiB -> 351
# MiB and rising 0.2 MB/s). 0.4 of the budget keeps the process within it, with room
# for that slow rise (`softarm bench view-memory` measures it).
SERVED_BUFFER_SHARE = 0.4
SAVE_FLUSH_SLICE_S = 2.0  # an .rrd that has not grown for this long while flushing is stuck

# colours (RGB)
C_TARGET = (255, 60, 60)
C_COARSE = (255, 170, 0)
C_FINE = (60, 160, 255)
C_PATH = (120, 200, 255)
C_LIGHT_OK = (0, 230, 90)
C_LIGHT_BAD = (255, 0, 200)
C_NEURON = (250, 230, 80)
C_EDGE = (210, 180, 60)
C_GRIPPER = (60, 160, 255)
C_ARM = (200, 200, 200)


@dataclass(frozen=True)
class ViewMode:
    """A parsed ``--view`` mode: kind is "spawn", "serve" or "save" (then ``path`` is set)."""

    kind: str
    path: Path | None = None

    def __str__(self) -> str:
        return f"save:{self.path}" if self.kind == "save" else self.kind


def parse_mode(mode: str) -> ViewMode:
    """Parse "spawn", "serve" or "save:PATH.rrd"; raises UsageError otherwise."""
    m = mode.strip()
    if m in ("spawn", "serve"):
        return ViewMode(m)
    if m.startswith("save:"):
        path = m[len("save:"):]
        if not path.endswith(".rrd"):
            raise UsageError(f"--view {mode!r}: save needs a path ending in .rrd, "
                             "e.g. save:run.rrd")
        return ViewMode("save", Path(path))
    raise UsageError(f"--view {mode!r}: choose spawn, serve or save:PATH.rrd")


def display_available() -> bool:
    """True when a native viewer can open a window (macOS, Windows, or X11/Wayland set)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def default_replay_mode(path: str | Path) -> str:
    """The replay mode when none is asked for: "spawn" with a display, else
    "save:RUN.rrd" beside the recording (same name, suffix .rrd)."""
    if display_available():
        return "spawn"
    return f"save:{Path(path).with_suffix('.rrd')}"


def _port_free(port: int) -> bool:
    """True when 127.0.0.1:port can be listened on now (as the served viewer will)."""
    import socket

    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the viewer binds
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def preflight(mode: str, view: ViewConfig | None = None, *,
              spawn_fallback: str | Path | None = None, force: bool = False,
              web_port: int | None = None, grpc_port: int | None = None) -> ViewMode:
    """Every check of a view that can fail, opening nothing: the mode parses; a save
    path (or, without a display, the spawn fallback) is a new .rrd in a writable folder
    unless ``force``; the served ports are free. Returns the mode the view will use.
    Raises UsageError or OutputError with one line. Blocks briefly (folders, ports)."""
    view = view or ViewConfig()
    m = parse_mode(mode)
    if m.kind == "spawn" and not display_available():
        if spawn_fallback is None:
            return m  # the caller names the file later and checks it then
        m = ViewMode("save", Path(spawn_fallback))
    if m.kind == "save":
        output.refuse_existing(m.path, "the Rerun view", force)
        output.prepare_folder(m.path, "the Rerun view")
        _check_room(m.path)
    elif m.kind == "serve":
        wp = web_port if web_port is not None else view.web_port
        gp = grpc_port if grpc_port is not None else view.grpc_port
        if wp == gp:
            raise UsageError(f"--view serve: the web and gRPC ports are both {wp}; "
                             "give them different ports")
        busy = [str(p) for p in (wp, gp) if not _port_free(p)]
        if busy:
            raise UsageError(f"--view serve: port {' and '.join(busy)} on 127.0.0.1 is in use; "
                             "choose free ports (view.web_port, view.grpc_port, or "
                             "--web-port/--grpc-port for replay)")
    return m


# Below this much free space a disk counts as full for a new .rrd (its first write, the
# stream's header, properties and blueprint, takes a few kB).
FULL_DISK_MARGIN = 64 << 10


def _check_room(path: Path) -> None:
    """Refuse an .rrd on a disk that is already full, before Rerun opens it: Rerun would
    create the file, fail, and log its own lines at exit. OutputError with one line."""
    try:
        st = os.statvfs(path.parent)
    except OSError:
        return
    if st.f_bavail * st.f_frsize < FULL_DISK_MARGIN:
        raise OutputError(output.os_error_line(OSError(errno.ENOSPC, "No space left on "
                                                       "device"), path, "the Rerun view")
                          + f" ({st.f_bavail * st.f_frsize // 1024} KiB free); nothing written")


def open_hint(rrd: str | Path, reason: str | None = None) -> str:
    """One line saying where the .rrd is and how to look at it: with the `rerun` program
    softarm itself runs, by its full path, so the command works without an activated
    virtual environment (and with the viewer version the file was written for)."""
    import shlex

    head = f"{reason}: " if reason else ""
    here = Path(sys.executable).with_name("rerun" + (".exe" if os.name == "nt" else ""))
    exe = shlex.quote(str(here) if here.exists() else (rerun_executable() or "rerun"))
    f = shlex.quote(str(rrd))
    return (f"{head}saved the Rerun view to {rrd}; open it with `{exe} {f}` on a machine "
            f"with a display, or serve it to a browser with `{exe} --serve-web {f}`")


def frame_budget_bytes(view: ViewConfig, cameras: Sequence[CameraConfig]) -> int:
    """Memory for ``history_frames`` raw frames of every camera plus a base, bytes."""
    pixels = sum(c.width_px * c.height_px for c in cameras)
    return view.history_frames * pixels + BASE_BUDGET_BYTES


def _mib(n_bytes: int) -> str:
    return f"{math.ceil(n_bytes / 2**20)}MiB"


def rerun_executable() -> str | None:
    """The `rerun` program of this Python's environment, or None: the binary inside
    rerun-sdk (so that terminating it stops it, not a Python wrapper), else the
    script beside this Python. Never one from PATH: a viewer of another version than
    the SDK may not read what the SDK sends."""
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).with_name("rerun" + (".exe" if os.name == "nt" else ""))
        if binary.exists():
            return str(binary)
    except ImportError:
        pass
    here = Path(sys.executable).with_name("rerun" + (".exe" if os.name == "nt" else ""))
    return str(here) if here.exists() else None


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Linux: the served viewer stops when the Python that started it dies."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort; close() stops it normally
        pass


class ServedViewer:
    """``rerun --serve-web`` bound to 127.0.0.1: a gRPC proxy on ``grpc_port`` that the
    view logs to and the web viewer on ``web_port``. The Python SDK's own servers
    listen on every interface; the CLI can bind to localhost only.
    Starting blocks until the web viewer answers (a few tenths of a second)."""

    def __init__(self, web_port: int, grpc_port: int, memory_limit: str,
                 timeout_s: float = 20.0) -> None:
        import subprocess
        import tempfile
        import urllib.request

        exe = rerun_executable()
        if exe is None:
            raise UsageError("--view serve: the `rerun` program (rerun-sdk) is not installed")
        self.web_port, self.grpc_port = web_port, grpc_port
        cmd = [exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
               "--web-viewer-port", str(web_port), "--server-memory-limit", memory_limit]
        # its log goes to a file, not a pipe: a pipe nobody reads fills and stalls it
        self._log = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        self.grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        self.url = f"http://127.0.0.1:{web_port}/?url={quote(self.grpc_url, safe='')}"
        end = time.monotonic() + timeout_s
        while True:
            if self.proc.poll() is not None:
                self._log.seek(0)
                err = [line for line in self._log.read().splitlines() if line.strip()]
                self._log.close()
                why = err[-1].strip() if err else f"exit code {self.proc.returncode}"
                raise UsageError(f"--view serve: cannot serve on 127.0.0.1 ports {web_port} "
                                 f"(web) and {grpc_port} (gRPC): {why}; choose free ports")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=1):
                    pass
                time.sleep(0.05)
                if self.proc.poll() is None:  # ours answered, not something else there
                    break
            except OSError:
                if time.monotonic() > end:
                    self.stop()
                    raise UsageError(f"--view serve: the Rerun web viewer did not start on "
                                     f"port {web_port} within {timeout_s:.0f} s") from None
                time.sleep(0.05)

    def stop(self) -> None:
        """Stop the server (blocks up to a few seconds)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except Exception:  # noqa: BLE001 - it would not stop: make it
                self.proc.kill()
                self.proc.wait(timeout=5)
        if not self._log.closed:
            self._log.close()


def blueprint(scene: Config | None = None) -> rrb.Blueprint:
    """The layout: both camera views and the 3D arm above, the time series below.
    With the run's config the 3D view starts looking at the cameras' common target."""
    cam_views = [rrb.Spatial2DView(origin=e, name=f"camera {i + 1}")
                 for i, e in enumerate(paths.CAMERAS)]
    eye = None
    if scene is not None:
        target = (np.asarray(scene.camera1.look_at_mm) + np.asarray(scene.camera2.look_at_mm)) / 2
        eye = rrb.EyeControls3D(position=target + (-1600.0, 1600.0, 600.0),  # cameras behind
                                look_target=target, eye_up=(0.0, 0.0, 1.0))
    arm = rrb.Spatial3DView(origin=paths.ARM, name="arm (ground truth, mm)", eye_controls=eye)
    plots = [
        rrb.TimeSeriesView(origin=paths.ERROR, name="error per move (px)"),
        rrb.TimeSeriesView(origin=paths.STEP_ERROR, name="error per step (px)"),
        rrb.TimeSeriesView(origin=paths.FINE_MOVES, name="fine moves per step"),
        rrb.TimeSeriesView(origin=paths.TOLERANCE, name="tolerance (px)"),
        rrb.TimeSeriesView(origin=paths.PRESSURES, name="pressures (psi)"),
        rrb.TimeSeriesView(origin=paths.TEMPERATURES, name="tube temperatures (C)"),
    ]
    notes = rrb.TextLogView(origin=paths.NOTES, name="notes")
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*cam_views, arm, column_shares=[2, 2, 1.5]),
            rrb.Grid(*plots, notes, grid_columns=4),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=paths.TIMELINE_MOVE, state="collapsed"),
        auto_views=False,
        collapse_panels=True,
    )


class _Rows:
    """Where the view's rows go: straight to ``rec.log`` (``batch`` = 1, the live view)
    or buffered per entity and sent as one chunk of ``batch`` rows with
    ``rec.send_columns`` (replay). A chunk skips the SDK's per-row work (archetype
    building, batching), which is most of what a row costs; the rows, their
    timelines and their values are the same either way (tests/viz compares both).
    Every row carries the step, move and arm_time set last with :meth:`set_time`."""

    def __init__(self, rec: rr.RecordingStream, batch: int) -> None:
        self.rec = rec
        self.batch = max(1, int(batch))
        self.times: tuple = (None, None, None)
        self._buf: dict[tuple[str, str], list] = {}

    def set_time(self, step: int, move: int, t_s: float) -> None:
        old_step, old_move, old_t = self.times
        self.times = (int(step), int(move), float(t_s))
        if self.batch == 1:  # consecutive events mostly share step and move
            if step != old_step:
                self.rec.set_time(paths.TIMELINE_STEP, sequence=int(step))
            if move != old_move:
                self.rec.set_time(paths.TIMELINE_MOVE, sequence=int(move))
            if t_s != old_t:
                self.rec.set_time(paths.TIMELINE_CLOCK, duration=float(t_s))

    def add(self, kind: str, entity: str, value) -> None:
        """One row: kind is scalars, points2d, points3d, strips2d, strips3d, clear (a flat
        Clear of the entity; value unused) or png."""
        if self.batch == 1:
            self.rec.log(entity, _archetype(kind, value))
            return
        key = (kind, entity)
        rows = self._buf.setdefault(key, [])
        rows.append((self.times, value))
        if len(rows) >= self.batch:
            self._send(key)

    def flush(self) -> None:
        for key in list(self._buf):
            self._send(key)

    def _send(self, key: tuple[str, str]) -> None:
        rows = self._buf.pop(key, None)
        if not rows:
            return
        kind, entity = key
        times, values = zip(*rows)
        steps, moves, clocks = zip(*times)
        indexes = [rr.TimeColumn(paths.TIMELINE_STEP, sequence=steps),
                   rr.TimeColumn(paths.TIMELINE_MOVE, sequence=moves),
                   rr.TimeColumn(paths.TIMELINE_CLOCK, duration=clocks)]
        self.rec.send_columns(entity, indexes=indexes, columns=_columns(kind, values))


def _archetype(kind: str, value):
    if kind == "scalars":
        return rr.Scalars(value)
    if kind == "points2d":
        return rr.Points2D(value)
    if kind == "points3d":
        return rr.Points3D(value)
    if kind == "strips2d":
        return rr.LineStrips2D(value)
    if kind == "strips3d":
        return rr.LineStrips3D(value)
    if kind == "clear":  # flat: Rerun deprecates recursive clears
        return rr.Clear.flat()
    if kind == "png":
        return [rr.components.BlobBatch(value).described(rr.EncodedImage.descriptor_blob())]
    if kind == "video":  # (access unit, is keyframe)
        return rr.VideoStream.from_fields(sample=value[0], is_keyframe=value[1])
    raise ValueError(f"unknown row kind {kind!r}")


def _columns(kind: str, values: Sequence):
    if kind == "png":
        return [rr.components.BlobBatch(list(values)).described(
            rr.EncodedImage.descriptor_blob()).partition(np.ones(len(values), dtype=np.int32))]
    if kind == "video":
        samples, keys = zip(*values)
        return rr.VideoStream.columns(sample=list(samples), is_keyframe=list(keys))
    if kind == "clear":
        return rr.Clear.columns(is_recursive=[False] * len(values))
    if kind == "scalars":
        lengths = [len(v) for v in values]
        return rr.Scalars.columns(scalars=np.concatenate(
            [np.asarray(v, dtype=np.float64) for v in values])).partition(lengths)
    if kind in ("points2d", "points3d"):
        d = 2 if kind == "points2d" else 3
        arrays = [np.asarray(v, dtype=np.float32).reshape(-1, d) for v in values]
        flat = np.concatenate(arrays) if arrays else np.zeros((0, d), np.float32)
        arch = rr.Points2D if d == 2 else rr.Points3D
        return arch.columns(positions=flat).partition([len(a) for a in arrays])
    if kind in ("strips2d", "strips3d"):
        d = 2 if kind == "strips2d" else 3
        arch = rr.LineStrips2D if d == 2 else rr.LineStrips3D
        strips, per_row = _strip_array(values, d)
        return arch.columns(strips=strips).partition(per_row)
    raise ValueError(f"unknown row kind {kind!r}")


def _strip_array(values: Sequence, d: int) -> tuple[pa.Array, list[int]]:
    """Rows of line strips -> one Arrow list array of all strips, strips per row.

    Built directly: the SDK converts strip by strip in Python, which for the neural
    map's ~1000 edges a step would cost more than everything else together."""
    flats, lengths, per_row = [], [], []
    for v in values:
        if isinstance(v, np.ndarray) and v.ndim == 3:  # (strips, points, d), equal lengths
            flats.append(v.reshape(-1, d))
            lengths.append(np.full(len(v), v.shape[1], dtype=np.int64))
            per_row.append(len(v))
        else:
            arrs = [np.asarray(x, dtype=np.float32).reshape(-1, d) for x in v]
            flats.extend(arrs)
            lengths.append(np.array([len(a) for a in arrs], dtype=np.int64))
            per_row.append(len(arrs))
    flat = np.concatenate(flats).astype(np.float32) if flats else np.zeros((0, d), np.float32)
    offsets = np.concatenate([[0], np.cumsum(np.concatenate(lengths))]).astype(np.int32)
    vec_batch = Vec2DBatch if d == 2 else Vec3DBatch
    strip_batch = rr.components.LineStrip2DBatch if d == 2 else rr.components.LineStrip3DBatch
    inner = vec_batch(flat).as_arrow_array()
    return pa.ListArray.from_arrays(pa.array(offsets, pa.int32()), inner,
                                    type=strip_batch._ARROW_DATATYPE), per_row


class RerunView:
    """An EventSink that draws the experiment in Rerun (see the module docstring).

    ``emit`` never blocks on the viewer for long (the SDK sends in the background);
    ``close`` flushes and blocks until the data is out."""

    def __init__(self, mode: str, view: ViewConfig | None = None, *,
                 application_id: str = "softarm", recording_id: str | None = None,
                 scene: Config | None = None, web_port: int | None = None,
                 grpc_port: int | None = None, spawn_fallback: str | Path | None = None,
                 recording_name: str | None = None, bounded: bool = True,
                 batch: int = 1, force: bool = False) -> None:
        """Open the stream and send the blueprint (blocks briefly for spawn and serve).

        ``scene`` (the run's config) adds the cameras and the mount to the 3D view and
        sizes the memory budget; ``spawn_fallback`` is the .rrd that "spawn" writes
        instead when there is no display (else UsageError). ``bounded`` (live views)
        caps the viewer's memory at :func:`frame_budget_bytes`; replay passes False:
        the spawned viewer keeps Rerun's default limit (75% of RAM) and the gRPC server
        buffers up to 25% of RAM, so a whole recording can be scrubbed. ``batch``: rows
        per entity sent together (1 = at once, for a live view; replay uses 64, which
        is faster; the viewer then gets data in bursts). An existing .rrd is refused
        unless ``force`` (OutputError). Raises UsageError for a bad mode."""
        self.view = view or ViewConfig()
        self.scene = scene
        cams = (scene.camera1, scene.camera2) if scene is not None else (CameraConfig(),) * 2
        self.budget_bytes = frame_budget_bytes(self.view, cams)
        m = parse_mode(mode)
        self.message: str | None = None  # one line for the CLI to print, if any
        if m.kind == "spawn" and not display_available():
            if spawn_fallback is None:
                raise UsageError("--view spawn: no display (DISPLAY/WAYLAND_DISPLAY unset); "
                                 "use --view save:PATH.rrd or --view serve")
            m = ViewMode("save", Path(spawn_fallback))
            self.message = open_hint(m.path, reason="no display (DISPLAY/WAYLAND_DISPLAY unset)")
        self.mode = m
        self._server: ServedViewer | None = None
        self.url: str | None = None
        self.grpc_url: str | None = None
        self.web_port: int | None = None
        self.grpc_port: int | None = None
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id,
                                      send_properties=True)
        if recording_name:
            self.rec.send_recording_name(recording_name)
        bp = blueprint(scene)
        if m.kind == "save":
            output.refuse_existing(m.path, "the Rerun view", force)
            output.prepare_folder(m.path, "the Rerun view")
            _check_room(m.path)
            try:
                self.rec.save(m.path, default_blueprint=bp)
            except RuntimeError as exc:
                # nothing of the view reached the disk: the empty file would only block
                # the name ("already exists") for the next try
                output.remove_quietly(m.path)
                self.rec.disconnect()  # else Rerun warns at exit that it drops the buffer
                raise OutputError(self._open_failure(m.path, exc)) from None
            if self.message is None:
                self.message = open_hint(m.path)
        elif m.kind == "spawn":
            rr.spawn(memory_limit=_mib(self.budget_bytes) if bounded else "75%",
                     hide_welcome_screen=True, executable_path=rerun_executable(),
                     default_blueprint=bp, recording=self.rec)
        else:
            wp = web_port if web_port is not None else self.view.web_port
            gp = grpc_port if grpc_port is not None else self.view.grpc_port
            limit = _mib(self.budget_bytes * SERVED_BUFFER_SHARE) if bounded else "25%"
            self._server = ServedViewer(wp, gp, limit)
            self.rec.connect_grpc(self._server.grpc_url, default_blueprint=bp)
            self.web_port, self.grpc_port = wp, gp
            self.grpc_url, self.url = self._server.grpc_url, self._server.url
            self.message = f"serving the Rerun web viewer at {self.url} (Ctrl-C stops it)"
        self._closed = False
        self._rows = _Rows(self.rec, batch)
        # per-target overlay state: positions after the coarse and fine moves, per camera
        self._reach: list[list[tuple[float, float]]] = [[], []]
        self._trajectory: deque = deque(maxlen=self.view.trajectory_moves)
        self._last_truth: GroundTruthEvent | None = None
        self._series_named: set[str] = set()
        self._light_colour: list = [None, None]
        self._frame_kind: list[str | None] = [None, None]  # "png", "video", "image"
        self._encoders: list[codec.VideoEncoder | None] = [None, None]  # live video
        self._video_step: list[int | None] = [None, None]
        self.frames_logged = 0
        self._log_static_scene()

    @classmethod
    def from_option(cls, mode: str, view: ViewConfig | None = None, *,
                    recording_name: str | None = None, scene: Config | None = None,
                    spawn_fallback: str | Path | None = None,
                    force: bool = False) -> "RerunView":
        """The live view of a session's ``--view MODE`` (blocks briefly for spawn and
        serve). Without a display "spawn" saves to ``spawn_fallback`` (default:
        RECORDING_NAME.rrd in the working folder) and says so in :attr:`message`."""
        fallback = spawn_fallback or Path(f"{recording_name or 'softarm'}.rrd")
        return cls(mode, view, scene=scene, recording_name=recording_name,
                   spawn_fallback=fallback, bounded=True, batch=1, force=force)

    # ------------------------------------------------------------------ plumbing
    def _time(self, step: int, move: int, t_s: float) -> None:
        self._rows.set_time(step, move, t_s)

    def _now(self) -> None:
        """Set the stream's own clock to the rows' (for the few rows logged directly)."""
        step, move, t_s = self._rows.times
        if step is not None:
            self.rec.set_time(paths.TIMELINE_STEP, sequence=step)
            self.rec.set_time(paths.TIMELINE_MOVE, sequence=move)
            self.rec.set_time(paths.TIMELINE_CLOCK, duration=t_s)

    def _name_series(self, entity: str, names: Sequence[str], points: bool = False) -> None:
        """Give a multi-series entity its legend once (static)."""
        if entity in self._series_named:
            return
        self._series_named.add(entity)
        style = rr.SeriesPoints(names=list(names), marker_sizes=[3.0] * len(names)) if points \
            else rr.SeriesLines(names=list(names))
        self.rec.log(entity, style, static=True)

    def _log_static_scene(self) -> None:
        # Sizes, colours and legends are static, logged once: per-row styling costs more
        # than the positions themselves, and replay has to keep up 1000 frames/s. Static
        # data outlives Clear and shadows temporal data of the same component only.
        # Shorter per-instance batches are clamped to their last value, so
        # colours [coarse, fine] colour the first reach point as coarse, the rest as fine.
        rec = self.rec
        rec.log(paths.ARM, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        P2, L2 = rr.Points2D.from_fields, rr.LineStrips2D.from_fields
        P3, L3 = rr.Points3D.from_fields, rr.LineStrips3D.from_fields
        for ent in paths.CAMERAS:
            rec.log(f"{ent}/{paths.LIGHTS}", P2(radii=[3.0]), static=True)
            rec.log(f"{ent}/{paths.TARGET}", P2(radii=[6.0], colors=[C_TARGET]), static=True)
            rec.log(f"{ent}/{paths.REACH_POINTS}", P2(radii=[4.0, 2.5],
                                                     colors=[C_COARSE, C_FINE]), static=True)
            rec.log(f"{ent}/{paths.REACH_PATH}", L2(radii=[0.8], colors=[C_PATH]), static=True)
            rec.log(f"{ent}/{paths.MAP_NEURONS}", P2(radii=[1.5], colors=[C_NEURON]), static=True)
            rec.log(f"{ent}/{paths.MAP_EDGES}", L2(radii=[0.6], colors=[C_EDGE]), static=True)
        rec.log(paths.ARM_GRIPPER, P3(radii=[8.0, 8.0, 12.0],
                                     colors=[C_LIGHT_OK, C_LIGHT_OK, C_GRIPPER]), static=True)
        rec.log(paths.ARM_TRAJECTORY, L3(radii=[2.0], colors=[C_PATH]), static=True)
        rec.log(paths.ARM_CHAIN, L3(radii=[12.0], colors=[C_ARM]), static=True)
        rec.log(paths.ARM_TARGET, P3(radii=[15.0], colors=[C_TARGET]), static=True)
        self._name_series(paths.ERROR, paths.ERROR_SERIES)
        self._name_series(paths.STEP_ERROR, paths.STEP_ERROR_SERIES, points=True)
        self._name_series(paths.FINE_MOVES, ["fine moves"], points=True)
        self._name_series(paths.TOLERANCE, ["tol(t), eq. 13"])
        if self.scene is None:
            return
        cfg = self.scene
        rec.log(paths.ARM_MOUNT, rr.Points3D([[0.0, 0.0, cfg.plant.mount_height_mm]],
                                            radii=[20.0], colors=[C_ARM]), static=True)
        for ent, cam in zip(paths.ARM_CAMERAS, (cfg.camera1, cfg.camera2)):
            axes = camera_axes(cam.position_mm, cam.look_at_mm)
            rec.log(ent, rr.Transform3D(translation=cam.position_mm,
                                        mat3x3=axes.rdf_matrix()), static=True)
            rec.log(ent, rr.Pinhole(fov_y=math.radians(cam.fovy_deg),
                                    aspect_ratio=cam.width_px / cam.height_px,
                                    camera_xyz=rr.ViewCoordinates.RDF,
                                    image_plane_distance=300.0), static=True)

    # ------------------------------------------------------------------ EventSink
    def emit(self, event: Event) -> None:
        """Log one event (see the module docstring for what goes where)."""
        if isinstance(event, Observation):
            self.log_observation(event)
        elif isinstance(event, Move):
            self._move(event)
        elif isinstance(event, Target):
            self._target(event)
        elif isinstance(event, GroundTruthEvent):
            self._ground_truth(event)
        elif isinstance(event, PressureCommandEvent):
            self._time(event.step, event.move, event.t_s)
            n = len(event.pressures_psi)
            self._name_series(paths.PRESSURES, [f"joint {j + 1}" for j in range(n)])
            self._rows.add("scalars", paths.PRESSURES, event.pressures_psi)
        elif isinstance(event, StepSummary):
            self._summary(event)
        elif isinstance(event, NeuralMapEvent):
            self._neural_map(event)
        elif isinstance(event, CylinderDetection):
            self._cylinder_seen(event)
        elif isinstance(event, CylinderTruth):
            self._cylinder_truth(event)
        elif isinstance(event, Note):
            self._time(event.step, event.move, event.t_s)
            self._now()
            level = rr.TextLogLevel.WARN if event.level == "warning" else rr.TextLogLevel.INFO
            self.rec.log(paths.NOTES, rr.TextLog(event.text, level=level))
        # NetworkSnapshot and anything unknown: nothing to draw

    def flush(self) -> None:
        """Send buffered rows and wait until everything logged so far is out (blocks).
        In save mode a file that cannot be written (disk full, ...) raises OutputError
        with one line; the .rrd then ends where the writing stopped."""
        self._rows.flush()
        if self.mode.kind != "save":
            self.rec.flush()
            return
        # Rerun's file writer logs a failed write and stops; a flush then raises, or (when
        # it died mid-flush) waits for ever, its timeout included. So the flush runs in a
        # thread, watched while the file still grows.
        import threading

        failed: list[RuntimeError] = []

        def flush() -> None:
            try:
                self.rec.flush()
            except RuntimeError as exc:
                failed.append(exc)

        worker = threading.Thread(target=flush, name="rrd-flush", daemon=True)
        worker.start()
        size = -1
        while worker.is_alive():
            worker.join(SAVE_FLUSH_SLICE_S)
            now = self.mode.path.stat().st_size if self.mode.path.exists() else 0
            if worker.is_alive() and (now == size or self._disk_full(margin=1 << 20)):
                failed.append(RuntimeError("the file writer stopped"))
                # Rerun's exit handler would wait on the stuck flush for ever: the process
                # could not end. The file is as complete as it will get.
                rr.unregister_shutdown()
                break
            size = now
        if failed:
            raise OutputError(self._save_failure(failed[0]))

    def _disk_full(self, margin: int = 0) -> bool:
        try:
            st = os.statvfs(self.mode.path.parent)
        except OSError:
            return False
        return st.f_bavail * st.f_frsize <= margin

    @staticmethod
    def _open_failure(path: Path, exc: RuntimeError) -> str:
        """The line for an .rrd that could not be started (its file removed)."""
        try:
            st = os.statvfs(path.parent)
            full = st.f_bavail * st.f_frsize < (1 << 20) or "No space left" in str(exc)
        except OSError:
            full = "No space left" in str(exc)
        if full:
            return (output.os_error_line(OSError(errno.ENOSPC, "No space left on device"),
                                         path, "the Rerun view") + f"; no {path.name} left")
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"cannot write the Rerun view {path}: {first}; no {path.name} left"

    def _save_failure(self, exc: RuntimeError) -> str:
        path = self.mode.path
        if self._disk_full(margin=1 << 20):
            return (output.os_error_line(OSError(errno.ENOSPC, "No space left on device"),
                                         path, "the Rerun view") +
                    f"; {path} holds what was written before")
        return f"cannot write the Rerun view {path}: {exc}"

    def close(self) -> None:
        """Flush everything and end the stream (blocks until written or sent). In serve
        mode this also stops the server: call :meth:`hold` first to keep serving."""
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
            self.rec.disconnect()
            # Rerun writes the file's end on disconnect and only logs a failure: a disk
            # left without a free block is taken as one (the end is missing then)
            if self.mode.kind == "save" and self._disk_full():
                raise OutputError(self._save_failure(RuntimeError("disk full")))
        finally:
            if self._server is not None:
                self._server.stop()

    def hold(self, seconds: float | None = None) -> None:
        """Serve mode: block so a browser can keep looking, until Ctrl-C (or ``seconds``).

        Returns at once in the other modes."""
        if self.mode.kind != "serve":
            return
        self.flush()
        end = None if seconds is None else time.monotonic() + seconds
        try:
            while end is None or time.monotonic() < end:
                time.sleep(0.2 if end is None else min(0.2, max(0.0, end - time.monotonic())))
        except KeyboardInterrupt:
            pass

    # ------------------------------------------------------------------ events
    def log_frame(self, camera: int, frame: np.ndarray | bytes) -> None:
        """Log one camera frame (camera 0 or 1) at the current time: a raw uint8 (H, W)
        array (H.264-encoded first when ``view.encode_frames``), or bytes logged as they
        are, without decoding: PNG as an ``EncodedImage``, an H.264 Annex B access unit as
        a ``VideoStream`` sample. A camera's video must start at a keyframe."""
        ent = f"{paths.CAMERAS[camera]}/{paths.IMAGE}"
        step = self._rows.times[0]
        if not isinstance(frame, (bytes, bytearray, memoryview)) and self.view.encode_frames:
            frame = np.asarray(frame)
            enc = self._encoders[camera]
            if enc is None or frame.shape != (enc.height, enc.width):
                if frame.dtype != np.uint8 or frame.ndim != 2:
                    raise ValueError(f"camera {camera + 1}: cannot encode a frame of "
                                     f"{frame.dtype} {frame.shape}; expected uint8 (H, W)")
                # a new size starts a new stream (the first frame is a keyframe)
                enc = self._encoders[camera] = codec.VideoEncoder(frame.shape[1],
                                                                  frame.shape[0])
            # a keyframe at each step's first observation, as in the recording: the
            # viewer can drop older samples (its memory limit) and still decode
            key = step != self._video_step[camera]
            self._video_step[camera] = step
            frame = enc.encode(frame, keyframe=key)
        if isinstance(frame, (bytes, bytearray, memoryview)):
            data = bytes(frame)
            kind = "png" if data.startswith(b"\x89PNG") else "video"
            if self._frame_kind[camera] != kind:
                # the blob alone: the media type or codec is static, logged once
                self._frame_kind[camera] = kind
                self.rec.log(ent, rr.EncodedImage.from_fields(media_type="image/png")
                             if kind == "png" else
                             rr.VideoStream.from_fields(codec=rr.VideoCodec.H264), static=True)
            self._rows.add(kind, ent, data if kind == "png" else (data, codec.is_keyframe(data)))
        else:
            self._now()
            self.rec.log(ent, rr.Image(np.asarray(frame), color_model="L"))
        self.frames_logged += 1

    def log_observation(self, obs: Observation,
                        encoded_frames: Sequence[bytes] | None = None) -> None:
        """Log an observation's frames (``encoded_frames`` when given, else ``obs.frames``)
        and the lights vision found in them."""
        self._time(obs.step, obs.move, obs.t_s)
        frames = encoded_frames if encoded_frames is not None else obs.frames
        for i, frame in enumerate(frames[:2]):
            if frame is not None:
                self.log_frame(i, frame)
        seen = set()
        for det in obs.detections:
            i = det.camera - 1
            if not 0 <= i < 2:
                continue
            seen.add(i)
            ent = f"{paths.CAMERAS[i]}/{paths.LIGHTS}"
            colour = C_LIGHT_OK if det.status == "ok" else C_LIGHT_BAD
            if self._light_colour[i] != colour:  # a colour row only when it changes
                self._light_colour[i] = colour
                self._now()
                self.rec.log(ent, rr.Points2D.from_fields(colors=[colour]))
            self._rows.add("points2d", ent, np.asarray(det.lights_px, np.float32).reshape(-1, 2))
        for i in {0, 1} - seen:  # no detection reported: show none rather than stale ones
            self._rows.add("points2d", f"{paths.CAMERAS[i]}/{paths.LIGHTS}",
                           np.zeros((0, 2), np.float32))

    def _target(self, ev: Target) -> None:
        self._time(ev.step, ev.move, ev.t_s)
        self._reach = [[], []]
        u = ev.u
        for i, ent in enumerate(paths.CAMERAS):
            self._rows.add("points2d", f"{ent}/{paths.TARGET}", [[u[2 * i], u[2 * i + 1]]])
            # the last target's reach goes: a flat Clear on its points and on its path
            for sub in paths.REACH:
                self._rows.add("clear", f"{ent}/{sub}", None)
        gt = self._last_truth
        if gt is not None and gt.move == ev.move:
            self._rows.add("points3d", paths.ARM_TARGET, [gt.gripper_mm])

    def _move(self, ev: Move) -> None:
        self._time(ev.step, ev.move, ev.t_s)
        self._rows.add("scalars", paths.ERROR, (ev.error_px, ev.error_euclid_px, ev.tolerance_px))
        if ev.kind == "coarse":
            self._reach = [[], []]
        for i, ent in enumerate(paths.CAMERAS):
            reach = self._reach[i]
            reach.append((ev.u[2 * i], ev.u[2 * i + 1]))
            pts = np.asarray(reach, dtype=np.float32)
            self._rows.add("points2d", f"{ent}/{paths.REACH_POINTS}", pts)
            if len(reach) >= 2:
                self._rows.add("strips2d", f"{ent}/{paths.REACH_PATH}", [pts])

    def _summary(self, ev: StepSummary) -> None:
        self._time(ev.step, ev.move, ev.t_s)
        self._rows.add("scalars", paths.FINE_MOVES, (ev.fine_moves,))
        self._rows.add("scalars", paths.TOLERANCE, (ev.tolerance_px,))
        self._rows.add("scalars", paths.STEP_ERROR, (ev.coarse_error_px, ev.final_error_px))
        # the gripper's trail, once a step: per move it would cost as much as the frames
        if len(self._trajectory) >= 2:
            self._rows.add("strips3d", paths.ARM_TRAJECTORY,
                           [np.asarray(self._trajectory, dtype=np.float32)])

    def _neural_map(self, ev: NeuralMapEvent) -> None:
        if ev.step % self.view.map_every != 0:
            return
        self._time(ev.step, ev.move, ev.t_s)
        w = np.asarray(ev.w_px, dtype=np.float32).reshape(-1, 4)
        edges = np.asarray(ev.edges, dtype=np.int64).reshape(-1, 2)
        edges = edges[(edges >= 0).all(axis=1) & (edges < len(w)).all(axis=1)]
        for i, ent in enumerate(paths.CAMERAS):
            xy = w[:, 2 * i:2 * i + 2]
            self._rows.add("points2d", f"{ent}/{paths.MAP_NEURONS}", xy)
            self._rows.add("strips2d", f"{ent}/{paths.MAP_EDGES}", xy[edges])

    def _cylinder_seen(self, ev: CylinderDetection) -> None:
        """The grasp demo's detection: outline, centre and axis over each camera's frame,
        and the triangulated axis in 3D."""
        self._time(ev.step, ev.move, ev.t_s)
        for i, (ent, hull) in enumerate(zip(paths.CAMERAS, (ev.outline1_px, ev.outline2_px))):
            if len(hull) >= 3:
                ring = np.asarray(list(hull) + [hull[0]], dtype=np.float32)
                self._rows.add("strips2d", f"{ent}/{paths.CYLINDER_OUTLINE}", [ring])
            else:
                self._rows.add("clear", f"{ent}/{paths.CYLINDER_OUTLINE}", None)
            c, a = np.asarray(ev.centres_px[i], float), np.asarray(ev.axes[i], float)
            if np.isfinite(c).all() and np.isfinite(a).all():
                self._rows.add("strips2d", f"{ent}/{paths.CYLINDER_AXIS}",
                               [np.asarray([c - 25 * a, c + 25 * a], np.float32)])
            else:
                self._rows.add("clear", f"{ent}/{paths.CYLINDER_AXIS}", None)
        if ev.centre_mm is not None and ev.axis is not None:
            c, a = np.asarray(ev.centre_mm), np.asarray(ev.axis)
            self._rows.add("strips3d", paths.ARM_CYLINDER_SEEN,
                           [np.asarray([c - 80 * a, c + 80 * a], np.float32)])

    def _cylinder_truth(self, ev: CylinderTruth) -> None:
        """The grasp demo's cylinder in the 3D view (ground truth), logged directly: a
        few rows a trial."""
        self._time(ev.step, ev.move, ev.t_s)
        self._now()
        a = np.asarray(ev.axis, dtype=float)
        a = a / np.linalg.norm(a)
        # quaternion (x, y, z, w) turning the cylinder's +z onto its axis
        v, c = np.cross([0.0, 0.0, 1.0], a), float(a[2])
        q = np.r_[v, 1.0 + c] if c > -1 + 1e-9 else np.array([1.0, 0.0, 0.0, 0.0])
        q = q / np.linalg.norm(q)
        self.rec.log(paths.ARM_CYLINDER, rr.Cylinders3D(
            lengths=[ev.length_mm], radii=[ev.diameter_mm / 2], centers=[ev.centre_mm],
            quaternions=[rr.Quaternion(xyzw=q)], colors=[(200, 200, 200)],
            labels=[ev.label]))

    def _ground_truth(self, ev: GroundTruthEvent) -> None:
        self._time(ev.step, ev.move, ev.t_s)
        self._last_truth = ev
        pts = list(ev.lights_mm)[:2] + [ev.gripper_mm]
        self._rows.add("points3d", paths.ARM_GRIPPER, pts)
        self._trajectory.append(tuple(ev.gripper_mm))
        joints = ev.joint_positions_mm
        if len(joints):
            chain = np.asarray([tuple(p) for p in joints] + [tuple(ev.gripper_mm)], np.float32)
            self._rows.add("strips3d", paths.ARM_CHAIN, [chain])
        temps = ev.tube_temperature_c
        if temps:
            self._name_series(paths.TEMPERATURES, [f"joint {j + 1}" for j in range(len(temps))])
            self._rows.add("scalars", paths.TEMPERATURES, temps)

    # ------------------------------------------------------------------ context
    def __enter__(self) -> "RerunView":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Real cameras for a real (or emulated) arm: OpenCV ``VideoCapture`` sources.

A source is a device index (``"0"``), a video file, or a stream URL (the emulator's
``http://127.0.0.1:PORT/camera1.mjpg``). OpenCV's FFmpeg backend waits about 30 s by
default when a stream does not open or stops sending; here both waits are set from
``camera.open_timeout_s`` and ``camera.read_timeout_s``.

Devices and streams are read by a background thread that keeps only the newest frame
(so the driver's and FFmpeg's buffers never fill with old ones); ``grab`` returns the
``camera.flush_frames``-th frame that *arrived after it was called*, so a frame exposed
before the arm settled is never taken. Files are read frame by frame on demand. A
source that opens with another size than ``width_px`` x ``height_px``, or delivers no
frame in time, is an ``ArmError``. Frames come out monochrome uint8 (H, W).

A source that does not open is told as what happened: for a stream URL the address is
asked once more (``why_not_open``): connection refused, the server's HTTP status (404),
no answer, unknown host; else how long the open took. FFmpeg's and OpenCV's own log
lines (``[http @ 0x...] Stream ends prematurely``, ``[ WARN:0@...] global cap.cpp``) are
kept off the terminal (``quiet_opencv``): every failure they describe is one of ours.
"""

from __future__ import annotations

import os
import socket
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import cv2
import numpy as np

from softarm_cli.errors import ArmError


def quiet_opencv() -> None:
    """Keep FFmpeg's and OpenCV's own log lines off stderr (a user's own
    OPENCV_FFMPEG_LOGLEVEL / OPENCV_LOG_LEVEL win: set one to see them). OpenCV reads
    the FFmpeg level when its FFmpeg backend first starts, so this runs before the
    first capture is made, not on import."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET
    if "OPENCV_LOG_LEVEL" not in os.environ:
        from cv2.utils import logging as cv_logging

        cv_logging.setLogLevel(cv_logging.LOG_LEVEL_FATAL)  # its failures are told by us


def why_not_open(source: str, timeout_s: float) -> str | None:
    """Why a stream URL did not open, asked of it once more (blocks up to ``timeout_s``):
    "connection refused ...", "the server answered HTTP 404 Not Found", ...; None for a
    source that is not http(s) or answers 200 (then FFmpeg could not read what came)."""
    url = urllib.parse.urlsplit(source)
    if url.scheme not in ("http", "https"):
        return None
    where = url.netloc or source
    try:
        with urllib.request.urlopen(source, timeout=timeout_s) as reply:
            kind = reply.headers.get("Content-Type") or "no content type"
            return f"{where} answers HTTP {reply.status} with {kind}, which is not a video stream"
    except urllib.error.HTTPError as exc:
        return f"the server at {where} answered HTTP {exc.code} {exc.reason}"
    except urllib.error.URLError as exc:
        why = exc.reason
    except OSError as exc:  # a timeout or reset while reading the headers
        why = exc
    if isinstance(why, ConnectionRefusedError):
        return f"connection refused: nothing listens at {where}"
    if isinstance(why, socket.gaierror):
        return f"unknown host {url.hostname}"
    if isinstance(why, (TimeoutError, socket.timeout)):
        return f"{where} gave no answer within {timeout_s:g} s"
    return f"{where}: {getattr(why, 'strerror', None) or why}"


def _gray(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 3:
        return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    return frame


class CameraSource:
    """One OpenCV camera. ``grab()`` blocks until a fresh frame or the read timeout."""

    def __init__(self, number: int, cam_cfg) -> None:
        self.number = number
        self.source = str(cam_cfg.source).strip()
        self.size = (int(cam_cfg.height_px), int(cam_cfg.width_px))
        self.read_timeout_s = float(cam_cfg.read_timeout_s)
        self.flush_frames = int(cam_cfg.flush_frames)
        self._name = f"camera {number} ({self.source})"
        if not self.source:
            raise ArmError(f"camera{number}.source is empty; give a device index, video file or "
                           f"stream URL (--camera{number} SOURCE)")
        self._is_file = "://" not in self.source and not self.source.isdigit()
        if self._is_file and not Path(self.source).is_file():
            raise ArmError(f"{self._name}: no such video file (or give a device index or a "
                           "stream URL)")
        target: int | str = int(self.source) if self.source.isdigit() else self.source
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(cam_cfg.open_timeout_s * 1000),
                  cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(self.read_timeout_s * 1000)]
        backend = cv2.CAP_ANY if isinstance(target, int) else cv2.CAP_FFMPEG
        quiet_opencv()
        t0 = time.monotonic()
        self._cap = cv2.VideoCapture(target, backend, params)
        if not self._cap.isOpened():
            took = time.monotonic() - t0
            why = why_not_open(self.source, float(cam_cfg.open_timeout_s))
            if why is None and took < 0.9 * cam_cfg.open_timeout_s:
                why = f"it did not open (gave up after {took:.1f} s)"
            elif why is None:
                why = (f"it did not open within camera{number}.open_timeout_s = "
                       f"{cam_cfg.open_timeout_s:g} s")
            raise ArmError(f"{self._name}: {why}")
        if isinstance(target, int):  # a device: ask for the size, then check what it gives
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[1])
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[0])
        self._cond = threading.Condition()
        self._latest: np.ndarray | None = None
        self._seq = 0
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if not self._is_file:
            self._thread = threading.Thread(target=self._reader, daemon=True,
                                            name=f"camera{number}")
            self._thread.start()
        try:  # the first frame: it arrives, and has the configured size
            self.grab(flush=1, timeout_s=max(self.read_timeout_s, cam_cfg.open_timeout_s))
        except BaseException:
            self.close()
            raise

    def _reader(self) -> None:
        misses = 0
        while not self._stop.is_set():
            ok, frame = self._cap.read()
            if not ok or frame is None:
                misses += 1
                if misses >= 3:  # FFmpeg already waited read_timeout_s for each
                    with self._cond:
                        self._error = "stopped delivering frames"
                        self._cond.notify_all()
                    return
                continue
            misses = 0
            with self._cond:
                self._latest = frame
                self._seq += 1
                self._cond.notify_all()

    def _check(self, frame: np.ndarray) -> np.ndarray:
        img = _gray(frame)
        if img.shape[:2] != self.size:
            h, w = img.shape[:2]
            n = self.number
            raise ArmError(f"{self._name} gives {w}x{h} frames; camera{n}.width_px x "
                           f"camera{n}.height_px = {self.size[1]}x{self.size[0]} is configured")
        return np.ascontiguousarray(img, dtype=np.uint8)

    def mark(self) -> int:
        """The frame count now: frames after it are fresh."""
        with self._cond:
            return self._seq

    def grab(self, since: int | None = None, flush: int | None = None,
             timeout_s: float | None = None) -> np.ndarray:
        """A frame that arrived after ``since`` (default: now), the ``flush``-th such one
        (default camera.flush_frames). Blocks up to the read timeout; ArmError after it."""
        flush = self.flush_frames if flush is None else flush
        timeout_s = self.read_timeout_s if timeout_s is None else timeout_s
        if self._is_file:
            frame = None
            for _ in range(flush):
                ok, frame = self._cap.read()
                if not ok:
                    raise ArmError(f"{self._name}: the video file has no more frames")
            return self._check(frame)
        with self._cond:
            start = self._seq if since is None else since
            deadline = time.monotonic() + timeout_s
            while self._seq < start + flush and self._error is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            if self._seq < start + flush:
                why = self._error or f"no frame within {timeout_s:g} s"
                raise ArmError(f"{self._name}: {why} (camera{self.number}.read_timeout_s)")
            frame = self._latest
        return self._check(frame)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.read_timeout_s + 1.0)
        self._cap.release()


class CameraPair:
    """Both cameras; ``grab()`` takes a fresh frame from each, counted from one instant."""

    def __init__(self, cfg) -> None:
        self.cameras: list[CameraSource] = []
        try:
            for i, cam in enumerate((cfg.camera1, cfg.camera2), start=1):
                self.cameras.append(CameraSource(i, cam))
        except BaseException:
            self.close()
            raise

    def grab(self) -> tuple[np.ndarray, ...]:
        marks = [c.mark() for c in self.cameras]
        return tuple(c.grab(since=m) for c, m in zip(self.cameras, marks))

    def close(self) -> None:
        for c in self.cameras:
            try:
                c.close()
            except Exception:  # noqa: BLE001 - release the other camera regardless
                pass

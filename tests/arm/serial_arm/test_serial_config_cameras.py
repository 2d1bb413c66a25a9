"""Config keys and CLI options of the serial arm, and the OpenCV camera sources: a video
file, the emulator's MJPEG stream, a wrong resolution and a stream that sends nothing."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli.arm.cameras import CameraPair, CameraSource
from softarm_cli.cli import app
from softarm_cli.config import load_config
from softarm_cli.errors import ArmError, ConfigError

REPO = Path(__file__).resolve().parents[3]
runner = CliRunner()


def test_serial_toml_loads_and_port_may_be_one_or_five():
    cfg = load_config(REPO / "configs" / "serial.toml")
    assert cfg.arm.backend == "serial" and cfg.arm.port == "/dev/ttyUSB0"
    assert (cfg.camera1.source, cfg.camera2.source) == ("0", "1")
    five = load_config(None, ['arm.port=["a", "b", "c", "d", "e"]'])
    assert five.arm.port == ("a", "b", "c", "d", "e")
    for bad in ('arm.port=["a", "b"]', "arm.port=3", 'arm.port=""'):
        with pytest.raises(ConfigError) as err:
            load_config(None, [bad])
        assert "arm.port" in str(err.value) and "list of 5" in str(err.value)


def test_port_option_needs_one_or_five(tmp_path):
    res = runner.invoke(app, ["train", "--arm", "serial", "--port", "a,b", "--steps", "1",
                              "--out", str(tmp_path / "x.mcap")])
    assert res.exit_code == 2
    assert "--port" in res.output and "five" in res.output
    assert not (tmp_path / "x.mcap").exists()


def test_a_missing_port_is_one_line_and_no_recording(tmp_path, softarm_exe):
    import subprocess

    out = tmp_path / "x.mcap"
    res = subprocess.run([softarm_exe, "train", "--arm", "serial", "--port", str(tmp_path / "no"),
                          "--steps", "1", "--out", str(out)], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "cannot open serial port" in res.stderr
    assert "dialout" in res.stderr and not out.exists()


def test_ports_lists_as_json():
    res = runner.invoke(app, ["ports", "--json"])
    assert res.exit_code == 0
    found = json.loads(res.output)
    assert isinstance(found, list) and all("device" in p for p in found)


def _cam_cfg(source: str, w: int = 565, h: int = 350, read_timeout: float = 1.0):
    cfg = load_config(None, [f'camera1.source="{source}"', f"camera1.width_px={w}",
                             f"camera1.height_px={h}", f"camera1.read_timeout_s={read_timeout}",
                             "camera1.open_timeout_s=2.0"])
    return cfg.camera1


def test_a_video_file_is_read_frame_by_frame_and_its_size_checked(tmp_path):
    path = tmp_path / "cam.avi"
    # MJPG wants an even width: a 564x350 camera
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (564, 350), False)
    for k in range(4):
        img = np.zeros((350, 564), np.uint8)
        cv2.circle(img, (100 + 50 * k, 175), 6, 255, -1)
        wr.write(img)
    wr.release()
    cam = CameraSource(1, _cam_cfg(str(path), w=564))  # opening reads frame 0
    try:
        frame = cam.grab(flush=1)
        assert frame.shape == (350, 564) and frame.dtype == np.uint8
        ys, xs = np.nonzero(frame > 200)
        assert abs(xs.mean() - 150) < 2  # frame 1: the light at x = 150
    finally:
        cam.close()
    with pytest.raises(ArmError) as err:
        CameraSource(1, _cam_cfg(str(path), w=640, h=480))
    assert "564x350 frames" in str(err.value) and "640x480 is configured" in str(err.value)
    with pytest.raises(ArmError) as err:
        CameraSource(1, _cam_cfg(str(tmp_path / "none.avi")))
    assert "no such video file" in str(err.value)


def test_the_emulator_stream_gives_fresh_frames(make_emulator):
    emu = make_emulator()
    cfg = load_config(None, [f'camera1.source="{emu.camera_urls[0]}"',
                             f'camera2.source="{emu.camera_urls[1]}"'])
    pair = CameraPair(cfg)
    try:
        marks = [c.mark() for c in pair.cameras]
        t0 = time.monotonic()
        frames = pair.grab()
        assert all(c.mark() >= m + cfg.camera1.flush_frames for c, m in zip(pair.cameras, marks))
        assert time.monotonic() - t0 < 1.0
        for f in frames:
            assert f.shape == (350, 565) and f.max() > cfg.vision.threshold  # lights in view
    finally:
        pair.close()
    with pytest.raises(ArmError) as err:
        CameraSource(2, load_config(None, [f'camera2.source="{emu.camera_urls[1]}"',
                                           "camera2.width_px=640"]).camera2)
    assert "640x350 is configured" in str(err.value)


def test_a_stream_that_sends_no_frame_fails_within_its_timeouts():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]
    held = []

    def accept():  # answer with the MJPEG headers, then say nothing
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            conn.recv(4096)
            conn.sendall(b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; "
                         b"boundary=FRAME\r\n\r\n")
            held.append(conn)

    threading.Thread(target=accept, daemon=True).start()
    t0 = time.monotonic()
    try:
        with pytest.raises(ArmError) as err:
            CameraSource(1, _cam_cfg(f"http://127.0.0.1:{port}/camera1.mjpg", read_timeout=1.0))
    finally:
        srv.close()
        for c in held:
            c.close()
    took = time.monotonic() - t0
    assert took < 12.0  # not FFmpeg's default 30 s
    assert "camera 1" in str(err.value)

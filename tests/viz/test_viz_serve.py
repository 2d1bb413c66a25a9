"""`--view serve` / `softarm replay --serve`: the web viewer answers on its port on
localhost; in headless Chromium (when installed) it shows both camera views."""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
import urllib.request
from pathlib import Path

import pytest

from softarm_cli.viz.replay import replay
from softarm_cli.viz.view import RerunView

# one xdist worker for the viz modules: the session's short real run (conftest.py's
# `recording`) is then made once, not once per worker
pytestmark = pytest.mark.xdist_group("viz-recording")

CHROMIUM = os.environ.get("SOFTARM_CHROMIUM", "/usr/bin/chromium")


def _get(port: int) -> tuple[int, str]:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
        return r.status, r.read().decode("utf-8", "replace")


def _refused(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(2)
        return s.connect_ex(("127.0.0.1", port)) != 0


def _own_address() -> str | None:
    """This host's address on its default route (a UDP connect sends nothing)."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("192.0.2.1", 9))
            addr = s.getsockname()[0]
    except OSError:
        return None
    return None if addr.startswith("127.") else addr


def test_live_view_serves_the_web_viewer_on_localhost(events, free_port):
    web, grpc = free_port(), free_port()
    v = RerunView("serve", web_port=web, grpc_port=grpc)
    try:
        for e in events[:40]:
            v.emit(e)
        v.flush()
        status, body = _get(web)
        assert status == 200
        assert "<html" in body.lower() and "rerun" in body.lower()
        assert v.url == (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1"
                         f"%3A{grpc}%2Fproxy")
        assert v.url in v.message
        # bound to localhost, not every interface (where the host has another address)
        addr = _own_address()
        if addr is not None:
            for port in (web, grpc):
                with socket.socket() as s:
                    s.settimeout(1)
                    assert s.connect_ex((addr, port)) != 0, f"port {port} open on {addr}"
    finally:
        v.close()
    assert _refused(web) and _refused(grpc)  # close() stops the server


def test_replay_serve_answers_while_it_holds(recording, free_port):
    web, grpc = free_port(), free_port()
    ready = threading.Event()
    got: dict = {}

    def run():
        got["result"] = replay(recording, "serve", web_port=web, grpc_port=grpc, hold=3.0,
                               on_ready=lambda r: ready.set())

    t = threading.Thread(target=run)
    t.start()
    try:
        assert ready.wait(60), "replay did not finish logging"
        status, body = _get(web)
        assert status == 200 and "<html" in body.lower()
    finally:
        t.join(60)
    assert got["result"].url.startswith(f"http://127.0.0.1:{web}/")
    assert got["result"].frames > 0
    assert _refused(web)


def _camera_views_drawn(png: Path) -> str | None:
    """Why the screenshot does not show both camera views with the neural map drawn
    over their frames, or None when it does."""
    import cv2
    import numpy as np

    img = cv2.imread(str(png))
    if img is None:
        return "no screenshot"
    rgb = img[:, :, ::-1].astype(int)
    h, w, _ = rgb.shape
    # The layout puts camera 1 and camera 2 side by side at the top left: each must
    # show its frame (the simulator's are dark) with the map's yellow neurons over it.
    for x0, x1 in ((0.02, 0.34), (0.38, 0.70)):
        region = rgb[int(0.12 * h):int(0.42 * h), int(x0 * w):int(x1 * w)]
        if np.median(region.mean(axis=2)) >= 80:
            return "no camera frame there"
        yellow = (region[..., 0] > 200) & (region[..., 1] > 180) & (region[..., 2] < 140)
        if yellow.sum() <= 100:
            return "no neural map drawn over the frame"
    return None


@pytest.mark.slow
def test_headless_chromium_shows_both_camera_views(recording, free_port, tmp_path):
    """The recipe of DESIGN.md: Debian's chromium driven by playwright, WebGL renderer.
    The viewer gets 20 s to load, then up to 18 s more on a busy machine (it decodes
    the frames in WASM on a software rasteriser)."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    pw = pytest.importorskip("playwright.sync_api")
    web, grpc = free_port(), free_port()
    ready = threading.Event()
    thread = threading.Thread(target=lambda: replay(
        recording, "serve", web_port=web, grpc_port=grpc, hold=45.0,
        on_ready=lambda r: ready.set()))
    thread.start()
    try:
        assert ready.wait(60)
        url = (f"http://127.0.0.1:{web}/?url=rerun%2Bhttp://127.0.0.1:{grpc}/proxy"
               "&renderer=webgl")
        flags = ["--no-sandbox", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
        shot = tmp_path / "viewer.png"
        with pw.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=flags)
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(url)
            time.sleep(20)  # the WASM bundle loads, then the data streams in
            deadline = time.monotonic() + 18
            while True:
                page.screenshot(path=str(shot), timeout=90_000)  # slow on a busy machine
                why = _camera_views_drawn(shot)
                if why is None or time.monotonic() > deadline:
                    break
                time.sleep(5)
            text = page.evaluate("() => document.body.innerText")
            browser.close()
        keep = os.environ.get("SOFTARM_SCREENSHOT")
        if keep:
            shutil.copyfile(shot, keep)
        assert why is None, f"{why}; the page says: {text[:200]}"
    finally:
        thread.join(120)

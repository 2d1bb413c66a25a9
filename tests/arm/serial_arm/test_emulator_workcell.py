"""The emulator hosting the grasp workcell (``emulator.workcell``), on real pseudo-terminals
and real HTTP: the control channel places the cylinder (by seed, at coordinates), knocks
it over and removes it, and the MJPEG cameras show it where the channel's state says
(vision finds it there); the error replies; RemoteWorkcell over the same channel; a
SerialArm still drives the plant and sees the cylinder through its cameras;
``softarm emulate --workcell`` prints the channel's URL."""

from __future__ import annotations

import json
import math
import signal
import socket
import subprocess
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from softarm_cli.arm.factory import make_arm
from softarm_cli.arm.protocol import Workcell
from softarm_cli.arm.serial.workcell import RemoteWorkcell
from softarm_cli.config import load_config
from softarm_cli.errors import ArmError
from softarm_cli.experiments import EXPERIMENTS
from softarm_cli.vision.cylinder import locate_cylinder

from .conftest import host_config

# one xdist worker for this module, so that its module fixture (emu) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("emulator-workcell")

CFG = load_config()
PLACE = EXPERIMENTS.get("grasp-demo").place  # the grasp demo's placement rule
PRESSURES = [33.6, 46.8, 50.3, 38.0, 36.0]  # inside the targets' and the roll range, psi


@pytest.fixture(scope="module")
def emu(make_module_emulator):
    """One emulator with the workcell for this module (each test places anew)."""
    return make_module_emulator("emulator.workcell=true", place=PLACE)


def _ask(url: str, method: str = "POST") -> tuple[int, dict]:
    """(HTTP status, the JSON reply) of one channel request."""
    req = urllib.request.Request(url, method=method, data=b"" if method == "POST" else None)
    try:
        with urllib.request.urlopen(req, timeout=30) as resp:
            return resp.status, json.loads(resp.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def _frames(emu) -> list[np.ndarray]:
    """One frame of each camera, over HTTP, decoded as the host would (grey)."""
    out = []
    for url in emu.camera_urls:
        jpeg = urllib.request.urlopen(url.replace(".mjpg", ".jpg"), timeout=10).read()
        out.append(cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE))
    return out


def _locate(images):
    w = CFG.workcell
    return locate_cylinder(images, (CFG.camera1, CFG.camera2), w.detect_min_grey,
                           CFG.vision.threshold, w.detect_min_area_px, w.detect_min_elongation)


def _lean_deg(axis) -> float:
    return math.degrees(math.acos(min(1.0, abs(axis[2]))))


def test_a_placement_by_seed_is_seen_by_both_cameras_where_the_state_says(emu):
    base = emu.workcell_url
    assert base == emu.camera_urls[0].rsplit("/", 1)[0] + "/workcell"  # the cameras' port
    status, placed = _ask(f"{base}/place?seed=3")
    assert status == 200 and placed["reachable"] is True
    assert abs(placed["tilt_deg"]) <= CFG.workcell.max_tilt_deg
    status, again = _ask(f"{base}/place?seed=3")
    # a seed is one posture of the probe arm; its tubes' hysteresis remembers the last
    # one, so a placement repeated straight after lands within a few mm of the first
    assert np.linalg.norm(np.subtract(again["centre_mm"], placed["centre_mm"])) < 5.0
    status, state = _ask(f"{base}/state", "GET")
    assert status == 200 and state["pads_touching"] == [False, False]
    assert np.allclose(state["centre_mm"], again["centre_mm"], atol=1.0)
    fix = _locate(_frames(emu))
    assert fix.ok, fix.reason
    assert np.linalg.norm(np.subtract(fix.centre_mm, state["centre_mm"])) < 5.0
    status, far = _ask(f"{base}/place?seed=3&reachable=0")
    assert status == 200 and far["reachable"] is False
    assert np.hypot(*far["centre_mm"][:2]) > np.hypot(*placed["centre_mm"][:2]) + 400.0


def test_a_placement_at_coordinates_stands_there_in_the_frames(emu):
    status, placed = _ask(f"{emu.workcell_url}/place?x=720&y=-60&z=880&tilt_deg=-6")
    assert status == 200, placed
    assert placed["centre_mm"] == [720.0, -60.0, 880.0] and placed["tilt_deg"] == -6.0
    _, state = _ask(f"{emu.workcell_url}/state", "GET")
    assert np.allclose(state["centre_mm"], (720.0, -60.0, 880.0), atol=1.0)
    assert _lean_deg(state["axis"]) == pytest.approx(6.0, abs=0.5)
    fix = _locate(_frames(emu))
    assert fix.ok, fix.reason
    assert np.linalg.norm(np.subtract(fix.centre_mm, state["centre_mm"])) < 5.0


def test_a_knock_lays_it_down_and_remove_takes_it_out_of_view(emu):
    base = emu.workcell_url
    _ask(f"{base}/place?seed=4")
    t0 = _ask(f"{base}/state", "GET")[1]["t_s"]
    status, down = _ask(f"{base}/knock")
    assert status == 200, down
    assert _lean_deg(down["axis"]) > 60.0
    assert down["t_s"] > t0  # the physics brought it down on the arm's clock
    status, err = _ask(f"{base}/knock")
    assert status == 409
    assert err == {"error": "POST /workcell/knock: nothing stands on the pedestal to knock "
                            "over; place the cylinder first"}
    _ask(f"{base}/place?seed=4")
    assert _locate(_frames(emu)).ok
    status, gone = _ask(f"{base}/remove")
    assert status == 200 and np.hypot(*gone["centre_mm"][:2]) > 2000.0
    fix = _locate(_frames(emu))
    assert not fix.ok and fix.reason == "camera 1: missing; camera 2: missing"


@pytest.mark.parametrize("method, path, status, error", [
    ("POST", "/workcell/fly", 404, "unknown command POST /workcell/fly; allowed: "
     "POST /workcell/place?seed=N[&reachable=0], "
     "POST /workcell/place?x=..&y=..&z=..[&tilt_deg=..], "
     "POST /workcell/remove, POST /workcell/knock, GET /workcell/state"),
    ("GET", "/workcell/place?seed=1", 405, "/workcell/place takes POST, not GET"),
    ("POST", "/workcell/state", 405, "/workcell/state takes GET, not POST"),
    ("POST", "/workcell/place", 400, "POST /workcell/place needs seed=N [&reachable=0|1] (a "
     "random placement where the arm reaches), or x=..&y=..&z=.. (centre, mm, world frame) "
     "[&tilt_deg=..]"),
    ("POST", "/workcell/place?seed=-2", 400,
     "POST /workcell/place: seed='-2': a whole number >= 0"),
    ("POST", "/workcell/place?seed=1&reachable=yes", 400,
     "POST /workcell/place: reachable='yes': 0 or 1"),
    ("POST", "/workcell/place?seed=1&x=3", 400, "POST /workcell/place: seed or x, y, z, not "
     "both; allowed: seed=N [&reachable=0|1] (a random placement where the arm reaches), or "
     "x=..&y=..&z=.. (centre, mm, world frame) [&tilt_deg=..]"),
    ("POST", "/workcell/place?x=700&y=0", 400, "POST /workcell/place: missing z: x, y and z "
     "go together (centre, mm, world frame)"),
    ("POST", "/workcell/place?x=700&y=0&z=up", 400,
     "POST /workcell/place: z='up': a finite number (mm)"),
    ("POST", "/workcell/place?x=700&y=0&z=800&tilt_deg=30", 400, "POST /workcell/place: "
     "tilt_deg = 30: at most 15.1 deg either way (at 20.1 the cylinder tips over its plate's "
     "edge)"),
    ("POST", "/workcell/place?x=700&y=0&z=800&speed=2", 400, "POST /workcell/place: unknown "
     "argument 'speed'; allowed: seed=N [&reachable=0|1] (a random placement where the arm "
     "reaches), or x=..&y=..&z=.. (centre, mm, world frame) [&tilt_deg=..]"),
    ("POST", "/workcell/remove?now=1", 400, "POST /workcell/remove takes no arguments (got now)"),
])
def test_a_bad_request_is_one_line_saying_what_is_allowed(emu, method, path, status, error):
    root = emu.workcell_url.rsplit("/", 1)[0]
    assert _ask(root + path, method) == (status, {"error": error})


def test_an_emulator_without_a_workcell_says_to_start_it_with_one(make_emulator):
    emu = make_emulator()
    assert emu.workcell_url is None
    root = emu.camera_urls[0].rsplit("/", 1)[0]
    for method, path in (("GET", "/workcell/state"), ("POST", "/workcell/place?seed=1")):
        assert _ask(root + path, method) == (404, {
            "error": "this emulator hosts no workcell; start it with `softarm emulate "
                     "--workcell` (emulator.workcell = true)"})
    with pytest.raises(ArmError, match=r"answered 404: this emulator hosts no workcell"):
        RemoteWorkcell(root + "/workcell", CFG).cylinder_pose()


def test_remote_workcell_is_the_protocol_over_the_channel(emu):
    cell = RemoteWorkcell(emu.workcell_url, CFG)
    assert isinstance(cell, Workcell)
    _, direct = _ask(f"{emu.workcell_url}/place?seed=7")
    placed = cell.place(7)
    assert placed.reachable  # seed 7 again: within the probe's hysteresis of the first
    assert np.linalg.norm(np.subtract(placed.centre_mm, direct["centre_mm"])) < 5.0
    pose = cell.cylinder_pose()
    assert np.allclose(pose.centre_mm, placed.centre_mm, atol=1.0) and pose.t_s > 0
    assert cell.pads_touching() == (False, False)
    at = cell.place_at((700.0, 20.0, 860.0), tilt_deg=5.0)
    assert at.centre_mm == (700.0, 20.0, 860.0) and at.tilt_deg == 5.0
    cell.disturb("knock")
    assert _lean_deg(cell.cylinder_pose().axis) > 60.0
    with pytest.raises(ArmError) as err:
        cell.disturb("knock")
    assert str(err.value) == (f"workcell channel POST {emu.workcell_url}/knock: the emulator "
                              "answered 409: POST /workcell/knock: nothing stands on the "
                              "pedestal to knock over; place the cylinder first")
    with pytest.raises(ArmError, match="mishap 'kick' is not known; allowed: knock"):
        cell.disturb("kick")
    cell.remove()
    assert np.hypot(*cell.cylinder_pose().centre_mm[:2]) > 2000.0
    cell.close()


def test_a_fresh_emulator_places_as_the_simulated_demo_for_the_same_seeds(make_emulator):
    """The same seeds in the same order give the same placements as a SimWorkcell of the
    direct simulator (the serial demo's ground truth is the simulated demo's)."""
    from softarm_cli.arm.sim import SimArm
    from softarm_cli.arm.sim.workcell import SimWorkcell

    seeds = [(4, True), (9, True), (2, False), (7, True)]
    with SimArm(CFG, seed=5, workcell=True) as arm:
        sim = SimWorkcell(arm, CFG, lambda rng: PLACE(CFG, rng))
        direct = [sim.place(s, r) for s, r in seeds]
        sim.close()
    remote = RemoteWorkcell(make_emulator("emulator.workcell=true", place=PLACE).workcell_url,
                            CFG)
    assert [remote.place(s, r) for s, r in seeds] == direct


def test_remote_workcell_names_the_url_when_nothing_answers():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}/workcell"
    with pytest.raises(ArmError) as err:
        RemoteWorkcell(url, CFG).place(1)
    assert str(err.value) == (f"workcell channel POST {url}/place?seed=1&reachable=1: connection "
                              f"refused: nothing listens at 127.0.0.1:{port} (is `softarm "
                              "emulate --workcell` running?)")
    with socket.socket() as mute:  # accepts connections (the backlog), never answers
        mute.bind(("127.0.0.1", 0))
        mute.listen(1)
        url = f"http://127.0.0.1:{mute.getsockname()[1]}/workcell"
        with pytest.raises(ArmError) as err:
            RemoteWorkcell(url, CFG, timeout_s=0.5).remove()
    assert str(err.value) == f"workcell channel POST {url}/remove: no reply within 0.5 s"
    with pytest.raises(ArmError, match="not an http:// URL"):
        RemoteWorkcell("/dev/pts/3", CFG)


@pytest.mark.slow
def test_a_serial_arm_drives_the_workcell_plant_and_its_cameras_see_the_cylinder(emu):
    """The plant with the workcell still serves position work: the host commands and
    settles it through the pty, and the MJPEG frames it takes show a placed cylinder."""
    cell = RemoteWorkcell(emu.workcell_url, CFG)
    arm = make_arm(host_config(emu))  # connects and goes home: clear of the cylinder
    try:
        placed = cell.place(3)
        fix = _locate(arm.capture().images)  # frames taken after the reply show it
        assert fix.ok, fix.reason
        assert np.linalg.norm(np.subtract(fix.centre_mm, placed.centre_mm)) < 5.0
        angles0 = np.array(arm.ground_truth().joint_angles_deg)
        arm.command(PRESSURES)
        assert arm.settle().settled
        truth = arm.ground_truth()
        assert np.allclose(truth.measured_pressures_psi, PRESSURES, atol=0.3)
        assert np.abs(np.array(truth.joint_angles_deg) - angles0).max() > 5.0  # it moved
    finally:
        arm.close()
        cell.remove()


@pytest.mark.slow
def test_softarm_emulate_workcell_prints_the_channel_url_fourth(softarm_exe):
    emu = subprocess.Popen([softarm_exe, "emulate", "--workcell"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        lines = [emu.stdout.readline().strip() for _ in range(4)]
        port = lines[1].split(":")[2].split("/")[0]
        assert lines[3] == f"http://127.0.0.1:{port}/workcell", lines
        status, placed = _ask(f"{lines[3]}/place?seed=2")
        assert status == 200 and placed["reachable"] is True  # the demo's rule is in
        emu.send_signal(signal.SIGINT)
        assert emu.wait(timeout=20) == 0
        assert "Traceback" not in emu.stderr.read()
    finally:
        if emu.poll() is None:
            emu.kill()

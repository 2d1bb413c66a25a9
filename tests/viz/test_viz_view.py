"""The live Rerun view, read back from the .rrd it saves (rerun.chunk.RrdReader and
`rerun rrd verify`): entity paths, frames and points per step, scalars and timelines
against the events that went in."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr

from softarm_cli.config import CameraConfig, ViewConfig
from softarm_cli.errors import UsageError
from softarm_cli.record import codec
from softarm_cli.record import events as ev
from softarm_cli.viz import paths
from softarm_cli.viz.rrd import read_rrd, verify_rrd
from softarm_cli.viz.view import (RerunView, default_replay_mode, frame_budget_bytes,
                                  parse_mode, rerun_executable)

# one xdist worker for the viz modules: the session's short real run (conftest.py's
# `recording`) is then made once, not once per worker
pytestmark = pytest.mark.xdist_group("viz-recording")

CAM = paths.CAMERAS


def _save(path, events, batch=1, view=None, scene=None, recording_id="test-run"):
    with RerunView(f"save:{path}", view, scene=scene, recording_id=recording_id,
                   batch=batch) as v:
        for e in events:
            v.emit(e)
    return v


def _of(events, cls):
    return [e for e in events if type(e) is cls]


@pytest.fixture(scope="module")
def saved(tmp_path_factory, events, cfg):
    path = tmp_path_factory.mktemp("view") / "live.rrd"
    v = _save(path, events, scene=cfg)
    return path, read_rrd(path), v


def test_the_file_verifies_and_holds_a_recording_and_its_blueprint(saved):
    path, rrd, _ = saved
    done = verify_rrd(path)
    assert done.returncode == 0, done.stderr
    assert [(s.application_id, s.recording_id) for s in rrd.recordings] == [("softarm", "test-run")]
    assert len(rrd.blueprints) == 1


def test_entity_paths(saved, events):
    _, rrd, _ = saved
    want = {paths.ARM_GRIPPER, paths.ARM_TRAJECTORY, paths.ARM_TARGET, paths.ARM_MOUNT,
            *paths.ARM_CAMERAS, paths.ERROR, paths.STEP_ERROR, paths.FINE_MOVES, paths.TOLERANCE,
            paths.PRESSURES, paths.TEMPERATURES}
    if _of(events, ev.Note):
        want.add(paths.NOTES)
    for cam in CAM:
        want |= {f"{cam}/{sub}" for sub in (paths.IMAGE, paths.LIGHTS, paths.TARGET,
                                            *paths.REACH, paths.MAP_NEURONS, paths.MAP_EDGES)}
    missing = want - rrd.entities()
    assert not missing


def test_one_video_sample_per_camera_and_observation(saved, events):
    """Live frames are H.264-encoded per camera: one VideoStream sample per observation at
    its step, move and arm time, a keyframe at each step's first observation, and the
    samples decode back to the frames that went in (lossy: within a grey level or so)."""
    _, rrd, v = saved
    obs = _of(events, ev.Observation)
    assert v.frames_logged == 2 * len(obs)
    first_of_step = [k == 0 or o.step != obs[k - 1].step for k, o in enumerate(obs)]
    for i, cam in enumerate(CAM):
        ent = f"{cam}/{paths.IMAGE}"
        rows = rrd.rows(ent, "VideoStream:sample")
        assert [r.times["move"] for r in rows] == [o.move for o in obs]
        assert [r.times["step"] for r in rows] == [o.step for o in obs]
        np.testing.assert_allclose([r.times["arm_time"] for r in rows], [o.t_s for o in obs],
                                   atol=1e-9)
        assert [codec.is_keyframe(r.value) for r in rows] == first_of_step
        assert [k[0] for k in rrd.values(ent, "VideoStream:is_keyframe")] == first_of_step
        assert rrd.static_value(ent, "VideoStream:codec") == [rr.VideoCodec.H264.value]
        dec = codec.VideoDecoder(565, 350)
        for r, o in zip(rows, obs):
            img = dec.decode(r.value)
            assert img.shape == o.frames[i].shape
            assert np.abs(img.astype(int) - o.frames[i]).mean() < 1.5


def test_raw_frames_stay_images_without_encoding(tmp_path, events, cfg):
    """view.encode_frames = false: the frames are logged as they are, as Image."""
    obs = _of(events, ev.Observation)[:3]
    path = tmp_path / "raw.rrd"
    _save(path, obs, view=ViewConfig(encode_frames=False), scene=cfg)
    rrd = read_rrd(path)
    for cam in CAM:
        assert len(rrd.rows(f"{cam}/{paths.IMAGE}", "Image:buffer")) == len(obs)
        assert not rrd.rows(f"{cam}/{paths.IMAGE}", "VideoStream:sample")


def test_detected_lights_per_observation(saved, events):
    _, rrd, _ = saved
    obs = _of(events, ev.Observation)
    for i, cam in enumerate(CAM):
        rows = rrd.rows(f"{cam}/{paths.LIGHTS}", "Points2D:positions")
        assert len(rows) == len(obs)
        for r, o in zip(rows, obs):
            det = o.detections[i]
            assert r.times["move"] == o.move
            np.testing.assert_allclose(np.reshape(r.value, (-1, 2)),
                                       np.reshape(det.lights_px, (-1, 2)), rtol=1e-6)


def test_neural_map_in_both_cameras_every_step(saved, events):
    _, rrd, _ = saved
    maps = _of(events, ev.NeuralMapEvent)
    for i, cam in enumerate(CAM):
        neurons = rrd.rows(f"{cam}/{paths.MAP_NEURONS}", "Points2D:positions")
        edges = rrd.rows(f"{cam}/{paths.MAP_EDGES}", "LineStrips2D:strips")
        assert [r.times["step"] for r in neurons] == [m.step for m in maps]
        assert [r.times["step"] for r in edges] == [m.step for m in maps]
        for rn, re_, m in zip(neurons, edges, maps):
            xy = np.asarray(m.w_px)[:, 2 * i:2 * i + 2]
            np.testing.assert_allclose(rn.value, xy, rtol=1e-6)  # x1, y1 / x2, y2
            assert len(re_.value) == len(m.edges)
            a, b = m.edges[-1]
            np.testing.assert_allclose(re_.value[-1], [xy[a], xy[b]], rtol=1e-6)


def test_target_and_reach_overlays(saved, events):
    _, rrd, _ = saved
    targets, moves = _of(events, ev.Target), _of(events, ev.Move)
    truth = {g.move: g for g in _of(events, ev.GroundTruthEvent)}
    for i, cam in enumerate(CAM):
        rows = rrd.rows(f"{cam}/{paths.TARGET}", "Points2D:positions")
        assert [r.times["move"] for r in rows] == [t.move for t in targets]
        for r, t in zip(rows, targets):
            np.testing.assert_allclose(r.value, [t.u[2 * i:2 * i + 2]], rtol=1e-6)
        for sub in paths.REACH:  # a flat clear of the last reach at every target
            clears = rrd.rows(f"{cam}/{sub}", "Clear:is_recursive")
            assert [(r.times["move"], r.value) for r in clears] == \
                [(t.move, [False]) for t in targets]
        points = rrd.rows(f"{cam}/{paths.REACH_POINTS}", "Points2D:positions")
        assert [r.times["move"] for r in points] == [m.move for m in moves]
        assert [len(r.value) for r in points] == [m.index + 1 for m in moves]
        for r, m in zip(points, moves):  # the last point is where this move ended
            np.testing.assert_allclose(r.value[-1], m.u[2 * i:2 * i + 2], rtol=1e-6)
        strips = rrd.rows(f"{cam}/{paths.REACH_PATH}", "LineStrips2D:strips")
        assert [r.times["move"] for r in strips] == [m.move for m in moves if m.index > 0]
    arm_targets = rrd.rows(paths.ARM_TARGET, "Points3D:positions")
    assert len(arm_targets) == len(targets)
    for r, t in zip(arm_targets, targets):
        np.testing.assert_allclose(r.value, [truth[t.move].gripper_mm], rtol=1e-6)


def test_scalars_per_move_and_per_step(saved, events):
    _, rrd, _ = saved
    moves, steps = _of(events, ev.Move), _of(events, ev.StepSummary)
    err = rrd.rows(paths.ERROR, "Scalars:scalars")
    assert [r.times["move"] for r in err] == [m.move for m in moves]
    assert [r.value for r in err] == [[m.error_px, m.error_euclid_px, m.tolerance_px]
                                      for m in moves]
    assert rrd.values(paths.FINE_MOVES, "Scalars:scalars") == [[s.fine_moves] for s in steps]
    assert rrd.values(paths.TOLERANCE, "Scalars:scalars") == [[s.tolerance_px] for s in steps]
    assert rrd.values(paths.STEP_ERROR, "Scalars:scalars") == [
        [s.coarse_error_px, s.final_error_px] for s in steps]
    assert [r.times["step"] for r in rrd.rows(paths.TOLERANCE, "Scalars:scalars")] == \
        [s.step for s in steps]
    cmds = _of(events, ev.PressureCommandEvent)
    assert rrd.values(paths.PRESSURES, "Scalars:scalars") == [list(c.pressures_psi) for c in cmds]
    truth = _of(events, ev.GroundTruthEvent)
    assert rrd.values(paths.TEMPERATURES, "Scalars:scalars") == [
        list(g.tube_temperature_c) for g in truth]
    assert rrd.static_value(paths.PRESSURES, "SeriesLines:names") == [
        f"joint {j + 1}" for j in range(len(cmds[0].pressures_psi))]


def test_arm_from_ground_truth(saved, events):
    _, rrd, _ = saved
    truth = _of(events, ev.GroundTruthEvent)
    rows = rrd.rows(paths.ARM_GRIPPER, "Points3D:positions")
    assert len(rows) == len(truth)
    for r, g in zip(rows, truth):
        np.testing.assert_allclose(r.value, [*g.lights_mm, g.gripper_mm], rtol=1e-6)
    trail = rrd.rows(paths.ARM_TRAJECTORY, "LineStrips3D:strips")
    assert trail  # once a step, the gripper's recent positions
    last = trail[-1].value[0]
    np.testing.assert_allclose(last[-1], truth[-1].gripper_mm, rtol=1e-6)


def test_notes_become_text_log(tmp_path, events):
    note = ev.Note(2, 5, 7.5, "warning", "settle timeout on purpose")
    rrd = read_rrd(_save(tmp_path / "n.rrd", [note]).mode.path)
    rows = rrd.rows(paths.NOTES, "TextLog:text")
    assert [(r.value, r.times["move"]) for r in rows] == [(["settle timeout on purpose"], 5)]
    assert rrd.values(paths.NOTES, "TextLog:level") == [["WARN"]]


def test_batched_rows_are_the_rows_logged_one_by_one(tmp_path, events):
    """Replay sends rows in chunks (send_columns); the file must not differ in content."""
    a = read_rrd(_save(tmp_path / "a.rrd", events, batch=1).mode.path)
    b = read_rrd(_save(tmp_path / "b.rrd", events, batch=64).mode.path)
    assert a.temporal.keys() == b.temporal.keys()
    for key in a.temporal:
        ra, rb = a.temporal[key], b.temporal[key]
        assert [(r.times, r.value) for r in ra] == [(r.times, r.value) for r in rb], key
    assert a.static.keys() == b.static.keys()


def test_neural_map_every_k_steps(tmp_path, events):
    rrd = read_rrd(_save(tmp_path / "m.rrd", events, view=ViewConfig(map_every=3)).mode.path)
    steps = [r.times["step"] for r in rrd.rows(f"{CAM[0]}/{paths.MAP_NEURONS}",
                                               "Points2D:positions")]
    assert steps == [m.step for m in _of(events, ev.NeuralMapEvent) if m.step % 3 == 0]


def test_two_views_coexist(tmp_path, events):
    """Each view has its own stream: interleaved emits land in their own file."""
    half = len(events) // 2
    with RerunView(f"save:{tmp_path / 'one.rrd'}", recording_id="one") as one, \
            RerunView(f"save:{tmp_path / 'two.rrd'}", recording_id="two") as two:
        for i, e in enumerate(events):
            (one if i < half else two).emit(e)
    r1, r2 = read_rrd(one.mode.path), read_rrd(two.mode.path)
    assert r1.recordings[0].recording_id == "one" and r2.recordings[0].recording_id == "two"
    moves1 = {r.times["move"] for r in r1.rows(paths.PRESSURES, "Scalars:scalars")}
    moves2 = {r.times["move"] for r in r2.rows(paths.PRESSURES, "Scalars:scalars")}
    cmds = _of(events, ev.PressureCommandEvent)
    assert moves1 | moves2 == {c.move for c in cmds}
    assert max(moves1) <= min(moves2)


def test_modes_and_the_display_fallback(tmp_path, monkeypatch):
    assert parse_mode("spawn").kind == "spawn"
    assert parse_mode("save:out/run.rrd").path.name == "run.rrd"
    for bad in ("bogus", "save:run.mcap", "save:"):
        with pytest.raises(UsageError):
            parse_mode(bad)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not __import__("sys").platform.startswith("linux"):
        pytest.skip("display detection is by environment on Linux only")
    assert default_replay_mode(tmp_path / "run.mcap") == f"save:{tmp_path / 'run.rrd'}"
    with pytest.raises(UsageError, match="no display"):
        RerunView("spawn")
    v = RerunView("spawn", spawn_fallback=tmp_path / "fallback.rrd")
    v.close()
    assert v.mode.kind == "save" and (tmp_path / "fallback.rrd").exists()
    assert "no display" in v.message and "rerun " in v.message
    monkeypatch.setenv("DISPLAY", ":0")
    assert default_replay_mode(tmp_path / "run.mcap") == "spawn"


def test_memory_budget_grows_with_the_history():
    cams = (CameraConfig(), CameraConfig(width_px=320, height_px=240))
    small = frame_budget_bytes(ViewConfig(history_frames=100), cams)
    large = frame_budget_bytes(ViewConfig(history_frames=300), cams)
    assert large - small == 200 * (565 * 350 + 320 * 240)  # one byte a pixel, every camera


def test_the_rerun_program_is_this_environments():
    """Serve, spawn and verify run the `rerun` that rerun-sdk installed here, never
    another version found on PATH."""
    exe = rerun_executable()
    assert exe is not None and Path(exe).resolve().is_relative_to(Path(sys.prefix).resolve())
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60)
    assert rr.__version__ in out.stdout

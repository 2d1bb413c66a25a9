"""`softarm replay`: the recording of a short real `softarm train` (conftest.py), back
into Rerun through the same view as the live one; truncated files; what the reader
hands it; the replay benchmark's counts."""

from __future__ import annotations

import dataclasses
import shutil

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from mcap.reader import make_reader

from softarm_cli.config import dump_toml
from softarm_cli.errors import RecordingError
from softarm_cli.record import codec, topics
from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder
from softarm_cli.benchmarks.bench_replay import bench_replay, train_recording
from softarm_cli.viz.replay import REPLAY_KINDS, replay
from softarm_cli.viz.rrd import read_rrd, verify_rrd
from softarm_cli.viz import paths
from softarm_cli.viz.view import RerunView

from .conftest import STEPS

# one xdist worker for the viz modules: the session's short real run (conftest.py's
# `recording`) is then made once, not once per worker
pytestmark = pytest.mark.xdist_group("viz-recording")


def _camera_units(path, topic):
    with open(path, "rb") as f:
        return [CompressedVideo.FromString(m.data).data
                for _s, _c, m in make_reader(f).iter_messages(topics=[topic])]


def _camera_pngs(path, topic):
    with open(path, "rb") as f:
        return [CompressedImage.FromString(m.data).data
                for _s, _c, m in make_reader(f).iter_messages(topics=[topic])]


@pytest.fixture(scope="module")
def replayed(tmp_path_factory, recording):
    out = tmp_path_factory.mktemp("replay") / "run.rrd"
    result = replay(recording, f"save:{out}", hold=False)
    return result, read_rrd(out)


@pytest.fixture(scope="module")
def live(tmp_path_factory, events, cfg):
    out = tmp_path_factory.mktemp("live") / "live.rrd"
    with RerunView(f"save:{out}", cfg.view, scene=cfg) as v:
        for e in events:
            v.emit(e)
    return read_rrd(out)


def test_replay_result_and_file(replayed, events):
    result, rrd = replayed
    obs = [e for e in events if isinstance(e, ev.Observation)]
    assert result.frames == 2 * len(obs)
    assert result.steps == STEPS and not result.truncated
    assert result.events == sum(not isinstance(e, ev.NetworkSnapshot) for e in events)
    assert f"rerun {result.rrd}" in result.message and not result.warnings
    assert verify_rrd(result.rrd).returncode == 0
    assert len(rrd.blueprints) == 1


def test_replay_logs_what_the_live_view_logs(replayed, live):
    """One code path: every row but the frames' bytes is the same, timelines included."""
    _, rep = replayed
    images = {f"/{c}/{paths.IMAGE}" for c in paths.CAMERAS}
    keys = {k for k in live.temporal if k[0] not in images}
    assert keys == {k for k in rep.temporal if k[0] not in images}
    for key in keys:
        a = [(r.times, r.value) for r in live.temporal[key]]
        b = [(r.times, r.value) for r in rep.temporal[key]]
        assert a == b, key


def test_replay_frames_are_the_recorded_video_samples(replayed, live, recording, events):
    """Straight from the MCAP: the H.264 access units as recorded, not decoded, not
    re-encoded, one VideoStream sample per observation and camera at its time, keyframes
    flagged; they decode to exactly the frames the reader decodes."""
    _, rep = replayed
    obs = [e for e in events if isinstance(e, ev.Observation)]
    for i, (cam, topic) in enumerate(zip(paths.CAMERAS, topics.CAMERA_TOPICS)):
        ent = f"{cam}/{paths.IMAGE}"
        samples = rep.values(ent, "VideoStream:sample")
        assert samples == _camera_units(recording, topic)
        assert [k[0] for k in rep.values(ent, "VideoStream:is_keyframe")] == \
            [codec.is_keyframe(s) for s in samples]
        live_rows = live.rows(ent, "VideoStream:sample")
        rep_rows = rep.rows(ent, "VideoStream:sample")
        assert [r.times for r in live_rows] == [r.times for r in rep_rows]
        dec = codec.VideoDecoder(565, 350)
        for s, o in zip(samples, obs):
            np.testing.assert_array_equal(dec.decode(s), o.frames[i])


def test_png_recording_replays_as_encoded_images(tmp_path, cfg, events):
    """record.frames = "png": the PNG bytes go to Rerun as EncodedImage, as recorded."""
    path = tmp_path / "png.mcap"
    rec = McapRecorder(path, dump_toml(cfg), {"seed": 3}, frames="png")
    for e in events:
        rec.emit(e)
    rec.close()
    out = tmp_path / "png.rrd"
    result = replay(path, f"save:{out}", hold=False)
    rrd = read_rrd(out)
    obs = [e for e in events if isinstance(e, ev.Observation)]
    assert result.frames == 2 * len(obs)
    for i, (cam, topic) in enumerate(zip(paths.CAMERAS, topics.CAMERA_TOPICS)):
        ent = f"{cam}/{paths.IMAGE}"
        blobs = rrd.values(ent, "EncodedImage:blob")
        assert blobs == _camera_pngs(path, topic)
        assert not rrd.rows(ent, "VideoStream:sample")
        assert rrd.static_value(ent, "EncodedImage:media_type") == ["image/png"]
        for b, o in list(zip(blobs, obs))[::7]:
            pb = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED)
            np.testing.assert_array_equal(pb, o.frames[i])


def test_truncated_recording_replays_what_is_readable(tmp_path, cfg, events):
    """A copy taken while the recorder is still writing (as if killed): the steps it
    flushed replay, the rest is reported."""
    live_path = tmp_path / "live.mcap"
    rec = McapRecorder(live_path, dump_toml(cfg), {"seed": 3})
    cut = next(i for i, e in enumerate(events) if isinstance(e, ev.Target) and e.step == 6)
    for e in events[:cut + 3]:  # step 6 has begun but not finished
        rec.emit(e)
    killed = tmp_path / "killed.mcap"
    shutil.copyfile(live_path, killed)
    rec.close()

    out = tmp_path / "killed.rrd"
    result = replay(killed, f"save:{out}", hold=False)
    assert result.truncated
    assert any("cut off" in w for w in result.warnings)  # the reader's finding
    assert "truncated" in result.warnings[-1] and "up to step" in result.warnings[-1]
    assert result.steps == 6  # steps 0-5 were flushed at their StepSummary
    rrd = read_rrd(out)
    steps = [r.times["step"] for r in rrd.rows(paths.FINE_MOVES, "Scalars:scalars")]
    assert steps == list(range(6))
    notes = rrd.values(paths.NOTES, "TextLog:text")
    assert any("truncated" in n[0] for n in notes)
    assert verify_rrd(out).returncode == 0


def test_not_a_recording(tmp_path):
    """The reader's one-line RecordingError, before any view is made."""
    out = tmp_path / "x.rrd"
    with pytest.raises(RecordingError, match="does not exist"):
        replay(tmp_path / "nope.mcap", f"save:{out}", hold=False)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not mcap at all" * 10)
    with pytest.raises(RecordingError, match="not an MCAP file") as exc:
        replay(junk, f"save:{out}", hold=False)
    assert "\n" not in str(exc.value)
    assert not out.exists()


def test_replay_reads_every_drawn_event_in_emit_order(recording, events):
    """What replay feeds the view: the reader's events, snapshots left out, frames the
    recorded H.264 units (never decoded), which decode to the very pixels the live view
    got (codec.decode_frame: each unit carries its chain from the step's keyframe)."""
    got = list(open_recording(recording).events(REPLAY_KINDS, encoded_frames=True))
    want = [e for e in events if not isinstance(e, ev.NetworkSnapshot)]
    assert [type(e) for e in got] == [type(e) for e in want]
    n_obs = 0
    for a, b in zip(want, got):
        assert (a.step, a.move, a.t_s) == (b.step, b.move, b.t_s)
        if isinstance(b, ev.Observation):
            n_obs += 1
            assert all(type(f) is codec.VideoUnit for f in b.frames) and len(b.frames) == 2
            for fa, fb in zip(a.frames, b.frames):
                np.testing.assert_array_equal(codec.decode_frame(fb), fa)
            assert dataclasses.replace(a, frames=()) == dataclasses.replace(b, frames=())
        elif not isinstance(b, ev.NeuralMapEvent):  # arrays: compared in the .rrd tests
            assert a == b
    assert n_obs > 0


def test_default_mode_without_a_display_saves_beside_the_recording(tmp_path, recording,
                                                                  monkeypatch):
    if not __import__("sys").platform.startswith("linux"):
        pytest.skip("display detection is by environment on Linux only")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    mcap = tmp_path / "run7.mcap"
    shutil.copyfile(recording, mcap)
    result = replay(mcap, hold=False)
    assert result.mode == f"save:{tmp_path / 'run7.rrd'}"
    assert (tmp_path / "run7.rrd").exists()
    assert f"rerun {tmp_path / 'run7.rrd'}" in result.message


def test_bench_counts_what_the_recording_holds(recording, events, tmp_path):
    """The replay benchmark's numbers are the recording's: every camera frame in the MCAP
    logged once, every drawn event, every step; the rates are those counts over the
    time it reports, the sizes those of the two files."""
    rrd_path = tmp_path / "bench.rrd"
    res = bench_replay(recording, out=rrd_path)
    with open(recording, "rb") as f:
        camera_msgs = sum(1 for _ in make_reader(f).iter_messages(
            topics=list(topics.CAMERA_TOPICS)))
    assert camera_msgs > 0 and res["frames"] == camera_msgs
    assert res["events"] == sum(not isinstance(e, ev.NetworkSnapshot) for e in events)
    assert res["steps"] == STEPS
    assert res["frames_per_s"] == pytest.approx(res["frames"] / res["seconds"], rel=0.01)
    assert res["events_per_s"] == pytest.approx(res["events"] / res["seconds"], rel=0.01)
    assert res["mcap_mb"] == round(recording.stat().st_size / 2**20, 1)
    assert res["rrd_mb"] == round(rrd_path.stat().st_size / 2**20, 1)
    rrd = read_rrd(rrd_path)  # the frames counted are in the file
    assert sum(len(rrd.rows(f"{cam}/{paths.IMAGE}", "VideoStream:sample"))
               for cam in paths.CAMERAS) == camera_msgs


@pytest.mark.slow
def test_bench_trains_a_real_run_when_given_none(tmp_path):
    """Without a recording the benchmark makes one with `softarm train` and says so."""
    said = []
    path = train_recording(tmp_path / "made.mcap", 2, say=said.append)
    assert "softarm train --steps 2" in said[0]
    steps = [e.step for e in open_recording(path).events((ev.StepSummary,))]
    assert steps == [0, 1]

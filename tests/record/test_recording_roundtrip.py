"""Write a hand-built run with McapRecorder and read it back with open_recording:
every event, metadata record and snapshot must come back exactly."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import shutil

import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader

from softarm_cli.errors import RecordingError, UsageError
from softarm_cli.record import codec
from softarm_cli.record import events as ev
from softarm_cli.record import topics
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder


def test_every_event_comes_back_exactly_and_in_order(run_file, run_events, assert_same):
    rec = open_recording(run_file)
    assert not rec.truncated and rec.warnings == []
    back = list(rec.events())
    assert len(back) == len(run_events)
    for i, (a, b) in enumerate(zip(run_events, back)):
        assert_same(a, b, f"event {i}")


def test_frames_are_pixel_exact_uint8_one_per_camera(run_file, run_events):
    written = [e for e in run_events if isinstance(e, ev.Observation)]
    read = list(open_recording(run_file).events(kinds=(ev.Observation,)))
    assert len(read) == len(written) > 0
    for a, b in zip(written, read):
        assert len(b.frames) == 2
        for fa, fb in zip(a.frames, b.frames):
            assert fb.dtype == np.uint8 and fb.shape == (350, 565)
            assert np.array_equal(fa, fb)
    # camera k's frame is camera k's, not swapped
    assert not np.array_equal(read[0].frames[0], read[0].frames[1])


@pytest.mark.parametrize("cut", [False, True], ids=["finished", "truncated"])
def test_encoded_frames_are_the_recorded_png_bytes(tmp_path, run_file, run_events, assert_same,
                                                   cut):
    """events(encoded_frames=True): the same events, frames the PNG bytes as recorded,
    which decode to exactly the written frames; for a finished and a cut-off file."""
    path, written = run_file, run_events
    if cut:  # a copy taken while the recorder is still writing step 2 (as if killed)
        stop = next(i for i, e in enumerate(run_events) if isinstance(e, ev.Target)
                    and e.step == 2)
        live = tmp_path / "live.mcap"
        rec = McapRecorder(live, "k = 1", {}, frames="png")
        for e in run_events[:stop + 4]:
            rec.emit(e)
        path = tmp_path / "killed.mcap"
        shutil.copyfile(live, path)
        rec.close()
    r = open_recording(path)
    assert r.truncated is cut
    decoded = list(r.events())
    encoded = list(r.events(encoded_frames=True))
    assert len(encoded) == len(decoded) > 0
    if cut:
        assert len(encoded) < len(written)
        assert [e.step for e in encoded if isinstance(e, ev.StepSummary)] == [0, 1]
    n_obs = 0
    for i, (w, a, b) in enumerate(zip(written, decoded, encoded)):
        assert type(b) is type(w), f"event {i}"
        if not isinstance(b, ev.Observation):
            assert_same(w, b, f"event {i}")
            continue
        n_obs += 1
        assert type(b.frames) is tuple and len(b.frames) == 2
        assert all(type(f) is bytes and f.startswith(b"\x89PNG\r\n\x1a\n") for f in b.frames)
        assert_same(dataclasses.replace(w, frames=()), dataclasses.replace(b, frames=()),
                    f"event {i}")
        for k, (fw, fa, fb) in enumerate(zip(w.frames, a.frames, b.frames)):
            assert_same(fw, codec.decode_png(fb), f"event {i} frame {k}")
            assert_same(fa, codec.decode_png(fb), f"event {i} frame {k}")
    assert n_obs > 0
    if not cut:  # byte for byte the CompressedImage.data of the camera messages
        recorded = {t: [] for t in topics.CAMERA_TOPICS}
        with open(path, "rb") as f:
            for _s, c, m in make_reader(f).iter_messages(topics=topics.CAMERA_TOPICS):
                recorded[c.topic].append(CompressedImage.FromString(m.data).data)
        obs = [e for e in encoded if isinstance(e, ev.Observation)]
        for k, t in enumerate(topics.CAMERA_TOPICS):
            assert [o.frames[k] for o in obs] == recorded[t]


def test_kinds_filter_returns_only_those_kinds_in_order(run_file, run_events, assert_same):
    kinds = (ev.Move, ev.StepSummary)
    want = [e for e in run_events if isinstance(e, kinds)]
    got = list(open_recording(run_file).events(kinds=kinds))
    assert len(got) == len(want)
    for a, b in zip(want, got):
        assert_same(a, b)


def test_snapshots_listed_and_loaded(run_file, run_events, assert_same):
    rec = open_recording(run_file)
    snaps = [e for e in run_events if isinstance(e, ev.NetworkSnapshot)]
    periodic = [s for s in snaps if not s.final]
    final = [s for s in snaps if s.final]
    assert rec.snapshots() == [(s.step, f"{topics.SNAPSHOT_ATTACHMENT_PREFIX}{s.step:06d}.npz")
                               for s in periodic] + [(final[0].step, topics.FINAL_SNAPSHOT)]
    assert_same(rec.load_snapshot(), final[0])
    assert_same(rec.load_snapshot("final"), final[0])
    assert_same(rec.load_snapshot("last"), final[0])
    assert_same(rec.load_snapshot(periodic[-1].step), periodic[-1])
    assert_same(rec.load_snapshot(0), periodic[0])
    with pytest.raises(RecordingError, match="no network snapshot at step 1"):
        rec.load_snapshot(1)
    with pytest.raises(UsageError):
        rec.load_snapshot("best")


def test_final_falls_back_to_last_periodic_snapshot(tmp_path, make_run, write_run, assert_same):
    events = make_run(steps=3, seed=2, final=False)
    rec = open_recording(write_run(tmp_path / "nofinal.mcap", events))
    last = [e for e in events if isinstance(e, ev.NetworkSnapshot)][-1]
    assert_same(rec.load_snapshot("final"), last)
    assert any("no final network snapshot" in w for w in rec.warnings)


def test_metadata_config_and_run_info(run_file):
    rec = open_recording(run_file)
    assert rec.config_toml == "[plant]\njoints = 5\n"
    assert rec.metadata[topics.META_CONFIG] == {"toml": "[plant]\njoints = 5\n"}
    info = rec.run_info
    assert info["seed"] == "7"
    assert info["command_line"] == "softarm train"
    assert info["start_time"][:2] == "20"
    for key, dist in [("softarm", "softarm"), ("mujoco", "mujoco"), ("numpy", "numpy"),
                      ("mcap", "mcap"), ("rerun", "rerun-sdk")]:
        assert info[f"version.{key}"] == importlib.metadata.version(dist)
    assert info["version.opencv"] != "not installed"
    assert all(isinstance(v, str) for md in rec.metadata.values() for v in md.values())


def test_message_counts_per_topic(run_file, run_events):
    counts = open_recording(run_file).message_counts
    n_obs = sum(isinstance(e, ev.Observation) for e in run_events)
    assert counts[topics.CAMERA_TOPICS[0]] == counts[topics.CAMERA_TOPICS[1]] == n_obs
    assert counts[topics.LIGHTS] == n_obs
    assert counts[topics.MOVE] == sum(isinstance(e, ev.Move) for e in run_events)
    assert counts[topics.STEP] == 3


def test_numpy_values_are_recorded_as_plain_numbers(tmp_path):
    f = np.arange(350 * 565, dtype=np.uint8).reshape(350, 565)
    obs = ev.Observation(np.int64(0), np.int64(0), np.float64(0.25), "pose", (f, f.T.copy()),
                         (ev.LightDetection(np.int32(1), "ok", (np.array([1.5, 2.5]),),
                                            (np.float32(3.5),)),),
                         np.array([1.0, 2.0, 3.0, 4.0]), None, np.bool_(True), np.float32(0.5))
    move = ev.Move(0, 0, 0.25, "coarse", 0, np.array([1.0, 2.0, 3.0]), (np.float64(0.1),) * 3,
                   (1.0, 2.0, 3.0, 4.0), np.float64(2.0), 3.0, np.float64(2.5), np.bool_(True))
    rec = McapRecorder(tmp_path / "np.mcap", "", {}, frames="png")
    rec.emit(obs)
    rec.emit(move)
    rec.close()
    o, m = open_recording(tmp_path / "np.mcap").events()
    assert o.step == 0 and type(o.step) is int and o.t_s == 0.25 and type(o.t_s) is float
    assert o.u == (1.0, 2.0, 3.0, 4.0) and type(o.u) is tuple
    assert o.detections[0].lights_px == ((1.5, 2.5),) and o.detections[0].areas_px == (3.5,)
    assert o.settled is True and o.settle_s == 0.5
    assert np.array_equal(o.frames[1], f.T)
    assert m.pressures_psi == (1.0, 2.0, 3.0) and m.reached is True and m.error_px == 2.0


def test_recorder_is_a_closable_sink(tmp_path):
    rec = McapRecorder(tmp_path / "sub" / "dir" / "c.mcap", "x = 1", {})
    rec.emit(ev.Note(0, 0, 0.0, "info", "hello"))
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RecordingError, match="closed"):
        rec.emit(ev.Note(0, 0, 0.0, "info", "late"))
    (note,) = open_recording(tmp_path / "sub" / "dir" / "c.mcap").events()
    assert note == ev.Note(0, 0, 0.0, "info", "hello")


def test_recorder_refuses_what_it_cannot_record(tmp_path):
    rec = McapRecorder(tmp_path / "bad.mcap", "", {})
    with pytest.raises(RecordingError, match="uint8"):
        rec.emit(ev.Observation(0, 0, 0.0, "pose", (np.zeros((4, 4), np.float32),), (), None,
                                None, True, 0.0))
    with pytest.raises(RecordingError, match="negative"):
        rec.emit(ev.Note(0, 0, -1.0, "info", "before time"))
    with pytest.raises(RecordingError, match="dtype object"):
        rec.emit(ev.NetworkSnapshot(0, 0, 0.0, {"x": np.array([{}, 1], dtype=object)}))
    with pytest.raises(RecordingError, match="cannot record a str"):
        rec.emit("not an event")
    rec.close()


def test_unknown_kind_is_a_usage_error(run_file):
    with pytest.raises(UsageError, match="kinds"):
        list(open_recording(run_file).events(kinds=(int,)))


def test_message_without_a_newer_optional_field_still_reads():
    """Recordings made before GroundTruthEvent.joint_positions_mm existed decode with ()."""
    from softarm_cli.record import codec
    from softarm_cli.record.events import GroundTruthEvent

    ev = GroundTruthEvent(3, 7, 1.5, (1.0,) * 5, (20.0,) * 5, ((1.0, 2.0, 3.0),) * 2,
                          (1.0, 2.0, 3.0), ((0.0, 0.0, 1900.0),))
    obj = codec.event_json(ev)
    assert codec.event_from_json(GroundTruthEvent, obj) == ev
    del obj["joint_positions_mm"]
    old = codec.event_from_json(GroundTruthEvent, obj)
    assert old.joint_positions_mm == () and old.gripper_mm == ev.gripper_mm
    del obj["gripper_mm"]  # a required field stays required
    import pytest
    with pytest.raises(KeyError):
        codec.event_from_json(GroundTruthEvent, obj)

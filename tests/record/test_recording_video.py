"""Camera frames as video (``record.frames = "video"``, the default): the mode switch and
its old key, keyframe placement and decoding from any step, a run killed with SIGKILL
mid-step, the lights found again in decoded frames, the size a frame costs. Real runs
of the simulated arm through the CLI; the files are read back with the mcap library
and softarm's reader."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import breakup_chunk
from typer.testing import CliRunner

from softarm_cli.benchmarks.bench_video import light_shifts
from softarm_cli.cli import app
from softarm_cli.config import config_from_toml, dump_toml, load_config
from softarm_cli.errors import ConfigError
from softarm_cli.record import codec, topics
from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording
from softarm_cli.record.writer import McapRecorder

# one xdist worker for this module, so that its module fixture (video_run) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("recording-video")

runner = CliRunner()
STEPS = 30


# ----------------------------------------------------------------- the mode switch


def test_frames_default_to_video_and_take_three_values():
    assert load_config(None).record.frames == "video"
    for mode in ("video", "png", "none"):
        assert load_config(None, [f"record.frames={mode}"]).record.frames == mode
    with pytest.raises(ConfigError, match="record.frames: 'mp4' is not allowed; choose one "
                                          "of video, png, none"):
        load_config(None, ["record.frames=mp4"])


def test_the_old_key_still_reads_in_configs_overrides_and_recorded_configs(tmp_path):
    # --set, as the README and older sweep specs spell it
    assert load_config(None, ["record.camera_frames=true"]).record.frames == "png"
    assert load_config(None, ["record.camera_frames=false"]).record.frames == "none"
    # a config file and a recorded config of an older recording
    old = tmp_path / "old.toml"
    old.write_text("[record]\ncamera_frames = false\n")
    assert load_config(old).record.frames == "none"
    assert config_from_toml("[record]\ncamera_frames = true\n").record.frames == "png"
    # an override of either spelling wins over the file's
    assert load_config(old, ["record.frames=video"]).record.frames == "video"
    new = tmp_path / "new.toml"
    new.write_text('[record]\nframes = "video"\n')
    assert load_config(new, ["record.camera_frames=false"]).record.frames == "none"
    # both in one table: they must agree
    both = tmp_path / "both.toml"
    both.write_text('[record]\nframes = "png"\ncamera_frames = true\n')
    assert load_config(both).record.frames == "png"
    both.write_text('[record]\nframes = "video"\ncamera_frames = false\n')
    with pytest.raises(ConfigError, match="camera_frames = false contradicts frames = 'video'"):
        load_config(both)
    with pytest.raises(ConfigError, match="expected true or false, got 'yes'.*old spelling"):
        load_config(None, ["record.camera_frames=yes"])
    # what is written back is today's key only
    dumped = dump_toml(load_config(old))
    assert 'frames = "none"' in dumped and "camera_frames" not in dumped


def test_bad_mode_on_the_command_line_is_one_line_exit_2(tmp_path):
    res = runner.invoke(app, ["train", "--steps", "1", "--out", str(tmp_path / "x.mcap"),
                              "--set", "record.frames=gif"])
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    (line,) = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert "record.frames" in line and "video, png, none" in line
    assert not (tmp_path / "x.mcap").exists()


# ----------------------------------------------------------------- a real video run


@pytest.fixture(scope="module")
def video_run(tmp_path_factory, train_run):
    return train_run(tmp_path_factory.mktemp("video") / "run.mcap", STEPS,
                     "run.snapshot_every=10")


def _camera_messages(path):
    """{topic: [(log_time, sequence, CompressedVideo)]} and the camera channels."""
    out = {t: [] for t in topics.CAMERA_TOPICS}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, m in reader.iter_messages(topics=list(topics.CAMERA_TOPICS)):
            assert schema.name == "foxglove.CompressedVideo" and schema.encoding == "protobuf"
            out[channel.topic].append((m.log_time, m.sequence, CompressedVideo.FromString(m.data)))
    channels = [c for c in summary.channels.values() if c.topic in topics.CAMERA_TOPICS]
    return out, channels


@pytest.mark.slow
def test_one_h264_message_per_observation_keyframe_at_every_step(video_run):
    rec = open_recording(video_run)
    assert rec.frames == "video" and not rec.warnings
    obs = list(rec.events((ev.Observation,), encoded_frames=True))
    msgs, channels = _camera_messages(video_run)
    assert {c.metadata["width_px"] for c in channels} == {"565"}
    assert {c.metadata["height_px"] for c in channels} == {"350"}
    first_of_step = [k == 0 or o.step != obs[k - 1].step for k, o in enumerate(obs)]
    assert sum(first_of_step) == STEPS
    for cam, topic in enumerate(topics.CAMERA_TOPICS):
        assert len(msgs[topic]) == len(obs)
        for (log_time, _seq, m), o, first in zip(msgs[topic], obs, first_of_step):
            assert log_time == int(o.t_s * 1e9)
            assert m.timestamp.seconds * 10**9 + m.timestamp.nanos == log_time
            assert (m.frame_id, m.format) == (f"camera{cam + 1}", "h264")
            assert m.data.startswith(b"\x00\x00\x00\x01") or m.data.startswith(b"\x00\x00\x01")
            nals = codec.nal_types(m.data)
            slices = [n for n in nals if n in (1, 5)]
            assert len(slices) == 1  # one picture per message (one slice: no threads split)
            # a keyframe (IDR with its SPS and PPS) exactly at each step's first observation
            assert codec.is_keyframe(m.data) == first
            assert bytes(o.frames[cam]) == m.data  # encoded reads give the unit as stored


@pytest.mark.slow
def test_decoding_can_start_at_any_step(video_run):
    """A fresh decoder fed a camera's messages from the first observation of step k on
    gives exactly the frames a decoder from the start gives, for every k."""
    rec = open_recording(video_run)
    decoded = list(rec.events((ev.Observation,)))  # from the start, by the reader
    msgs, _ = _camera_messages(video_run)
    starts = [k for k, o in enumerate(decoded) if k == 0 or o.step != decoded[k - 1].step]
    for cam, topic in enumerate(topics.CAMERA_TOPICS):
        units = [m.data for _t, _s, m in msgs[topic]]
        for k in starts:
            dec = codec.VideoDecoder(565, 350)
            end = next((s for s in starts if s > k), len(units))
            for j in range(k, end):  # the whole step, from its keyframe
                np.testing.assert_array_equal(dec.decode(units[j]), decoded[j].frames[cam])
        # and a decoder started at a step's second frame has nothing to start from
        second = next(k + 1 for k in starts if k + 1 < len(units) and k + 1 not in starts)
        with pytest.raises(Exception):
            codec.VideoDecoder(565, 350).decode(units[second])


@pytest.mark.slow
def test_lights_found_again_in_decoded_frames_within_a_tenth_of_a_pixel(video_run):
    """Issue 19 item 3 on a 30-step default run (docs/recording.md gives the 300-step
    numbers): vision run again on the decoded frames finds every light within 0.1 px of
    the recorded detection (made on the lossless frame) at the 99th percentile, per
    light and camera, and loses none."""
    rec = open_recording(video_run)
    vision = config_from_toml(rec.config_toml).vision
    shifts: dict[tuple[int, int], list[float]] = {}
    for o in rec.events((ev.Observation,)):
        for det in o.detections:
            for k, d in enumerate(light_shifts([det], o.frames, vision)):
                shifts.setdefault((det.camera, k), []).append(d)
    assert {c for c, _ in shifts} == {1, 2} and {k for _, k in shifts} == {0, 1}
    for key, d in shifts.items():
        d = np.asarray(d)
        assert np.isfinite(d).all(), f"camera {key[0]} light {key[1]}: a light was lost"
        assert np.percentile(d, 99) <= 0.1, (key, np.percentile(d, 99))


@pytest.mark.slow
def test_frame_bytes_fit_the_size_budget(video_run):
    """Issue 19 item 4, scaled from the short run by this rule: a 1500-step default run
    may take 60 MB. Without frames (record.frames = "none") it takes 16.6 MB (measured,
    docs/recording.md) and makes 5.9 observations a step, which leaves
    (60 - 16.6) MB / (1500 x 5.9) = 4.9 kB a observation for both cameras' frames. The
    short run's camera messages must average at most that (H.264 does not shrink in the
    chunk's zstd, so message bytes are file bytes), and the whole file at most its share
    of 60 MB by steps."""
    msgs, _ = _camera_messages(video_run)
    n_obs = len(msgs[topics.CAMERA_TOPICS[0]])
    frame_bytes = sum(len(m.SerializeToString()) for t in msgs.values() for _l, _s, m in t)
    budget = (60e6 - 16.6e6) / (1500 * 5.9)
    assert frame_bytes / n_obs <= budget, (frame_bytes / n_obs, budget)
    assert video_run.stat().st_size <= 60e6 * STEPS / 1500


def _evaluated_and_resumed(run, tmp_path, targets: int, more_steps: int):
    """`evaluate RUN` (``targets`` targets) and `train --resume RUN` for ``more_steps``
    steps both succeed; the resumed run's recording, opened."""
    res = runner.invoke(app, ["evaluate", str(run), "--targets", str(targets), "--json"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "resumed.mcap"
    res = runner.invoke(app, ["train", "--resume", str(run), "--steps", str(STEPS + more_steps),
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    return open_recording(out)


@pytest.mark.slow
def test_report_evaluate_resume_read_a_video_run(video_run, tmp_path):
    res = runner.invoke(app, ["report", str(video_run), "--json", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "r" / "neural-map.png").exists()
    rec = _evaluated_and_resumed(video_run, tmp_path, targets=2, more_steps=3)
    assert rec.frames == "video"
    steps = sorted({o.step for o in rec.events((ev.Observation,))})
    assert steps == list(range(STEPS, STEPS + 3))


def test_report_draws_the_map_over_a_decoded_frame_that_is_not_a_keyframe(tmp_path,
                                                                             make_run):
    """codec.decode_frame of an encoded read: a unit after the keyframe decodes through
    its chain, to what the reader's own decoder gives."""
    events = make_run(steps=2, seed=3, frame_shape=(40, 61))  # odd width: padded, cropped
    path = tmp_path / "v.mcap"
    with McapRecorder(path, "a = 1", {}, frames="video") as rec:
        for e in events:
            rec.emit(e)
    r = open_recording(path)
    decoded = list(r.events((ev.Observation,)))
    encoded = list(r.events((ev.Observation,), encoded_frames=True))
    assert len(decoded) == len(encoded) == sum(isinstance(e, ev.Observation) for e in events)
    for a, b in zip(decoded, encoded):
        for fa, fb in zip(a.frames, b.frames):
            assert fa.shape == (40, 61)
            np.testing.assert_array_equal(codec.decode_frame(fb), fa)
    assert any(f.chain for o in encoded for f in o.frames)


@pytest.mark.slow
def test_an_old_recording_with_the_old_key_still_evaluates_and_resumes(video_run, tmp_path):
    """A recording whose config is spelled as before (``camera_frames = false``, and no
    camera message): evaluate and --resume read it, and the resumed run keeps its choice."""
    rec = open_recording(video_run)
    text = rec.config_toml
    assert text.count('frames = "video"') == 1
    old_toml = text.replace('frames = "video"', "camera_frames = false")
    old = tmp_path / "old.mcap"
    with McapRecorder(old, old_toml, rec.run_info, frames="none") as w:
        for e in rec.events():
            w.emit(e)
    resumed = _evaluated_and_resumed(old, tmp_path, targets=1, more_steps=1)
    assert resumed.frames == "none" and config_from_toml(resumed.config_toml).record.frames == "none"


# ------------------------------------------------------------- killed mid-step


def _records(path):
    """Every complete message of a (cut-off) file, unpacked from its chunks."""
    out, channels = [], {}
    with open(path, "rb") as f:
        it = StreamReader(f, emit_chunks=True).records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                break
            except Exception:  # noqa: BLE001 - the cut record
                break
            inner = breakup_chunk(rec) if isinstance(rec, Chunk) else [rec]
            for r in inner:
                if isinstance(r, Channel):
                    channels[r.id] = r.topic
                elif isinstance(r, Message):
                    out.append((channels[r.channel_id], r))
    return out


def _steps_in(path):
    done, seen = set(), set()
    for topic, m in _records(path):
        if topic == topics.STEP:
            done.add(json.loads(m.data)["step"])
        elif topic == topics.LIGHTS:
            seen.add(json.loads(m.data)["step"])
    return done, seen


@pytest.mark.slow
def test_a_run_killed_mid_step_decodes_every_frame_of_every_complete_step(tmp_path,
                                                                          softarm_exe):
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen([softarm_exe, "train", "--steps", "500", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        # kill it once step 3 or later has begun (its observations are on disk) and not
        # finished: that step's frames are mid-stream, after a keyframe
        while True:
            assert proc.poll() is None, "the run ended before it could be killed"
            if out.exists():
                done, seen = _steps_in(out)
                if done and max(done) >= 3 and max(seen) > max(done):
                    break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    done, seen = _steps_in(out)
    lights_of = {}
    for topic, m in _records(out):
        if topic == topics.LIGHTS:
            step = json.loads(m.data)["step"]
            lights_of[step] = lights_of.get(step, 0) + 1
    rec = open_recording(out)
    assert rec.truncated
    obs = list(rec.events((ev.Observation,)))
    last = max(done)
    assert sorted(done) == list(range(last + 1))
    for step in range(last + 1):  # every observation of every complete step, both frames
        got = [o for o in obs if o.step == step]
        assert len(got) == lights_of[step]
        assert all(len(o.frames) == 2 and o.frames[0].shape == (350, 565) for o in got)
    # of the step in progress, what reached the disk decodes up to where it was cut
    partial = [o for o in obs if o.step > last]
    assert len(partial) <= lights_of.get(last + 1, 0)


# ------------------------------------------------------------- other readers

NODE_PACKAGES = ("@mcap/core@2", "@mcap/support@1", "protobufjs@7")
NODE_SCRIPT = Path(__file__).with_name("node") / "foxglove_read.mjs"


@pytest.fixture(scope="session")
def foxglove_reader():
    """`node foxglove_read.mjs`, with Foxglove's @mcap/core (and @mcap/support for
    zstd, protobufjs for the camera schema) installed by npm into a cache folder outside
    the repository (SOFTARM_NODE_CACHE, default ~/.cache/softarm-tests/node) once. Skips
    only when node or npm is missing or the npm registry cannot be reached."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed for Foxglove's TypeScript reader (@mcap/core)")
    cache = Path(os.environ.get("SOFTARM_NODE_CACHE",
                                Path.home() / ".cache" / "softarm-tests" / "node"))
    cache.mkdir(parents=True, exist_ok=True)
    if not all((cache / "node_modules" / p.rsplit("@", 1)[0]).is_dir() for p in NODE_PACKAGES):
        done = subprocess.run([npm, "install", "--prefix", str(cache), "--no-audit", "--no-fund",
                               "--no-save", *NODE_PACKAGES], capture_output=True, text=True,
                              timeout=600)
        if done.returncode != 0:
            why = [ln for ln in done.stderr.splitlines() if ln.strip()][-1:]
            pytest.skip(f"npm install {' '.join(NODE_PACKAGES)} failed (no registry?): {why}")
    script = cache / NODE_SCRIPT.name  # beside its node_modules, where node resolves them
    shutil.copyfile(NODE_SCRIPT, script)

    def read(path: Path) -> dict:
        done = subprocess.run([node, str(script), str(path)], capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)

    return read


@pytest.mark.slow
def test_foxglove_typescript_reader_reads_every_message_and_the_video_schema(
        video_run, foxglove_reader):
    got = foxglove_reader(video_run)
    rec = open_recording(video_run)
    assert {t: v["count"] for t, v in got["topics"].items()} == rec.message_counts
    msgs, _ = _camera_messages(video_run)
    for cam, topic in enumerate(topics.CAMERA_TOPICS):
        t = got["topics"][topic]
        assert (t["schema"], t["schema_encoding"], t["message_encoding"]) == \
            ("foxglove.CompressedVideo", "protobuf", "protobuf")
        assert t["fields"] == ["timestamp:.google.protobuf.Timestamp", "frame_id:string",
                               "data:bytes", "format:string"]
        assert t["formats"] == ["h264"] and t["frame_ids"] == [f"camera{cam + 1}"]
        assert t["stamp_is_log_time"] and t["annex_b"] == t["count"] == len(msgs[topic])
        assert t["data_bytes"] == sum(len(m.data) for _l, _s, m in msgs[topic])
        assert t["metadata"] == {"width_px": "565", "height_px": "350"}
    for topic, t in got["topics"].items():
        if topic not in topics.CAMERA_TOPICS:
            assert (t["schema_encoding"], t["message_encoding"]) == ("jsonschema", "json")
    assert set(got["metadata"]) == {topics.META_CONFIG, topics.META_RUN}
    assert set(got["attachments"]) == {name for _s, name in rec.snapshots()}


@pytest.mark.slow
def test_rerun_mcap_convert_imports_the_video_channels(video_run, tmp_path):
    """The installed Rerun's own MCAP import (`rerun mcap convert`) turns each
    foxglove.CompressedVideo channel into a VideoStream of the very access units."""
    from softarm_cli.viz.rrd import read_rrd
    from softarm_cli.viz.view import rerun_executable

    out = tmp_path / "converted.rrd"
    done = subprocess.run([rerun_executable(), "mcap", "convert", str(video_run), "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rrd = read_rrd(out)
    msgs, _ = _camera_messages(video_run)
    for topic in topics.CAMERA_TOPICS:
        samples = rrd.values(topic, "VideoStream:sample")
        assert samples == [m.data for _l, _s, m in msgs[topic]]
        assert {c[0] for c in rrd.values(topic, "VideoStream:codec")} == \
            {__import__("rerun").VideoCodec.H264.value}

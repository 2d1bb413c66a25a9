"""A run recorded with ``record.frames = "none"`` (here through the old key,
``record.camera_frames = false``): no camera message, every other event as with frames;
report, evaluate, replay and resume read it cleanly."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.record import topics
from softarm_cli.record.events import Move, Observation, StepSummary
from softarm_cli.record.reader import open_recording

# one xdist worker for this module, so that its module fixture (runs) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("recording-no-frames")

runner = CliRunner()
STEPS = 8


@pytest.fixture(scope="module")
def runs(tmp_path_factory, train_run):
    tmp = tmp_path_factory.mktemp("frames")
    # the old key's true is lossless PNG, as it was
    with_frames = train_run(tmp / "frames.mcap", STEPS, "run.snapshot_every=4",
                            "record.camera_frames=true")
    without = train_run(tmp / "noframes.mcap", STEPS, "run.snapshot_every=4",
                        "record.camera_frames=false")
    return with_frames, without


def test_only_the_images_are_left_out(runs):
    with_frames, without = runs
    a, b = open_recording(with_frames), open_recording(without)
    assert (a.frames, b.frames) == ("png", "none")
    assert all(b.message_counts.get(t, 0) == 0 for t in topics.CAMERA_TOPICS)
    assert all(a.message_counts[t] > 0 for t in topics.CAMERA_TOPICS)
    def others(rec):
        return {t: n for t, n in rec.message_counts.items() if t not in topics.CAMERA_TOPICS}

    assert others(a) == others(b)
    obs_a = list(a.events(kinds=(Observation,)))
    obs_b = list(b.events(kinds=(Observation,)))
    assert all(o.frames == () for o in obs_b) and all(len(o.frames) == 2 for o in obs_a)
    # same seed, no sensor of the run depends on the recorder: the same observations
    assert [(o.u, o.detections) for o in obs_b] == [(o.u, o.detections) for o in obs_a]
    assert list(b.events(kinds=(Move, StepSummary))) != []
    assert without.stat().st_size < with_frames.stat().st_size / 10


def test_report_evaluate_replay_and_resume_read_it(runs, tmp_path):
    _, without = runs
    res = runner.invoke(app, ["report", str(without), "--json", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)
    assert got["headline"]["steps"] == STEPS
    assert any(f.endswith("neural-map.png") for f in got["figures"])  # drawn with no frame
    res = runner.invoke(app, ["evaluate", str(without), "--targets", "2", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["targets"] == 2
    res = runner.invoke(app, ["replay", str(without), "--save", str(tmp_path / "v.rrd")])
    assert res.exit_code == 0, res.output
    assert "holds no camera frames" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert (tmp_path / "v.rrd").stat().st_size > 0
    resumed = tmp_path / "resumed.mcap"
    res = runner.invoke(app, ["train", "--resume", str(without), "--at-step", "4",
                              "--steps", "6", "--out", str(resumed)])
    assert res.exit_code == 0, res.output
    rec = open_recording(resumed)
    assert rec.message_counts[topics.STEP] == 2
    assert all(rec.message_counts.get(t, 0) == 0 for t in topics.CAMERA_TOPICS)

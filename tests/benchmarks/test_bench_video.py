"""`softarm bench overhead` and `softarm bench video` on the real simulator: their numbers
are what they claim (no speed is asserted; the machine is shared)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from softarm_cli.benchmarks.bench_video import bench_overhead, bench_video
from softarm_cli.cli import app
from softarm_cli.config import load_config

runner = CliRunner()
SHORT = ["tolerance.amplitude_px=0", "fine.max_moves=4"]


def test_overhead_compares_train_with_the_same_mix_and_with_its_own_observations_bare():
    res = bench_overhead(load_config(None, SHORT), steps=3, observe_n=5)
    assert res["frames"] == "video" and res["steps"] == 3
    mix = res["observe_target_ms"] + (res["observations_per_step"] - 1) * res["observe_fine_ms"]
    # the printed parts are rounded to 0.005 ms, and the fine one counts per_step - 1 times
    assert res["bare_ms_per_step"] == pytest.approx(
        mix, abs=0.005 * res["observations_per_step"] + 0.006)
    assert res["ratio"] == pytest.approx(res["train_ms_per_step"] / res["bare_ms_per_step"],
                                         rel=2e-3)
    assert res["observations_per_step"] >= 2  # the target and at least the coarse move
    # the replay makes the run's very observations again: the same physics, step for step
    physics = res["physics_steps_per_step"]
    assert physics["replayed"] == physics["train"] > 0
    assert res["ratio_replayed"] == pytest.approx(
        res["train_ms_per_step"] / res["replayed_ms_per_step"], rel=2e-3)
    assert res["cpu_ratio_replayed"] == pytest.approx(
        res["process_cpu_ms_per_step"] / res["replayed_cpu_ms_per_step"], rel=5e-3)


@pytest.mark.slow
def test_video_probe_on_a_png_recording(tmp_path, train_run):
    run = train_run(tmp_path / "png.mcap", 2, "record.frames=png", *SHORT)
    (row,) = bench_video(run, [dict(crf=24, preset="ultrafast", gop=250)])
    assert row["frames"] > 0 and row["lights"] > 0 and row["missed"] == 0
    assert row["shift_median_px"] <= row["shift_p99_px"] <= row["shift_max_px"] < 0.1
    assert 0 < row["bytes_per_frame"] < 565 * 350  # far below a raw frame
    # a video recording is refused with one line: its frames are not the lossless ones
    vid = train_run(tmp_path / "video.mcap", 1, *SHORT)
    res = runner.invoke(app, ["bench", "video", str(vid)])
    assert res.exit_code == 2 and "record.frames=png" in res.stderr
    res = runner.invoke(app, ["bench", "video", str(run), "--crf", "22,x"])
    assert res.exit_code == 2 and "--crf" in res.stderr
    res = runner.invoke(app, ["bench", "video", str(run), "--crf", "26"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout.splitlines()[0])["crf"] == 26

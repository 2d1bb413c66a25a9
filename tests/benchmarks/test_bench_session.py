"""`softarm bench observe|train` on the real simulator: the numbers add up to what they claim.

No speed is asserted (the machine is shared); what is asserted is that the benchmark
measures what it says: the steps and observations it counts are the ones recorded,
and its time split accounts for the wall time.
"""

from __future__ import annotations

import pytest

from softarm_cli.benchmarks.bench_session import bench_observe, bench_train
from softarm_cli.config import load_config
from softarm_cli.record.events import Move, Observation, StepSummary
from softarm_cli.record.reader import open_recording
from softarm_cli.report import lost_lights, step_table

# the floor tolerance from the start, so the short run makes fine moves
SHORT = ["tolerance.amplitude_px=0", "fine.max_moves=4"]


def test_bench_train_counts_what_it_recorded_and_its_stages_add_up(tmp_path):
    cfg = load_config(None, SHORT)
    kept = tmp_path / "bench.mcap"
    res = bench_train(cfg, steps=5, keep=kept)

    rec = open_recording(kept)
    summaries = list(rec.events(kinds=(StepSummary,)))
    observations = list(rec.events(kinds=(Observation,)))
    assert res["steps"] == 5 == len(summaries)
    # the session it timed is the recorded one: one vision call per recorded observation
    assert res["observations"] == res["calls"]["vision"] == len(observations)
    # every target drawn, coarse and fine move was observed once, the lost ones included
    lost = lost_lights(step_table(summaries))
    assert res["observations"] == (lost["targets_drawn"] + lost["coarse_moves"]
                                   + lost["fine_moves"])
    # a move is recorded when its lights were seen: the given-up reaches' all but the last
    assert len(list(rec.events(kinds=(Move,)))) == sum(
        1 + s.fine_moves + s.abandoned_fine_moves for s in summaries)
    assert res["mean_fine_moves"] == pytest.approx(sum(s.fine_moves for s in summaries) / 5)
    assert any(s.fine_moves > 0 for s in summaries)
    assert res["recording_mb"] == pytest.approx(kept.stat().st_size / 1e6)

    share = res["share"]
    # physics and rendering happen inside the session's arm stage
    assert share["physics"] > 0 and share["render"] > 0 and share["arm_other"] >= 0
    assert share["physics"] + share["render"] + share["arm_other"] == pytest.approx(
        res["stage_s"]["arm"] / res["wall_s"])
    # the session's stages account for the wall time. What none of them covers is the
    # Python between them: 2-3 % on a quiet machine, up to ~10 % on this shared 2-core
    # one under load; an arm call outside the stages would leave out most of the wall.
    assert 0 <= share["other"] < 0.25, share
    assert sum(share.values()) == pytest.approx(1.0)
    # the recorder's writer thread wrote every frame beside the session, within its wall
    assert 0 < res["writer_thread_s"] < res["wall_s"]
    assert res["writer_thread_share"] == pytest.approx(res["writer_thread_s"] / res["wall_s"])
    assert res["ms_per_observation"] == pytest.approx(1e3 * res["wall_s"] / len(observations))
    # the session's thread is one of the process's; the renderers and the writer add to it
    assert 0 < res["control_thread_cpu_s"] < res["process_cpu_s"]


def test_bench_observe_physics_is_the_simulated_settling():
    cfg = load_config(None)
    res = bench_observe(cfg, n=4)
    for label in ("fine_moves", "target_moves"):
        d = res[label]
        assert d["observations"] == 4
        assert d["physics_ms"] > 0 and d["render_ms"] > 0 and d["detect_ms"] > 0
        assert d["other_ms"] >= 0  # the parts are within the measured time
        # every physics step it counts is simulated settling time it reports
        assert d["physics_steps"] * cfg.plant.timestep_s == pytest.approx(
            d["simulated_settle_s"], rel=1e-9)
        assert d["unsettled"] + d["detections_failed"] <= 4


def test_bench_train_records_as_the_config_says(tmp_path):
    """record.camera_frames = false leaves the frames out of the benchmark's recording, as
    it does for `softarm train` (the sweep's trials run so)."""
    kept = tmp_path / "no-frames.mcap"
    res = bench_train(load_config(None, SHORT + ["record.camera_frames=false"]), steps=2,
                      keep=kept)
    observations = list(open_recording(kept).events(kinds=(Observation,)))
    assert len(observations) == res["observations"] > 0
    assert all(len(o.frames) == 0 for o in observations)
    assert res["recording_mb"] < 0.5  # two steps of frames would be ~2 MB


@pytest.mark.parametrize("kind, learnt", [("table", "mem_u"), ("broyden", "M")])
def test_bench_train_times_the_controller_train_builds(tmp_path, kind, learnt):
    """The benchmark runs what `softarm train` runs (the same assembly): with
    controller.kind = table it times the table, not the paper's map. Its recording and
    train's, same config and seed, hold the same steps and the same snapshots."""
    from dataclasses import replace

    from typer.testing import CliRunner

    from softarm_cli.cli import app

    sets = SHORT + ["record.camera_frames=false", f"controller.kind={kind}"]
    kept = tmp_path / "bench.mcap"
    res = bench_train(load_config(None, sets), steps=3, keep=kept)
    assert res["controller"] == kind
    args = ["train", "--steps", "3", "--out", str(tmp_path / "train.mcap")]
    for s in sets:
        args += ["--set", s]
    done = CliRunner().invoke(app, args)
    assert done.exit_code == 0, done.output
    bench, train = open_recording(kept), open_recording(tmp_path / "train.mcap")
    assert bench.config_toml == train.config_toml and f'kind = "{kind}"' in bench.config_toml
    steps = [[replace(s, wall_s=0.0) for s in r.events(kinds=(StepSummary,))]
             for r in (bench, train)]
    assert len(steps[0]) == 3 and steps[0] == steps[1]
    final = bench.load_snapshot("final").arrays
    assert learnt in final and "w" not in final  # the kind's state, not a map's
    assert list(bench.events(kinds=(Move,))) == list(train.events(kinds=(Move,)))

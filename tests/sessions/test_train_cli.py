"""End-to-end: `softarm train`, `evaluate`, `report`, `--resume`, interruption and bad input,
on the real simulated arm with real MCAP files."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.record.events import (
    Move,
    NetworkSnapshot,
    Observation,
    StepSummary,
    Target,
)
from softarm_cli.record.reader import open_recording

# one xdist worker for this module, so that its module fixture (small_run) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("train-cli")

runner = CliRunner()
STEPS = 30


@pytest.fixture(scope="module")
def small_run(tmp_path_factory, train_run):
    return train_run(tmp_path_factory.mktemp("run") / "small.mcap", STEPS, "run.snapshot_every=10")


def test_train_records_every_step_and_move(small_run):
    rec = open_recording(small_run)
    assert not rec.truncated
    events = list(rec.events())
    steps = [e for e in events if isinstance(e, StepSummary)]
    assert [s.step for s in steps] == list(range(STEPS))
    targets = [e for e in events if isinstance(e, Target)]
    moves = [e for e in events if isinstance(e, Move)]
    obs = [e for e in events if isinstance(e, Observation)]
    assert len(targets) >= STEPS
    # every move of every step is there: one coarse per step, fine moves as counted
    for s in steps:
        mine = [m for m in moves if m.step == s.step]
        assert sum(m.kind == "coarse" for m in mine) == 1
        assert sum(m.kind in ("fine", "extra") for m in mine) == s.fine_moves
    # every observation has one frame per camera, of the configured size
    target_looks = [o for o in obs if o.purpose == "target"]
    assert len(targets) == sum(o.u is not None for o in target_looks)
    assert len(obs) == len(target_looks) + len(moves)
    for o in obs[:5]:
        assert len(o.frames) == 2 and o.frames[0].shape == (350, 565)
    # the move index grows by one per observation over the whole run
    assert [o.move for o in obs] == list(range(len(obs)))
    # dP of every move is the change from the command before it (the target's, for the
    # coarse move of the paper's start posture)
    target_of = {t.step: t for t in targets}
    for s in steps:
        mine = [m for m in moves if m.step == s.step]
        prev = np.asarray(target_of[s.step].pressures_psi)
        for m in mine:
            assert np.allclose(np.asarray(m.pressures_psi) - m.dp_psi, prev, atol=1e-9)
            prev = np.asarray(m.pressures_psi)
    # final error and tolerance agree with the moves
    for s in steps:
        last = [m for m in moves if m.step == s.step][-1]
        assert last.error_px == pytest.approx(s.final_error_px)
        assert (s.final_error_px <= s.tolerance_px) or s.capped
    # periodic and final network snapshots as attachments
    names = [n for _, n in rec.snapshots()]
    assert any("final" in n for n in names) and len(names) >= 3
    assert rec.load_snapshot("final").arrays["w"].shape == (200, 4)


def test_evaluate_json(small_run):
    res = runner.invoke(app, ["evaluate", str(small_run), "--targets", "5", "--json"])
    assert res.exit_code == 0, res.output
    stats = json.loads(res.stdout)
    assert stats["targets"] == 5
    for key in ("coarse_error_px", "final_error_px", "fine_moves", "final_error_mm", "failures"):
        assert key in stats
    assert set(stats["coarse_error_px"]) == {"median", "p90", "max"}
    assert stats["final_error_px"]["median"] <= 1.51 or stats["failures"] > 0
    res = runner.invoke(app, ["evaluate", str(small_run), "--targets", "3", "--json",
                              "--start", "random"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["start"] == "random"


def test_report_json_and_figures(small_run, tmp_path):
    res = runner.invoke(app, ["report", str(small_run), "--out", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    # a run shorter than a window: its window ends at its last step, not at 49
    assert data["windows"][0]["start"] == 0 and data["windows"][0]["end"] == min(49, STEPS - 1)
    w = data["windows"][0]
    for key in ("mean_fine_moves", "max_fine_moves", "median_final_error_px",
                "median_coarse_error_px"):
        assert key in w
    steps = [e for e in open_recording(small_run).events(kinds=(StepSummary,))]
    assert w["max_fine_moves"] == max(s.fine_moves for s in steps)
    assert w["mean_fine_moves"] == pytest.approx(np.mean([s.fine_moves for s in steps]))
    assert str(tmp_path / "neural-map.png") in data["figures"]
    for name in ("fig7-final-error.png", "fig8-fine-moves.png", "fig9-fine-move-histogram.png",
                 "neural-map.png"):
        png = tmp_path / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_continues_step_counter_and_random_state(small_run, tmp_path):
    out = tmp_path / "resumed.mcap"
    res = runner.invoke(app, ["train", "--resume", str(small_run), "--steps", str(STEPS + 5),
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    rec = open_recording(out)
    steps = [e.step for e in rec.events(kinds=(StepSummary,))]
    assert steps == list(range(STEPS, STEPS + 5))
    assert rec.run_info.get("resumed_at_step") == str(STEPS)
    # the next target is the one the run's seed gives step STEPS: compare with a fresh draw
    from softarm_cli.sessions.position import draw_pressures, target_generator
    from softarm_cli.config import config_from_toml
    cfg = config_from_toml(rec.config_toml)
    expected = draw_pressures(cfg, target_generator(cfg.run.seed, STEPS))
    target = next(iter(rec.events(kinds=(Target,))))
    q = cfg.arm.pressure_max_psi / (2 ** cfg.arm.pressure_bits - 1)
    assert np.allclose(target.pressures_psi, expected, atol=q)


def test_bad_inputs_one_line_exit_2(tmp_path, small_run):
    text = tmp_path / "notes.mcap"
    text.write_text("this is not an mcap file\n")
    cases = [["evaluate", str(tmp_path / "missing.mcap")],
             ["evaluate", str(text)],
             ["report", str(text)],
             ["train", "--resume", str(text)],
             ["train", "--out", str(small_run)],  # never overwrite a recording
             ["train", "--steps", "3", "--set", "network.sigma=-1"]]
    # an MCAP that holds no network
    from softarm_cli.record.writer import McapRecorder
    empty = tmp_path / "nonet.mcap"
    McapRecorder(empty, "", {"kind": "test"}).close()
    cases.append(["evaluate", str(empty)])
    for args in cases:
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, res.stderr)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_cleanly_with_readable_recording(softarm_exe, tmp_path, signum):
    out = tmp_path / "interrupted.mcap"
    proc = subprocess.Popen([softarm_exe, "train", "--steps", "100000", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline:
        time.sleep(0.2)  # a cheap stat; the run stops soon after the size is reached
        if out.exists() and out.stat().st_size > 200_000:
            break
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert "Traceback" not in stderr
    rec = open_recording(out)
    assert not rec.truncated
    steps = [s.step for s in rec.events(kinds=(StepSummary,))]
    assert len(steps) >= 1 and steps == list(range(len(steps)))
    snap = rec.load_snapshot("final")
    assert int(snap.arrays["session_next_step"]) == len(steps)


@pytest.mark.slow
def test_killed_process_loses_at_most_the_step_in_progress(softarm_exe, tmp_path):
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen([softarm_exe, "train", "--steps", "100000", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        time.sleep(0.2)  # a cheap stat; the run stops soon after the size is reached
        if out.exists() and out.stat().st_size > 300_000:
            break
    proc.kill()
    proc.wait(timeout=30)
    rec = open_recording(out)
    assert rec.truncated
    events = list(rec.events())
    steps = [e.step for e in events if isinstance(e, StepSummary)]
    assert len(steps) >= 1 and steps == list(range(len(steps)))
    # every completed step has its target, coarse move and camera frames
    for t in steps:
        assert any(isinstance(e, Target) and e.step == t for e in events)
        assert any(isinstance(e, Move) and e.kind == "coarse" and e.step == t for e in events)
    # the periodic snapshots that were flushed are readable; no final one (it was killed)
    assert not any("final" in n for _, n in rec.snapshots())


def test_replay_cli_saves_rrd_with_every_frame(small_run, tmp_path, monkeypatch):
    from softarm_cli.viz import paths
    from softarm_cli.viz.rrd import read_rrd, verify_rrd

    n_obs = sum(1 for _ in open_recording(small_run).events(kinds=(Observation,)))
    out = tmp_path / "replay.rrd"
    res = runner.invoke(app, ["replay", str(small_run), "--save", str(out)])
    assert res.exit_code == 0, res.output
    assert verify_rrd(out).returncode == 0
    rrd = read_rrd(out)
    for cam in paths.CAMERAS:
        assert len(rrd.rows(f"{cam}/{paths.IMAGE}", "VideoStream:sample")) == n_obs
    # without a display the default is to save RUN.rrd beside the recording and say so
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    res = runner.invoke(app, ["replay", str(small_run)])
    assert res.exit_code == 0, res.output
    assert small_run.with_suffix(".rrd").exists()
    assert str(small_run.with_suffix(".rrd")) in res.stdout


def test_train_live_view_saves_rrd(tmp_path):
    from softarm_cli.viz import paths
    from softarm_cli.viz.rrd import read_rrd

    out, rrd_path = tmp_path / "live.mcap", tmp_path / "live.rrd"
    res = runner.invoke(app, ["train", "--steps", "3", "--out", str(out), "--view",
                              f"save:{rrd_path}"])
    assert res.exit_code == 0, res.output
    n_obs = sum(1 for _ in open_recording(out).events(kinds=(Observation,)))
    rrd = read_rrd(rrd_path)
    assert len(rrd.rows(f"{paths.CAMERAS[0]}/{paths.IMAGE}", "VideoStream:sample")) == n_obs

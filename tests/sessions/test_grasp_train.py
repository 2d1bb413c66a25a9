"""End-to-end: `softarm grasp train` on the real simulated arm with real MCAP files: the
orientation moves are recorded and read back, both networks load from the file, the
report draws Fig. 11, evaluate reaches grasp targets, replay writes an .rrd; and over
a short run the orientation error falls."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.config import load_config, pressure_step_psi
from softarm_cli.record.events import Move, Observation, StepSummary, Target
from softarm_cli.record.reader import open_recording
from softarm_cli.runner import load_grasp_trained, load_trained
from softarm_cli.sessions.grasp import pitch_sum_psi

runner = CliRunner()
# with the other users of the shared grasp network (tests/conftest.py): one xdist worker
pytestmark = pytest.mark.xdist_group("grasp_net")
STEPS = 12
CFG = load_config(None)
LSB = pressure_step_psi(CFG)


def _grasp_train(out, steps, *sets):
    args = ["grasp", "train", "--steps", str(steps), "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output + str(res.exception)
    return res


@pytest.fixture(scope="module")
def grasp_run(tmp_path_factory):
    # the tolerances from step 0 on: fine moves of both networks in a short run
    out = tmp_path_factory.mktemp("grasp") / "grasp.mcap"
    res = _grasp_train(out, STEPS, "run.snapshot_every=5", "tolerance.amplitude_px=8.0",
                       "grasp.tolerance_amplitude_px=6.0")
    return out, res.output


def test_grasp_train_records_orientation_moves_that_read_back(grasp_run):
    out, printed = grasp_run
    assert "orientation_error_px.median" in printed and "done: steps 0..11" in printed
    rec = open_recording(out)
    assert not rec.truncated and rec.run_info["kind"] == "grasp-train"
    events = list(rec.events(kinds=(StepSummary, Move, Target, Observation)))
    steps = [e for e in events if isinstance(e, StepSummary)]
    assert [s.step for s in steps] == list(range(STEPS))
    moves = [e for e in events if isinstance(e, Move)]
    targets = {e.step: e for e in events if isinstance(e, Target)}
    sum45 = pitch_sum_psi(CFG)
    for t in targets.values():
        # the paper's targets: random joints 1-4, joint 5 compensating joint 4
        assert len(t.pressures_psi) == 5
        assert t.pressures_psi[3] + t.pressures_psi[4] == pytest.approx(sum45, abs=1.01 * LSB)
    fine = [m for m in moves if m.kind in ("fine", "extra")]
    assert fine, "the short run made no fine move"
    for m in moves:
        assert len(m.pressures_psi) == 5 and m.orientation is not None
        assert m.orientation_error_px is not None and m.orientation_tolerance_px is not None
        assert np.linalg.norm(m.orientation) == pytest.approx(1.0)
        # joint 5 keeps P4 + P5: every move is a pure roll of the wrist (each fine move's
        # opposite change is quantised on its own: at most one LSB of drift per move)
        drift = abs(m.pressures_psi[3] + m.pressures_psi[4] - sum45)
        assert drift <= (m.index + 1.01) * LSB, (m.kind, m.index, drift)
        assert m.reached == (m.error_px <= m.tolerance_px
                             and m.orientation_error_px <= m.orientation_tolerance_px)
    for m in fine:
        assert m.dp_psi[4] == pytest.approx(-m.dp_psi[3], abs=1.01 * LSB)
    for s in steps:
        mine = [m for m in moves if m.step == s.step]
        assert sum(m.kind in ("fine", "extra") for m in mine) == s.fine_moves
        last = mine[-1]
        assert s.orientation_error_px == pytest.approx(last.orientation_error_px)
        assert s.final_error_px == pytest.approx(last.error_px)
        assert s.orientation_error_deg is not None and 0.0 <= s.orientation_error_deg <= 90.0
        assert 0.0 < s.orientation_learning_rate <= 1.0
        if not s.capped:  # a reach that ended uncapped met both tolerances
            assert last.reached


def test_both_networks_load_from_the_recording(grasp_run):
    out, _ = grasp_run
    cfg, nets, snap, _ = load_grasp_trained(out)
    assert snap.final and snap.step == STEPS - 1
    assert nets.position.A.shape == (cfg.network.neurons, 3, 4)
    assert nets.orientation.A.shape == (cfg.network.neurons, 1, 4)
    assert nets.orientation.cfg.rate_time_scale == cfg.grasp.rate_time_scale == 100.0
    # the orientation network learnt: w moved off its random start, Jacobians updated
    assert nets.orientation.counters["position_updates"] == STEPS
    assert nets.orientation.counters["jacobian_updates"] > 0
    # position tools read a grasp snapshot as the position network
    _, ctrl, _, _ = load_trained(out)
    np.testing.assert_array_equal(ctrl.net.A, nets.position.A)
    # a periodic snapshot holds the orientation network as it was then
    periodic = load_grasp_trained(out, which=4)[1]
    assert not np.array_equal(periodic.orientation.w, nets.orientation.w)


def test_report_draws_fig_11_and_gives_orientation_statistics(grasp_run, tmp_path):
    out, _ = grasp_run
    res = runner.invoke(app, ["report", str(out), "--out", str(tmp_path), "--json"])
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    assert (tmp_path / "fig11-position-orientation-error.png").stat().st_size > 10_000
    steps = [e for e in open_recording(out).events(kinds=(StepSummary,))]
    px = [s.orientation_error_px for s in steps]
    deg = [s.orientation_error_deg for s in steps]
    assert rep["orientation_error_px"]["median"] == pytest.approx(float(np.median(px)))
    assert rep["orientation_error_px"]["max"] == pytest.approx(max(px))
    assert rep["orientation_error_deg"]["median"] == pytest.approx(float(np.median(deg)))
    assert rep["orientation_error_deg"]["max"] == pytest.approx(max(deg))
    assert rep["grasp_steps"] == {"from": 0, "to": STEPS - 1}
    assert "median_orientation_error_px" in rep["windows"][0]


def test_evaluate_reaches_grasp_targets_with_both_networks(grasp_run):
    out, _ = grasp_run
    res = runner.invoke(app, ["evaluate", str(out), "--targets", "2", "--json"])
    assert res.exit_code == 0, res.output
    stats = json.loads(res.stdout)
    assert stats["targets"] == 2
    assert stats["orientation_error_px"]["median"] is not None
    assert stats["orientation_error_deg"]["median"] is not None
    res = runner.invoke(app, ["evaluate", str(out), "--targets", "2", "--warm-up", "3"])
    assert res.exit_code == 2 and "grasp train" in res.output


def test_a_position_recording_has_no_orientation_network(tmp_path, train_run):
    from softarm_cli.errors import ControllerError

    out = train_run(tmp_path / "pos.mcap", 2)
    with pytest.raises(ControllerError, match="no orientation network"):
        load_grasp_trained(out)


def test_replay_of_a_grasp_run_writes_an_rrd(grasp_run, tmp_path):
    from softarm_cli.viz.rrd import verify_rrd

    out, _ = grasp_run
    rrd = tmp_path / "grasp.rrd"
    res = runner.invoke(app, ["replay", str(out), "--save", str(rrd)])
    assert res.exit_code == 0, res.output
    assert verify_rrd(rrd).returncode == 0


def test_bad_grasp_inputs_one_line_exit_2(tmp_path):
    res = runner.invoke(app, ["grasp", "train", "--steps", "2", "--out", str(tmp_path / "x.txt")])
    assert res.exit_code == 2 and res.output.count("\n") == 1 and ".mcap" in res.output
    res = runner.invoke(app, ["grasp", "train", "--steps", "2", "--set",
                              "grasp.roll_span_psi=40", "--out", str(tmp_path / "y.mcap")])
    assert res.exit_code == 2 and "grasp.roll_span_psi" in res.output
    assert not (tmp_path / "y.mcap").exists()
    res = runner.invoke(app, ["grasp", "train", "--steps", "2", "--set",
                              "controller.kind=broyden", "--out", str(tmp_path / "z.mcap")])
    assert res.exit_code == 2 and res.output.count("\n") == 1
    assert "controller.kind" in res.output and "neural-map" in res.output
    assert not (tmp_path / "z.mcap").exists()


@pytest.mark.slow
def test_orientation_error_falls_over_a_short_run(grasp_net):
    # the shared 150-step run (tests/conftest.py)
    steps = [e for e in open_recording(grasp_net).events(kinds=(StepSummary,))]
    early = [s for s in steps if s.step < 30]
    late = [s for s in steps if s.step >= 120]
    med = lambda ss, k: float(np.median([getattr(s, k) for s in ss]))  # noqa: E731
    # the coarse move of the orientation network improves as it learns (eq. 10, 3) ...
    assert med(late, "orientation_coarse_error_px") < 0.7 * med(early, "orientation_coarse_error_px")
    # ... and the fine moves bring the final error down with the tolerance (eq. 8, 11)
    assert med(late, "orientation_error_px") < 0.3 * med(early, "orientation_error_px")
    assert med(late, "orientation_error_px") < 3.0
    assert med(late, "orientation_error_deg") < 0.3 * med(early, "orientation_error_deg")

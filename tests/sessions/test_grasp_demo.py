"""End-to-end: `softarm grasp demo` on the real simulated arm with a real (briefly trained)
`softarm grasp train` recording: every trial recorded in one MCAP that reads back
(frames, moves, gripper commands, the cylinder's detection and ground truth), replays
into an .rrd with the cylinder entities, reports its success table; a cylinder put out
of reach fails with that cause; the planner's goals are the lights' projection."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.config import load_config
from softarm_cli.record.events import (CylinderDetection, CylinderTruth, GraspTrial,
                                       GripperCommand, Move, Observation)
from softarm_cli.record import topics
from softarm_cli.record.reader import open_recording
from softarm_cli.runner import run_grasp_demo
from softarm_cli.sessions import demo
from softarm_cli.viz import paths
from softarm_cli.viz.rrd import read_rrd
from softarm_cli.viz.view import rerun_executable

runner = CliRunner()
# with the other users of the shared grasp network (tests/conftest.py): one xdist worker
pytestmark = pytest.mark.xdist_group("grasp_net")
TRIALS = 3  # on the briefly trained network ``grasp_net`` (tests/conftest.py)


@pytest.fixture(scope="module")
def demo_run(grasp_net, tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "demo.mcap"
    res = runner.invoke(app, ["grasp", "demo", "--net", str(grasp_net), "--trials", str(TRIALS),
                              "--seed", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output + str(res.exception)
    return out, res.output


@pytest.mark.slow
def test_every_trial_is_recorded_and_reads_back(demo_run):
    out, printed = demo_run
    lines = [ln for ln in printed.splitlines() if ln.startswith("trial")]
    assert len(lines) == TRIALS
    assert "grasped " in printed and f"/{TRIALS} (" in printed
    assert "%, judged by the cameras)" in printed
    rec = open_recording(out)
    assert not rec.truncated and rec.run_info["kind"] == "grasp-demo"
    events = list(rec.events(kinds=(GraspTrial, CylinderDetection, CylinderTruth,
                                    GripperCommand, Move, Observation)))
    trials = [e for e in events if isinstance(e, GraspTrial)]
    assert [t.step for t in trials] == list(range(TRIALS))
    for t in trials:
        assert t.success == (t.cause == "")
        assert t.success or t.cause in demo.CAUSES
    seen = [e for e in events if isinstance(e, CylinderDetection)]
    placed = [e for e in events if isinstance(e, CylinderTruth) and e.label == "placed"]
    placements = TRIALS + sum(t.redraws for t in trials)  # every placement is looked at
    assert len(seen) == placements and len(placed) == placements
    for s, p in zip(seen, placed):
        # found from the images, through the config's cameras: within ~2 px of the truth
        assert s.ok and len(s.outline1_px) >= 3 and len(s.outline2_px) >= 3
        assert np.linalg.norm(np.subtract(s.centre_mm, p.centre_mm)) < 6.0
    # the cylinder was looked for in frames that are in the file
    looks = [e for e in events if isinstance(e, Observation) and e.purpose == "cylinder"]
    assert len(looks) == placements and all(f.shape == (350, 565) for f in looks[0].frames)
    # the grasps were judged from frames in the file: one look after each hold
    judged = [e for e in events if isinstance(e, Observation) and e.purpose == "judge"]
    closes = [e for e in events if isinstance(e, GripperCommand) and e.closed]
    assert len(judged) == len(closes) and all(t.judged_by == "cameras" for t in trials)
    assert any(isinstance(e, GripperCommand) and not e.closed for e in events)
    reached = [t for t in trials if t.cause not in ("cylinder not found", "target unreachable")]
    if reached:
        assert any(isinstance(e, Move) for e in events)


@pytest.mark.slow
def test_replay_draws_the_cylinder_and_report_gives_the_table(demo_run, tmp_path):
    out, _ = demo_run
    rrd = tmp_path / "demo.rrd"
    res = runner.invoke(app, ["replay", str(out), "--save", str(rrd)])
    assert res.exit_code == 0, res.output + str(res.exception)
    contents = read_rrd(rrd)
    ents = contents.entities()
    assert paths.ARM_CYLINDER in ents and paths.ARM_CYLINDER_SEEN in ents
    for cam in paths.CAMERAS:
        assert f"{cam}/{paths.CYLINDER_OUTLINE}" in ents
        assert f"{cam}/{paths.CYLINDER_AXIS}" in ents
    assert len(contents.values(paths.ARM_CYLINDER, "Cylinders3D:centers")) >= TRIALS
    res = runner.invoke(app, ["report", str(out), "--json"])
    assert res.exit_code == 0, res.output + str(res.exception)
    table = json.loads(res.output)
    assert table["trials"] == TRIALS and len(table["table"]) == TRIALS
    assert table["successes"] == sum(r["success"] for r in table["table"])
    assert sum(table["failures"].values()) == TRIALS - table["successes"]
    exe = rerun_executable()
    if exe is not None:  # Rerun's own MCAP reader accepts every channel, the demo's too
        check = subprocess.run([exe, "mcap", "check", str(out)], capture_output=True, text=True,
                               timeout=120)
        assert check.returncode == 0, check.stdout + check.stderr
        for topic in topics.DEMO_TOPICS:
            assert any(ln.startswith("ok") and topic in ln for ln in check.stdout.splitlines())


@pytest.mark.slow
def test_a_briefly_trained_network_grasps_and_holds(demo_run):
    out, _ = demo_run
    events = list(open_recording(out).events(kinds=(GraspTrial, CylinderTruth)))
    trials = [e for e in events if isinstance(e, GraspTrial)]
    assert sum(t.success for t in trials) >= 1, [t.cause for t in trials]
    for t in trials:
        if not t.success:
            continue
        held = [e for e in events if isinstance(e, CylinderTruth) and e.step == t.step
                and e.label == "held"][0]
        placed = [e for e in events if isinstance(e, CylinderTruth) and e.step == t.step
                  and e.label == "placed"][-1]  # the placement used (after any redraw)
        # the cameras judged it a success; the ground truth agrees
        assert t.judged_by == "cameras" and t.truth_success is True
        assert held.pads_touching == (True, True)
        assert held.centre_mm[2] - placed.centre_mm[2] >= 50.0
        assert t.truth_lift_mm == pytest.approx(held.centre_mm[2] - placed.centre_mm[2])
        # the lift the cameras measured is the true one to a few mm (triangulation)
        assert t.lift_mm == pytest.approx(t.truth_lift_mm, abs=5.0)
        assert 0.0 <= t.truth_slip_mm < 2.0  # over the 2 s hold, relative to the gripper
        assert all(s <= b for s, b in zip(t.slip_px, t.slip_bound_px))
        assert t.table_clear == (True, True)


@pytest.mark.slow
def test_a_placement_the_plan_cannot_use_is_drawn_again_and_said(demo_run):
    out, printed = demo_run
    trials = list(open_recording(out).events(kinds=(GraspTrial,)))
    max_redraws = load_config().workcell.max_redraws
    for t in trials:
        # a reachable trial fails for its placement only after every redraw was tried
        if t.cause in ("target unreachable", "cylinder not found"):
            assert t.redraws == max_redraws, t
        assert t.redraws == sum(int(c.rpartition(" x")[2])
                                for c in filter(None, t.redraw_causes.split(", ")))
    total = sum(t.redraws for t in trials)
    summary = [ln for ln in printed.splitlines() if ln.startswith("grasped ")][0]
    assert (f"{total} placement{'s' if total > 1 else ''} redrawn" in summary if total
            else "no placement redrawn" in summary), summary
    placed = [e for e in open_recording(out).events(kinds=(CylinderTruth,))
              if e.label == "placed"]
    assert len(placed) == len(trials) + total


@pytest.mark.slow
def test_mishaps_fail_in_the_cameras_as_in_the_ground_truth(grasp_net, tmp_path):
    out = tmp_path / "mishaps.mcap"
    res = runner.invoke(app, ["grasp", "demo", "--net", str(grasp_net), "--trials", "3",
                              "--seed", "2", "--out", str(out), "--mishaps", "knock,drop,beside"])
    assert res.exit_code == 0, res.output + str(res.exception)
    trials = list(open_recording(out).events(kinds=(GraspTrial,)))
    assert [t.mishap for t in trials] == ["knock", "drop", "beside"]
    for t in trials:
        assert not t.success and t.truth_success is False, t
    table = json.loads(runner.invoke(app, ["report", str(out), "--json"]).output)
    a = table["agreement"]
    assert a["trials"] == 3 and a["agree"] == 3 and a["cameras ok, truth failed"] == 0
    assert set(a["by_mishap"]) == {"knock", "drop", "beside"}


@pytest.mark.slow
def test_a_cylinder_out_of_reach_fails_with_that_cause(grasp_net, tmp_path):
    result = run_grasp_demo(grasp_net, 2, 5, tmp_path / "far.mcap", None, ["test"],
                            say=lambda *a: None, warn=lambda *a: None, reachable=False)
    causes = [r.cause for r in result.outcome.results]
    assert causes == ["target unreachable", "target unreachable"]
    trials = list(open_recording(tmp_path / "far.mcap").events(kinds=(GraspTrial,)))
    assert [t.reachable for t in trials] == [False, False]
    assert all(not t.success for t in trials)


def test_the_plan_puts_the_lights_on_the_line_across_the_axis():
    from softarm_cli.arm.sim import SimArm
    from softarm_cli.arm.sim.workcell import SimWorkcell

    cfg = load_config()
    with SimArm(cfg, workcell=True) as arm:
        cell = SimWorkcell(arm, cfg, lambda rng: demo.placement_pressures(cfg, rng))
        placed = [cell.place(seed) for seed in range(8)]
        cell.close()
    plans = [demo.plan_grasp(p.centre_mm, p.axis, cfg) for p in placed]
    assert sum(p is not None for p in plans) >= 6  # the workcell places within reach
    for p, plan in zip(placed, plans):
        if plan is None:
            continue
        g, line, axis = plan.approach, plan.lights_line, np.asarray(p.axis)
        assert abs(g @ line) < 1e-9 and abs(axis @ line) < 1e-9
        above = plan.lights_mm["pregrasp"] - plan.lights_mm["grasp"]
        assert above == pytest.approx([0.0, 0.0, cfg.workcell.descent_mm])
        goal = plan.goals["grasp"]
        assert np.linalg.norm(goal.orientation) == pytest.approx(1.0)
        assert goal.orientation[0] >= 0 and goal.orientation[2] >= 0  # ordered by x
    # far beyond the links' reach: no plan
    assert demo.plan_grasp(np.array([2500.0, 0.0, 900.0]), placed[0].axis, cfg) is None


def test_the_approach_matches_the_simulated_gripper_within_2_deg():
    from softarm_cli.arm.sim import SimArm

    import mujoco

    cfg = load_config()
    rng = np.random.default_rng(4)
    with SimArm(cfg) as arm:
        for _ in range(5):
            arm.command(demo.placement_pressures(cfg, rng))
            arm.settle()
            g = demo.approach_direction(arm.ground_truth().gripper_mm, cfg)
            mujoco.mj_forward(arm.model, arm.data)
            true = -arm.data.xmat[arm.model.body("gripper").id].reshape(3, 3)[:, 2]
            assert np.degrees(np.arccos(np.clip(g @ true, -1, 1))) < 2.0


def test_an_unknown_mishap_is_one_line_before_anything_is_read(tmp_path):
    net = tmp_path / "not-read.mcap"
    net.write_bytes(b"not an mcap")  # refused before it is read
    res = runner.invoke(app, ["grasp", "demo", "--net", str(net), "--mishaps", "none,trip",
                              "--out", str(tmp_path / "d.mcap")])
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert err == ("error: --mishaps: no mishap 'trip'; allowed: none, knock, drop, beside"), err
    assert not (tmp_path / "d.mcap").exists()

"""The default target workspace is the paper's (section III-C): ~750 mm along each
world axis at ~3 mm per px, both lamps seen in both cameras, away from singular
postures. Measured by ``characterize_workspace`` on the real simulated arm, and
through ``softarm characterize workspace``."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from softarm_cli.arm.sim import SimArm
from softarm_cli.cli import app
from softarm_cli.config import load_config
from softarm_cli.sessions.characterize import LOSS_CAUSES, characterize_workspace

# one xdist worker for this module, so that its module fixture (workspace) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("workspace")

KEYS = {"kind", "targets", "seen", "extent_mm", "principal_extent_mm", "extent_px",
        "margin_px", "mm_per_px", "lost", "lost_fraction", "lost_total_fraction",
        "min_elbow_deg", "min_axis_distance_mm", "at_joint_limit_fraction", "gripper_mm",
        "u_px", "lost_u_px"}


@pytest.fixture(scope="module")
def workspace():
    cfg = load_config(None)
    with SimArm(cfg, seed=cfg.run.seed) as arm:
        return characterize_workspace(arm, cfg, targets=300)  # as many as a 300-step run draws


@pytest.mark.slow
def test_workspace_spans_the_papers_cube(workspace):
    ext = workspace["extent_mm"]
    assert all(600.0 <= ext[a] <= 950.0 for a in "xyz"), ext
    for cam in ("camera1", "camera2"):
        assert 2.5 <= workspace["mm_per_px"][cam] <= 3.6, workspace["mm_per_px"]
        assert min(workspace["extent_px"][cam]) > 100.0, workspace["extent_px"]
    assert workspace["margin_px"] >= 20.0  # every lamp well inside both images


@pytest.mark.slow
def test_both_cameras_see_both_lamps_on_at_least_98_percent_of_targets(workspace):
    assert workspace["lost_total_fraction"] <= 0.02, workspace["lost"]
    assert workspace["seen"] + sum(workspace["lost"].values()) == workspace["targets"]


@pytest.mark.slow
def test_targets_avoid_singular_postures(workspace):
    assert workspace["min_elbow_deg"] >= 15.0  # the elbow is never straight
    assert workspace["min_axis_distance_mm"] >= 100.0  # never hanging straight down
    assert workspace["at_joint_limit_fraction"] <= 0.05


def test_characterize_workspace_cli_records_its_keys(tmp_path):
    from softarm_cli.record.events import Measurement
    from softarm_cli.record.reader import open_recording
    from softarm_cli.sessions.characterize import result_from_measurements

    out, plot = tmp_path / "ws.mcap", tmp_path / "rep" / "workspace.png"
    res = CliRunner().invoke(app, ["characterize", "workspace", "--targets", "12",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    data = result_from_measurements(list(open_recording(out).events(kinds=(Measurement,))))
    rep = CliRunner().invoke(app, ["report", str(out), "--out", str(tmp_path / "rep")])
    assert rep.exit_code == 0, rep.output
    assert KEYS <= set(data), KEYS - set(data)
    assert set(data["lost"]) == set(LOSS_CAUSES) == set(data["lost_fraction"])
    assert set(data["extent_mm"]) == {"x", "y", "z"}
    assert len(data["gripper_mm"]) == data["seen"] == len(data["u_px"])
    assert plot.stat().st_size > 10_000
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["extent_mm"] == data["extent_mm"]


def test_characterize_workspace_refuses_too_few_targets():
    res = CliRunner().invoke(app, ["characterize", "workspace", "--targets", "3"])
    assert res.exit_code == 2
    assert "--targets 3" in res.stderr and "Traceback" not in res.output

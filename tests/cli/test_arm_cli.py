"""`softarm characterize`, `softarm arm pose` and `softarm bench` through the CLI on the sim arm."""

from __future__ import annotations

import json

import cv2
import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app

runner = CliRunner()


def test_arm_pose_prints_u_and_writes_marked_frames(tmp_path):
    res = runner.invoke(app, ["arm", "pose", "--pressures", "30,45,47", "--out-dir",
                              str(tmp_path)])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert len(info["u_px"]) == 4 and len(info["orientation"]) == 4
    assert len(info["joint_angles_deg"]) == 5
    assert info["pressures_psi"][1] == pytest.approx(45, abs=0.03)
    for i in (1, 2):
        img = cv2.imread(str(tmp_path / f"camera{i}.png"))
        assert img.shape == (350, 565, 3)
        assert info["lights"][i - 1]["status"] == "ok"


def test_arm_pose_bad_pressures():
    for bad in ("30,abc", "30,70", "1,2,3,4,5,6"):
        res = runner.invoke(app, ["arm", "pose", "--pressures", bad])
        assert res.exit_code == 2, (bad, res.output)
        assert res.stderr.count("\n") == 1 and res.stderr.startswith("error: ")


@pytest.mark.parametrize("kind,keys", [
    ("hysteresis", ("pressure_psi", "angle_up_deg", "angle_down_deg", "max_gap_deg", "range_deg")),
    ("relaxation", ("t_s", "angle_deg")),
    ("drift", ("cycle", "angle_deg", "after_rest_angle_deg")),
])
def test_characterize_records_and_report_draws_its_figure(tmp_path, kind, keys):
    from softarm_cli.record.events import Measurement
    from softarm_cli.record.reader import open_recording
    from softarm_cli.sessions.characterize import result_from_measurements

    out = tmp_path / f"{kind}.mcap"
    res = runner.invoke(app, ["characterize", kind, "--joint", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    rec = open_recording(out)
    assert rec.run_info["kind"] == "characterize" and rec.run_info["measurement"] == kind
    data = result_from_measurements(list(rec.events(kinds=(Measurement,))))
    for k in keys:
        assert k in data
    assert {k: v for k, v in data.items() if not isinstance(v, list)} == summary
    if kind == "hysteresis":
        assert 0.05 <= data["max_gap_deg"] / data["range_deg"] <= 0.20
        assert len(data["angle_up_deg"]) == len(data["pressure_psi"]) == 41
    res = runner.invoke(app, ["report", str(out), "--json", "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    reported = json.loads(res.stdout)
    assert reported.pop("figures") == [str(tmp_path / "rep" / f"{kind}.png")]
    assert reported == summary
    assert (tmp_path / "rep" / f"{kind}.png").read_bytes()[:4] == b"\x89PNG"


def test_characterize_bad_input():
    for args in (["characterize", "friction"], ["characterize", "hysteresis", "--joint", "7"],
                 ["characterize", "hysteresis", "--dwell-s", "10"],
                 ["characterize", "repeatability", "--dwell-s", "-1"]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and res.stderr.startswith("error: ")


def test_bench_observe_prints_numbers():
    res = runner.invoke(app, ["bench", "observe", "--n", "5"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    for label in ("fine_moves", "target_moves"):
        d = data[label]
        assert d["observations"] == 5 and d["observations_per_s"] > 0
        assert d["physics_ms"] > 0 and d["render_ms"] > 0 and d["detect_ms"] > 0


def test_arm_pose_live_view_saves_rrd(tmp_path):
    from softarm_cli.viz import paths
    from softarm_cli.viz.rrd import read_rrd

    rrd = tmp_path / "pose.rrd"
    res = runner.invoke(app, ["arm", "pose", "--pressures", "30,45,47", "--out-dir",
                              str(tmp_path), "--view", f"save:{rrd}"])
    assert res.exit_code == 0, res.output
    contents = read_rrd(rrd)
    for cam in paths.CAMERAS:
        assert len(contents.rows(f"{cam}/{paths.IMAGE}", "VideoStream:sample")) == 1

"""Files land where they belong, on real `softarm` processes in a fresh folder: a refused
`arm pose` makes no folder, `characterize` writes only what is named, `report`'s
default folder sits beside the recording and git ignores everything softarm writes into
recordings/; no file of the repository names a path of one machine; the replay hint
names the `rerun` softarm itself uses, which works without an activated environment."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def test_a_refused_pose_creates_no_folder(tmp_path, softarm_exe):
    for bad in ("30,70", "1,2,3,4,5,6"):
        res = subprocess.run([softarm_exe, "arm", "pose", "--pressures", bad], cwd=tmp_path,
                             capture_output=True, text=True, timeout=300)
        assert res.returncode == 2 and res.stderr.startswith("error: --pressures"), res.stderr
        assert list(tmp_path.iterdir()) == [], list(tmp_path.iterdir())  # no recordings/pose/


def test_characterize_writes_only_its_recording(tmp_path, softarm_exe):
    rec = tmp_path / "h.mcap"
    res = subprocess.run([softarm_exe, "characterize", "relaxation", "--out", str(rec),
                          "--set", "run.out_dir=recordings"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.mcap"]  # nothing in recordings/
    summary = json.loads(res.stdout)  # the result on stdout, the hint on stderr
    assert summary["kind"] == "relaxation" and "change_10_200_deg" in summary
    assert f"recorded to {rec}" in res.stderr
    # its figure is the report's, drawn from the recording, where --out says
    res = subprocess.run([softarm_exe, "report", str(rec), "--out", str(tmp_path / "figs")],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert [p.name for p in (tmp_path / "figs").iterdir()] == ["relaxation.png"]
    # its summary as a table on stdout, as every report's, and the figure it wrote
    assert "relaxation (h.mcap)" in res.stdout and "change_10_200_deg" in res.stdout
    assert res.stdout.rstrip().endswith(f"wrote {tmp_path / 'figs' / 'relaxation.png'}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs", "h.mcap"]


def test_git_ignores_what_softarm_writes_into_recordings(tmp_path):
    names = ["recordings/20261219-000147-train.mcap", "recordings/x-report/fig7-final-error.png",
             "recordings/pose/camera1.png", "recordings/characterize-workspace.json",
             "recordings/sweep-smoke/paper-seed1.mcap", "recordings/run.rrd"]
    res = subprocess.run(["git", "check-ignore", "--no-index", *names], cwd=REPO,
                         capture_output=True, text=True)
    assert sorted(res.stdout.split()) == sorted(names), res.stdout + res.stderr
    res = subprocess.run(["git", "check-ignore", "--no-index", "recordings/.gitkeep"],
                         cwd=REPO, capture_output=True, text=True)
    assert res.returncode == 1  # the folder itself stays in the repository


def test_no_file_names_a_path_of_one_machine():
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                           check=True).stdout.split()
    # built here, so that this file does not name them itself
    paths = ["/" + "work/", "/" + "root/", "/" + "home/"]
    found = []
    for name in files:
        p = REPO / name
        if not p.is_file() or p.suffix in (".png", ".mcap", ".rrd"):
            continue
        text = p.read_text(errors="replace")
        found += [f"{name}: {m}" for m in paths if m in text]
    assert not found, found


def test_the_replay_hint_works_without_an_activated_environment(tmp_path, train_run):
    from typer.testing import CliRunner

    from softarm_cli.cli import app

    run = train_run(tmp_path / "run.mcap", 2, "record.camera_frames=false")
    rrd = tmp_path / "run.rrd"
    res = CliRunner().invoke(app, ["replay", str(run), "--save", str(rrd)])
    assert res.exit_code == 0, res.output
    hint = res.stdout.split("open it with `", 1)[1].split("`", 1)[0]
    exe, target = shlex.split(hint)
    assert Path(exe).is_absolute() and Path(exe).is_file() and target == str(rrd), hint
    if not os.access(exe, os.X_OK):
        pytest.fail(f"{exe} is not executable")
    # PATH without this environment's bin folder, as in a shell that did not activate it
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    done = subprocess.run([exe, "rrd", "verify", target], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr

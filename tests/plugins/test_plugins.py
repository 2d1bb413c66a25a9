"""Out-of-tree parts, end to end: the example packages beside this file (each with its
own pyproject.toml and entry point) are installed into a temporary folder as an
installer lays them out (the module and a dist-info whose entry_points.txt is the
pyproject's, written here from it: this environment has no wheel builder), and found
by a `softarm` process through that folder on PYTHONPATH, as any installed plug-in is. The controller kind "cauchy-map" passes `softarm check
controller`, trains, reports, evaluates and replays; the experiment "repeat" runs through
`softarm run`. Real subprocesses on the real simulator."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from softarm_cli.record.events import Note, Observation, StepSummary
from softarm_cli.record.reader import open_recording

# one xdist worker for this module, so that its module fixture (plugins) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("plugins")

HERE = Path(__file__).parent
SOFTARM = str(Path(sys.executable).with_name("softarm"))


def install(pkg: Path, target: Path) -> None:
    """The package's modules and a dist-info (METADATA, entry_points.txt) from its
    pyproject.toml into ``target``, the layout pip gives an installed wheel."""
    project = tomllib.loads((pkg / "pyproject.toml").read_text())["project"]
    name, version = project["name"], project["version"]
    for module in tomllib.loads((pkg / "pyproject.toml").read_text())["tool"]["setuptools"][
            "py-modules"]:
        shutil.copy(pkg / f"{module}.py", target / f"{module}.py")
    dist = target / f"{name.replace('-', '_')}-{version}.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = []
    for group, points in project["entry-points"].items():
        lines.append(f"[{group}]")
        lines += [f"{k} = {v}" for k, v in points.items()]
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def plugins(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    for pkg in ("softarm-cauchy-map", "softarm-repeat-experiment"):
        install(HERE / pkg, target)
    assert list(target.glob("softarm_cauchy_map-*.dist-info"))
    # the plug-ins first, then the softarm under test (this checkout, not whichever one
    # the environment installed)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), str(HERE.parents[1])])}

    def softarm(*args: str, cwd: Path) -> subprocess.CompletedProcess:
        return subprocess.run([SOFTARM, *args], capture_output=True, text=True, env=env,
                              cwd=cwd)

    return softarm


def test_without_the_plugin_the_kind_is_refused_with_the_installed_ones(tmp_path):
    done = subprocess.run([SOFTARM, "train", "--steps", "2", "--set",
                           "controller.kind=cauchy-map", "--out", str(tmp_path / "x.mcap")],
                          capture_output=True, text=True)
    assert done.returncode == 2
    line = done.stderr.strip()
    assert "controller.kind = 'cauchy-map': no such controller; installed: broyden, mlp, " \
           "neural-map, neural-map+, table" in line and "\n" not in line
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.slow
def test_an_installed_controller_kind_is_checked_trained_reported_evaluated_replayed(
        plugins, tmp_path):
    done = plugins("check", "controller", "cauchy-map", "--steps", "24", cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 6 and all(line.startswith("ok") for line in lines[:5]), lines
    assert lines[-1] == "controller cauchy-map: every check holds"

    run = tmp_path / "cauchy.mcap"
    done = plugins("train", "--set", "controller.kind=cauchy-map", "--set",
                   "controller.settings.width=2.0", "--set", "record.camera_frames=false",
                   "--steps", "8", "--out", str(run), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rec = open_recording(run)
    # 8 steps: the check above ran its learning; here the plug-in's kind is only carried
    # through every command
    assert len(list(rec.events(kinds=(StepSummary,)))) == 8
    assert 'kind = "cauchy-map"' in rec.config_toml and "width = 2.0" in rec.config_toml

    done = plugins("report", str(run), "--json", "--out", str(tmp_path / "rep"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["headline"]["steps"] == 8
    done = plugins("evaluate", str(run), "--targets", "3", "--json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["targets"] == 3
    done = plugins("replay", str(run), "--save", str(tmp_path / "cauchy.rrd"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "cauchy.rrd").stat().st_size > 0


@pytest.mark.slow
def test_an_installed_experiment_runs_through_the_one_loop(plugins, tmp_path):
    out = tmp_path / "repeat.mcap"
    done = plugins("run", "repeat", "--steps", "4", "--out", str(out), "--set",
                   "record.camera_frames=false", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rec = open_recording(out)
    assert rec.run_info["kind"] == "repeat"
    notes = [e.text for e in rec.events(kinds=(Note,)) if "from the first arrival" in e.text]
    assert len(notes) == 4 and notes[0] == "step 0: 0.00 px from the first arrival"
    arrivals = [e for e in rec.events(kinds=(Observation,)) if e.purpose == "repeat"]
    assert [e.step for e in arrivals] == [0, 1, 2, 3]
    done = plugins("run", "nope", "--steps", "1", cwd=tmp_path)
    assert done.returncode == 2
    assert "no such experiment; installed: characterize, evaluate, grasp-demo, grasp-evaluate, " \
           "grasp-train, repeat, train" in done.stderr

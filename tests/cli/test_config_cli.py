"""`softarm config show` and config errors, through CliRunner and the installed command."""

from __future__ import annotations

import subprocess
import tomllib

from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.config import config_from_toml, load_config

from tests.conftest import REPO

runner = CliRunner()


def test_show_prints_complete_config_that_loads_back():
    res = runner.invoke(app, ["config", "show", "--set", "run.steps=77",
                              "--set", "targets.start=random"])
    assert res.exit_code == 0, res.output
    data = tomllib.loads(res.output)
    assert data["run"]["steps"] == 77
    cfg = config_from_toml(res.output)
    assert cfg == load_config(None, ["run.steps=77", "targets.start=random"])
    # every section of the config appears
    for section in ("plant", "actuator", "hysteresis", "relaxation", "drift", "camera1",
                    "camera2", "lights", "network", "tolerance", "targets"):
        assert section in data


def test_shipped_paper_config_equals_defaults():
    assert load_config(REPO / "configs" / "paper-position.toml") == load_config(None)


def test_shipped_grasp_config_is_the_papers_section_iv():
    """configs/paper-grasp.toml: the position experiment (the defaults) with IV-C's
    orientation network: e^{-t/T}, T = 100 (IV-C's gamma), sigma = 5, epsilon = 0.1, 800
    steps."""
    import math

    import numpy as np

    from softarm_cli.control.network import OrientationMap
    from softarm_cli.sessions.grasp import orientation_network_config

    cfg = load_config(REPO / "configs" / "paper-grasp.toml")
    assert cfg == load_config(None)
    g = cfg.grasp
    assert (g.rate_time_scale, g.sigma, g.epsilon, g.steps) == (100.0, 5.0, 0.1, 800)
    net = orientation_network_config(cfg)
    assert net.neurons == 200
    assert (net.rate_time_scale, net.sigma, net.epsilon) == (100.0, 5.0, 0.1)
    m = OrientationMap.uniform(net, np.random.default_rng(0),
                               [0.0] * 4, [1.0] * 4, [30.0], [40.0])
    assert m.time_factor(100) == math.exp(-1.0)


def _one_line_error(res, *needles):
    assert res.exit_code == 2, res.output
    err = res.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in res.output + res.stderr
    for n in needles:
        assert n in err, err


def test_unknown_key(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[network]\nneuronz = 3\n")
    _one_line_error(runner.invoke(app, ["config", "show", "--config", str(f)]),
                    str(f), "network.neuronz", "allowed")


def test_wrong_type(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[network]\nneurons = \"many\"\n")
    _one_line_error(runner.invoke(app, ["config", "show", "--config", str(f)]),
                    "network.neurons", "integer")


def test_out_of_range_override():
    _one_line_error(runner.invoke(app, ["config", "show", "--set", "arm.pressure_max_psi=500"]),
                    "arm.pressure_max_psi", "allowed")


def test_bad_choice_and_list_length():
    _one_line_error(runner.invoke(app, ["config", "show", "--set", "targets.start=sideways"]),
                    "targets.start", "target, random")
    _one_line_error(runner.invoke(app, ["config", "show", "--set",
                                        "arm.total_pressure_psi=[60, 60]"]),
                    "arm.total_pressure_psi", "5 values")


def test_unreadable_and_invalid_files(tmp_path):
    _one_line_error(runner.invoke(app, ["config", "show", "--config", str(tmp_path / "no.toml")]),
                    "no.toml", "cannot read")
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nsteps = 3")
    _one_line_error(runner.invoke(app, ["config", "show", "--config", str(bad)]),
                    "bad.toml", "not valid TOML")


def test_cross_key_validation():
    _one_line_error(runner.invoke(app, ["config", "show", "--set",
                                        "targets.pressure_min_psi=[50, 50, 50]"]),
                    "targets.pressure_min_psi")


def test_installed_command(softarm_exe, tmp_path):
    ok = subprocess.run([softarm_exe, "config", "show"], capture_output=True, text=True,
                        timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert config_from_toml(ok.stdout) == load_config(None)
    f = tmp_path / "c.toml"
    f.write_text("[plant]\ntimestep_s = -1.0\n")
    bad = subprocess.run([softarm_exe, "config", "show", "--config", str(f)],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "plant.timestep_s" in bad.stderr
    assert "Traceback" not in bad.stderr

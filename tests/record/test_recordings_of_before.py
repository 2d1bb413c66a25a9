"""Recordings made before the controller kinds had their own settings still load,
report, replay, evaluate and resume: their recorded config is read into today's form
(config.migrate). The fixtures are real recordings of main 8db7eec (frames off):

- main-8db7eec-neural-map-plus.mcap: `softarm train --steps 10 --set
  controller.kind=neural-map+ --set controller.plus_init_targets=10 --set
  run.snapshot_every=5 --set record.camera_frames=false --set
  controller.plus_jacobian_rate=0.25`
- main-8db7eec-table.mcap: `softarm train --steps 8 --set controller.kind=table --set
  controller.table_neighbours=20 --set run.snapshot_every=4 --set
  record.camera_frames=false`

A resumed run reaches for the same targets the original drew (targets are seeded per
step, first draws) with the controller restored under the migrated config. (That it records what
main records when it resumes the same fixture, event by event but for the path in
its first note, was checked once by hand; main's own code is not part of the tests.)
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.config import config_from_toml, migrate
from softarm_cli.record.events import StepSummary, Target
from softarm_cli.record.reader import open_recording
from softarm_cli.runner import load_trained

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
PLUS = FIXTURES / "main-8db7eec-neural-map-plus.mcap"
TABLE = FIXTURES / "main-8db7eec-table.mcap"


def test_the_old_keys_are_read_into_the_new_form():
    rec = open_recording(PLUS)
    assert "plus_init_targets = 10" in rec.config_toml  # the old form, as recorded
    cfg = config_from_toml(rec.config_toml)
    assert cfg.controller.kind == "neural-map+"
    s = cfg.controller.settings
    assert (s.rate_floor, s.anneal_steps, s.anneal_from, s.sigma_end, s.secant) == \
        (0.05, 500, 300, 2.0, False)
    # its approach from below is the move's now ([approach]), as it was recorded
    assert (cfg.approach.below_psi, cfg.approach.hold_s) == (16.0, 0.25)
    # babbling and eq. (11)'s epsilon are the map's own keys now
    assert cfg.network.init_targets == 10 and cfg.network.epsilon == 0.25
    table = config_from_toml(open_recording(TABLE).config_toml)
    t = table.controller.settings
    assert (t.memory, t.neighbours, t.ridge, t.max_step_psi) == (4000, 20, 1.0, 5.0)
    # its fine-move Jacobian is the rule it learnt with, not today's defaults
    assert (t.prior, t.secant, t.jacobian, t.refit, t.jacobian_neighbours) == (
        "random", 0.0, "inverse", "coarse", 0)
    assert table.network.init_targets == 0  # neural-map+'s babbling was not table's
    assert table.grasp.rate_time_scale == 100.0  # grasp.gamma's new name


def test_migrate_says_what_each_old_key_became():
    data = {"controller": {"kind": "broyden", "broyden_rate": 0.5, "table_memory": 10},
            "grasp": {"gamma": 50.0}}
    notes = migrate(data)
    assert data == {"controller": {"kind": "broyden", "settings": {"rate": 0.5}},
                    "grasp": {"rate_time_scale": 50.0}}
    assert notes == ["grasp.gamma is now grasp.rate_time_scale",
                     "controller.broyden_rate is now controller.settings.rate",
                     "controller.table_memory is dropped (it was table's; controller.kind "
                     "is 'broyden')"]


def test_a_user_config_with_old_keys_loads_with_one_line_notes(tmp_path):
    cfg = tmp_path / "old.toml"
    cfg.write_text('[controller]\nkind = "table"\ntable_ridge = 2.0\n')
    res = CliRunner().invoke(app, ["config", "show", "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    assert "[controller.settings]" in res.output and "ridge = 2.0" in res.output
    assert f"warning: {cfg}: controller.table_ridge is now controller.settings.ridge" \
           in res.output


@pytest.mark.parametrize("fixture", [PLUS, TABLE])
def test_a_recording_of_before_loads_reports_and_replays(fixture, tmp_path):
    cfg, ctrl, snap, _ = load_trained(fixture)
    assert ctrl.kind == cfg.controller.kind and snap.final
    runner = CliRunner()
    res = runner.invoke(app, ["report", str(fixture), "--json", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    steps = len(list(open_recording(fixture).events(kinds=(StepSummary,))))
    assert json.loads(res.stdout)["headline"]["steps"] == steps
    res = runner.invoke(app, ["replay", str(fixture), "--save", str(tmp_path / "x.rrd")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "x.rrd").stat().st_size > 0
    res = runner.invoke(app, ["evaluate", str(fixture), "--targets", "2", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["targets"] == 2


@pytest.mark.slow
@pytest.mark.parametrize("fixture, at", [(PLUS, 5), (TABLE, 4)])
def test_a_recording_of_before_resumes(fixture, at, tmp_path):
    out = tmp_path / "resumed.mcap"
    total = len(list(open_recording(fixture).events(kinds=(StepSummary,))))
    res = CliRunner().invoke(app, ["train", "--resume", str(fixture), "--at-step", str(at),
                                   "--steps", str(total), "--out", str(out)])
    assert res.exit_code == 0, res.output
    rec = open_recording(out)
    assert [s.step for s in rec.events(kinds=(StepSummary,))] == list(range(at, total))
    def first_targets(r):  # a step's first draw (a redraw after lost lights draws on)
        firsts = {}
        for t in r.events(kinds=(Target,)):
            firsts.setdefault(t.step, t.pressures_psi)
        return {k: v for k, v in firsts.items() if k >= at}

    assert first_targets(rec) == first_targets(open_recording(fixture))
    # the resumed run's recorded config is today's form, and loads to the same
    assert "[controller.settings]" in rec.config_toml
    assert config_from_toml(rec.config_toml) == config_from_toml(
        open_recording(fixture).config_toml)

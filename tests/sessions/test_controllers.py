"""Every controller.kind behind the one Controller interface, on the real simulated arm.

The contract (each kind): a reach gives finite pressures and fine moves, learning
changes what the kind learns and a frozen session changes none of it, the state
survives a snapshot and refuses another kind's; the CLI's train, report, replay,
evaluate and train --resume work for each kind from the recordings alone. And each kind learns:
over a short real run at a fixed tolerance it needs fewer fine moves per target than
the same fresh controller with learning off needs for the same targets.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli import check
from softarm_cli.arm.sim import SimArm
from softarm_cli.cli import app
from softarm_cli.config import load_config
from softarm_cli.controllers import BUILTIN as CONTROLLER_KINDS
from softarm_cli.controllers import CONTROLLERS
from softarm_cli.controllers import controller_from_arrays, new_controller
from softarm_cli.errors import ControllerError
from softarm_cli.record.events import ListSink, NeuralMapEvent, StepSummary
from softarm_cli.record.reader import open_recording
from softarm_cli.sessions.position import PositionSession, train

#: what each kind learns (the arrays a frozen session must leave alone)
LEARNT = {"neural-map": ("w", "P", "A"), "neural-map+": ("w", "P", "A"),
          "broyden": ("M",), "table": ("mem_u", "mem_P"),
          "mlp": ("coef_0", "intercept_1", "adam_m_0", "mem_P")}
# short runs: fine moves from the first step, a small babble for neural-map+
SHORT = ["tolerance.amplitude_px=0", "tolerance.floor_px=3.0", "network.init_targets=20",
         "fine.max_moves=10"]


#: the kinds learnt as they are measured: neural-map+'s defaults repeat neural-map step
#: for step before its annealing (step 300), so its learning test runs its shipped
#: config (the approach from below, eq. (11)'s epsilon 0.3)
AS_MEASURED = {"neural-map+": Path(__file__).resolve().parents[2] / "configs"
               / "neural-map-plus.toml"}


def _session(kind: str, seed: int, learn: bool = True, ctrl=None, config=None):
    cfg = load_config(config, [f"controller.kind={kind}", *SHORT])
    rng = np.random.default_rng(seed)
    arm = SimArm(cfg, seed=seed)
    sink = ListSink()
    ctrl = new_controller(cfg, rng) if ctrl is None else ctrl
    return cfg, arm, sink, PositionSession(arm, ctrl, cfg, sink, rng, learn=learn)


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_every_kind_keeps_the_controller_contract(kind):
    cfg, arm, sink, session = _session(kind, 5)
    try:
        ctrl = session.controller
        assert ctrl.kind == kind
        u = np.array([300.0, 250.0, 330.0, 240.0])
        reach = ctrl.coarse(u)
        assert reach.pressures_psi.shape == (3,) and np.all(np.isfinite(reach.pressures_psi))
        dp = reach.correction(u + 5.0)
        assert dp.shape == (3,) and np.all(np.isfinite(dp))
        before = {k: np.copy(v) for k, v in ctrl.to_arrays().items()}
        outcome = train(session, 0, 12)
        assert len(outcome.summaries) == 12
        after = ctrl.to_arrays()
        assert any(not np.array_equal(before[k], after[k]) for k in LEARNT[kind]), "nothing learnt"
        # the map kinds show their map every step; the others have none to show
        maps = sum(isinstance(e, NeuralMapEvent) for e in sink.events)
        assert maps == (12 if kind.startswith("neural-map") else 0)
        # the state survives a snapshot: the same coarse move from the restored one
        again = controller_from_arrays(cfg, {k: np.copy(v) for k, v in after.items()})
        np.testing.assert_array_equal(again.coarse(u).pressures_psi, ctrl.coarse(u).pressures_psi)
        # frozen: a few more reaches change nothing that is learnt
        frozen = PositionSession(arm, again, cfg, ListSink(), np.random.default_rng(1),
                                 learn=False)
        for t in range(3):
            frozen.step(100 + t)
        final = again.to_arrays()
        for k in LEARNT[kind]:
            np.testing.assert_array_equal(final[k], after[k])
    finally:
        arm.close()
    # another kind's snapshot is refused with a ControllerError, not a crash
    other = "table" if kind != "table" else "broyden"
    with pytest.raises(ControllerError):
        controller_from_arrays(load_config(None, [f"controller.kind={other}"]), after)


# mlp's learning test is its own, shorter one (tests/control/test_mlp.py): 140 steps of
# this test at its 2-3 steps/s would cost a minute of the suite's budget. neural-map's is
# tests/sessions/test_learning.py's 280 steps (fine moves fall threefold, to the paper's
# 2 or fewer), which its 80 steps here repeated; neural-map+ keeps the check's run on the
# map's code (the same coarse move and learning rules, at other settings)
@pytest.mark.slow
@pytest.mark.parametrize("kind", [k for k in CONTROLLER_KINDS if k not in ("mlp", "neural-map")])
def test_every_kind_cuts_the_fine_moves_by_learning(kind):
    # `softarm check controller`'s real run at N steps: N learning steps (80), then the
    # same targets of steps N/2..N-1 (targets are drawn per step) reached by the same
    # fresh controller with learning off: what learning bought. Its two check lines must
    # pass (no target's pressures handed over; learns), and by a margin. The ratio
    # learnt / never over steps 40-79 (run.seed 3, 4, 5, which seeds targets, arm and
    # controller): neural-map 0.41, 0.45, 0.36; broyden 0.63, 0.49, 0.57; table 0.21,
    # 0.24, 0.18. neural-map+ as measured learns faster and its approach costs physics,
    # so it runs 60 steps (steps 30-59: 0.43, 0.40, 0.34; the CPU of neural-map's 80).
    # The test runs seed 4, where every kind is at least 0.2 under the bound (broyden's
    # seed 3 is the closest of all to it). The 100 steps (and steps 60-99) this test ran
    # before took 10-20 % more CPU for no larger margin. tests/test_check.py ran the same
    # check for 24 steps per kind on top of this; this run is that check's for the
    # built-in kinds.
    config = AS_MEASURED.get(kind)
    n = 60 if config is not None else 80
    # no babbling: the ratios above are from the random start
    cfg = load_config(config, [f"controller.kind={kind}", "run.seed=4", "network.init_targets=0",
                               "tolerance.amplitude_px=0", "tolerance.floor_px=3.0",
                               "fine.max_moves=10"])
    # as shipped, its moves come up from below (the part of it neural-map lacks)
    assert (cfg.approach.below_psi > 0) == (config is not None)
    run = check.short_run(CONTROLLERS.get(kind), cfg, n)
    assert all(line.ok for line in run.lines()), [line.detail for line in run.lines()]
    # a reach that lost the lights has no summary (and its step draws another target)
    assert run.handed > 0 and run.targets >= n
    assert len(run.learnt) == n // 2 and len(run.never) >= n // 4
    assert np.mean(run.learnt) < 0.7 * np.mean(run.never), (np.mean(run.learnt),
                                                           np.mean(run.never))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["neural-map+", "broyden", "table"])
def test_train_report_replay_evaluate_and_resume_work_for_every_kind(kind, tmp_path, train_run):
    sets = [f"controller.kind={kind}", "run.snapshot_every=4", *SHORT]
    run = train_run(tmp_path / "run.mcap", 8, *sets)
    rec = open_recording(run)
    assert len(list(rec.events(kinds=(StepSummary,)))) == 8
    runner = CliRunner()
    res = runner.invoke(app, ["report", str(run), "--json", "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report["headline"]["steps"] == 8
    # only the maps record their neurons
    assert (report["active_neurons"] is None) == (not kind.startswith("neural-map"))
    res = runner.invoke(app, ["replay", str(run), "--save", str(tmp_path / "run.rrd")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "run.rrd").stat().st_size > 0
    res = runner.invoke(app, ["evaluate", str(run), "--targets", "2", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["targets"] == 2
    res = runner.invoke(app, ["train", "--resume", str(run), "--at-step", "4", "--steps", "6",
                              "--out", str(tmp_path / "resumed.mcap")])
    assert res.exit_code == 0, res.output
    resumed = [s.step for s in open_recording(tmp_path / "resumed.mcap").events(kinds=(StepSummary,))]
    assert resumed == [4, 5]

"""The position session learns on the real simulated arm: fine moves per target fall."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config
from softarm_cli.record.events import ListSink, Move, NeuralMapEvent, StepSummary, Target
from softarm_cli.control.neural import build_map
from softarm_cli.sessions.position import PositionSession, train


@pytest.mark.slow
def test_fine_moves_fall_at_fixed_tolerance():
    # a fixed tolerance, so that fewer fine moves can only come from learning
    cfg = load_config(None, ["tolerance.amplitude_px=0", "tolerance.floor_px=3.0"])
    rng = np.random.default_rng(3)
    arm = SimArm(cfg, seed=3)
    sink = ListSink()
    session = PositionSession(arm, build_map(cfg, rng), cfg, sink, rng)
    # 280 steps: the paper-scale workspace (~750 mm, issue 8) takes longer to learn
    # than the old 250 mm one did in 120, and the paper's "about 2 fine moves" is for
    # t > 250; over steps 170-199 a single slow target decides the mean (main's code
    # gave 1.8-2.7 there over seeds 3-6, 1.17 and 1.40 over steps 250-279 for seeds 3, 4)
    outcome = train(session, 0, 280)
    arm.close()
    fine = np.array([s.fine_moves for s in outcome.summaries])
    coarse = np.array([s.coarse_error_px for s in outcome.summaries])
    assert fine[:30].mean() > 3 * fine[-30:].mean()
    assert np.median(coarse[-30:]) < 0.5 * np.median(coarse[:30])
    assert fine[-30:].mean() <= 2.0
    # every step emitted its summary and its neural map, and the Jacobians were updated
    assert sum(isinstance(e, StepSummary) for e in sink.events) == 280
    assert sum(isinstance(e, NeuralMapEvent) for e in sink.events) == 280
    assert sum(s.jacobian_updates for s in outcome.summaries) > 100
    # no NaN ever reached the network
    assert np.isfinite(session.net.w).all() and np.isfinite(session.net.A).all()
    # extra moves come only after five fine moves that missed, and each summary counts
    # the moves of its reach (the moves since the last target; a reach that lost the
    # lights has no summary). test_fine_loop.py forces extra moves, so the rule is also
    # checked where they certainly exist.
    reach: list[Move] = []
    for e in sink.events:
        if isinstance(e, Target):
            reach = []
        elif isinstance(e, Move) and e.kind != "coarse":
            reach.append(e)
        elif isinstance(e, StepSummary):
            assert [m.index for m in reach] == list(range(1, e.fine_moves + 1))
            extra = [m.index for m in reach if m.kind == "extra"]
            assert len(extra) == e.extra_moves and all(i % 6 == 0 for i in extra)


def _trained(seed: int, steps: int):
    """A sim arm and a network trained on it for a few steps (the paper's defaults)."""
    cfg = load_config(None)
    rng = np.random.default_rng(seed)
    arm = SimArm(cfg, seed=seed)
    net = build_map(cfg, rng)
    train(PositionSession(arm, net, cfg, ListSink(), rng), 0, steps)
    return cfg, rng, arm, net


def test_frozen_network_does_not_learn():
    cfg, rng, arm, net = _trained(0, 20)
    before = {k: v.copy() for k, v in net.to_arrays().items()}
    session = PositionSession(arm, net, cfg, ListSink(), rng, learn=False)
    done = [session.step(t, tolerance_step=10_000) for t in range(3)]
    assert any(s is not None for s in done)
    arm.close()
    after = net.to_arrays()
    for k in ("w", "P", "A"):
        assert np.array_equal(before[k], after[k])


def test_babbling_start_puts_neurons_on_observed_targets(tmp_path):
    from typer.testing import CliRunner

    from softarm_cli.cli import app
    from softarm_cli.record.events import Observation
    from softarm_cli.record.reader import open_recording

    out = tmp_path / "babble.mcap"
    res = CliRunner().invoke(app, ["train", "--steps", "1", "--out", str(out), "--set",
                                   "network.init_targets=12", "--set",
                                   "network.init_spread_px=2.0"])
    assert res.exit_code == 0, res.output
    rec = open_recording(out)
    babble = [o.u for o in rec.events(kinds=(Observation,))
              if o.purpose == "babble" and o.u is not None]
    assert len(babble) == 12
    seen = np.asarray(babble)
    # the snapshot after step 0: every neuron lies near one of the observed targets
    w = rec.load_snapshot("final").arrays["w"]
    nearest = np.min(np.linalg.norm(w[:, None, :] - seen[None], axis=2), axis=1)
    # 4-D noise of 2 px has a mean norm of about 3.8 px; the image-wide start gives tens of px
    assert np.median(nearest) < 8.0
    assert w.shape == (200, 4)


def test_evaluate_warm_up_then_rest_like_the_papers_pause():
    from softarm_cli.record.events import Note
    from softarm_cli.sessions.position import evaluate

    cfg, rng, arm, net = _trained(5, 10)
    sink = ListSink()
    session = PositionSession(arm, net, cfg, sink, rng, learn=False)
    measured = evaluate(session, 2, warm_up=3, rest_s=3600.0)
    arm.close()
    assert [s.step for s in measured] == [3, 4]  # numbered on from the warm-up
    summaries = [e for e in sink.events if isinstance(e, StepSummary)]
    assert [s.step for s in summaries] == [0, 1, 2, 3, 4]
    rest = [e for e in sink.events if isinstance(e, Note) and "resting" in e.text]
    assert len(rest) == 1 and rest[0].step == 3
    # the hour passed on the arm's clock between the warm-up and the measured targets
    assert summaries[3].t_s - summaries[2].t_s > 3600.0

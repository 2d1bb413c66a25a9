"""The approach from below (Observer.approach, ``[approach]``: the move's, for every
controller kind) on the real simulated arm: what it commands, and what it is for: the
tubes' hysteresis makes the posture at given pressures depend on the way there, and
coming up from below every time takes most of that away."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_cli.arm.limits import clamp_pressures
from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config, pressure_step_psi
from softarm_cli.controllers import new_controller
from softarm_cli.record.events import ListSink, Move, PressureCommandEvent
from softarm_cli.sessions.observe import Observer
from softarm_cli.sessions.position import POSITION_JOINTS, PositionSession, train


def _commands_by_move(events) -> dict[int, list[PressureCommandEvent]]:
    out: dict[int, list[PressureCommandEvent]] = {}
    for e in events:
        if isinstance(e, PressureCommandEvent):
            out.setdefault(e.move, []).append(e)
    return out


def _train(kind: str, steps: int = 4, *sets: str):
    # the floor tolerance from step 0, so that the reaches make fine moves
    cfg = load_config(None, [f"controller.kind={kind}", "tolerance.amplitude_px=0", *sets])
    rng = np.random.default_rng(3)
    sink = ListSink()
    arm = SimArm(cfg, seed=3)
    try:
        train(PositionSession(arm, new_controller(cfg, rng), cfg, sink, rng), 0, steps)
    finally:
        arm.close()
    return cfg, sink.events


@pytest.mark.parametrize("kind", ["neural-map", "table"])
def test_any_kind_comes_up_from_below_on_every_move(kind):
    # the approach is the move's: the paper's map and a baseline take it alike
    cfg, events = _train(kind, 4, "approach.below_psi=12", "approach.hold_s=0.3")
    below, hold = cfg.approach.below_psi, cfg.approach.hold_s
    assert (below, hold) == (12.0, 0.3)
    lsb = pressure_step_psi(cfg)
    commands = _commands_by_move(events)
    moves = [e for e in events if isinstance(e, Move)]
    assert any(m.kind == "coarse" for m in moves) and any(m.kind != "coarse" for m in moves)
    dipped_fine = 0
    for m in moves:
        sent = commands[m.move]
        final = np.asarray(sent[-1].pressures_psi)[:3]
        np.testing.assert_allclose(final, m.pressures_psi)
        dp = np.asarray(m.dp_psi)
        # falls by a command step at least (as Observer.approach decides); a dp of
        # -1e-15 psi is float rounding of two equal commands
        falls = np.ones(3, bool) if m.kind == "coarse" else dp < -0.5 * lsb
        if not falls.any():
            assert len(sent) == 1  # rising joints are on the rising branch already
            continue
        assert len(sent) == 2
        dip = np.asarray(sent[0].pressures_psi)
        full = dip.copy()
        full[:3] = np.where(falls, final - below, final)
        want = clamp_pressures(cfg.arm, full)[:3]  # never below the tube's allowed range
        np.testing.assert_allclose(dip[:3], want, atol=lsb)
        assert sent[1].t_s - sent[0].t_s >= hold - 0.011  # held there (control periods)
        dipped_fine += m.kind != "coarse"
    assert dipped_fine > 0


@pytest.mark.parametrize("kind", ["neural-map", "neural-map+"])
def test_moves_are_direct_by_default_as_the_papers(kind):
    # approach.below_psi = 0 by default, for neural-map+ too (it was its own default)
    _, events = _train(kind, 2)
    commands = _commands_by_move(events)
    assert all(len(commands[m.move]) == 1 for m in events if isinstance(m, Move))


def test_coming_up_from_below_makes_the_posture_repeatable():
    cfg = load_config(None)
    lo, hi = np.asarray(cfg.targets.pressure_min_psi), np.asarray(cfg.targets.pressure_max_psi)
    rng = np.random.default_rng(7)
    arm = SimArm(cfg, seed=7)
    obs = Observer(arm, cfg, ListSink())

    def lights_px() -> np.ndarray:
        px = np.asarray(arm.ground_truth().lights_px).reshape(2, 2, 2)
        return px.mean(axis=1).ravel()  # the lights' midpoint in each camera

    scatter = {0.0: [], 16.0: []}
    try:
        for _ in range(4):
            goal = rng.uniform(lo, hi)
            starts = [rng.uniform(lo, hi) for _ in range(4)]
            for below in scatter:
                seen = []
                for start in starts:
                    obs.send_joints(POSITION_JOINTS, start)
                    obs.settle()
                    obs.approach(POSITION_JOINTS, goal, below, 0.25, every_joint=True)
                    obs.settle()
                    seen.append(lights_px())
                seen = np.asarray(seen)
                scatter[below].append(np.abs(seen - seen.mean(axis=0)).max())
    finally:
        arm.close()
    direct, from_below = np.mean(scatter[0.0]), np.mean(scatter[16.0])
    assert direct > 2.0  # px: the hysteresis is there to be taken away
    assert from_below < 0.3 * direct


def test_the_creep_remembers_a_start_held_long_enough():
    """From below, the arrival still depends on the start posture once the arm has held
    it for two minutes: the creep (relaxation.*) crept towards it and remembers it; with
    the creep off, the same dwell leaves the arrival more repeatable than no dwell with
    it (so even the short stays' scatter is mostly the creep's)."""
    from softarm_cli.sessions.characterize import characterize_repeatability

    def scatter(dwell_s: float, *sets: str) -> float:
        cfg = load_config(None, list(sets))
        arm = SimArm(cfg, seed=3)
        try:
            r = characterize_repeatability(arm, cfg, targets=4, starts=3, below_psi=(16.0,),
                                           seed=3, dwell_s=dwell_s)
        finally:
            arm.close()
        assert r["dwell_s"] == dwell_s
        return r["mean_px"][0]

    left, held = scatter(0.0), scatter(120.0)
    assert held > 2.0 * left  # px, max-norm: what a history-blind coarse move cannot know
    assert scatter(120.0, "relaxation.enabled=false") < 0.5 * left

"""The fine loop (sessions/fine.py) on the real simulated arm: extra moves and the cap.

A tolerance no observation can meet (0.01 px) forces every reach through the whole
schedule of section III-C, so the extra moves are there to be checked, not assumed.
"""

from __future__ import annotations

import numpy as np

from softarm_cli.arm.limits import pressure_limits
from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config, pressure_step_psi
from softarm_cli.record.events import ListSink, Move
from softarm_cli.control.neural import build_map
from softarm_cli.sessions.position import PositionSession, train

MAX_MOVES = 13  # fine 1-5, extra 6, fine 7-11, extra 12, fine 13, then the cap


def test_extra_moves_come_after_five_missed_fine_moves_along_the_last_move():
    cfg = load_config(None, ["tolerance.amplitude_px=0", "tolerance.floor_px=0.01",
                             f"fine.max_moves={MAX_MOVES}"])
    rng = np.random.default_rng(4)
    arm = SimArm(cfg, seed=4)
    sink = ListSink()
    try:
        outcome = train(PositionSession(arm, build_map(cfg, rng), cfg, sink, rng), 0, 2)
    finally:
        arm.close()
    assert len(outcome.summaries) == 2
    lsb = pressure_step_psi(cfg)
    lo, hi = (np.asarray(x)[:3] for x in pressure_limits(cfg.arm))
    for summary in outcome.summaries:
        assert summary.capped and summary.fine_moves == MAX_MOVES and summary.extra_moves == 2
        moves = [e for e in sink.events if isinstance(e, Move) and e.step == summary.step
                 and e.kind != "coarse"]
        assert [m.index for m in moves] == list(range(1, MAX_MOVES + 1))
        assert [m.index for m in moves if m.kind == "extra"] == [6, 12]
        assert not any(m.reached for m in moves)
        for i, m in enumerate(moves):
            if m.kind != "extra":
                continue
            last = next(p for p in reversed(moves[:i]) if np.any(np.asarray(p.dp_psi) != 0))
            want = 0.5 * np.asarray(last.dp_psi)  # fine.extra_scale x the last move's dP
            sent = np.asarray(m.pressures_psi)
            free = (sent > lo) & (sent < hi)  # a clipped joint cannot follow the rule
            assert free.any()
            # the command is quantised to the 11-bit pressure step
            np.testing.assert_allclose(np.asarray(m.dp_psi)[free], want[free], atol=lsb)

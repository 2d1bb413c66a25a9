"""The one run loop (sessions/loop.py) on a small real experiment of plain numbers: no
arm, no file, no clock. Steps in order, void steps drawn again with a note and the
lost-lights limit, the snapshot cadence and the final snapshot, the stop flag, a start
that was stopped, a resume from a later step."""

from __future__ import annotations

import pytest

from softarm_cli.errors import ArmError
from softarm_cli.sessions.experiment import Stopped
from softarm_cli.sessions.loop import Loop, lost_limit, run_experiment


class Counting:
    """Step t is void the first ``void.get(t, 0)`` times it is tried."""

    snapshots = True

    def __init__(self, void=None, stop_at=None, started=True):
        self.void = dict(void or {})
        self.stop_at = stop_at
        self.started = started
        self.log: list = []

    def start(self) -> bool:
        self.log.append("start")
        return self.started

    def step(self, t):
        if t == self.stop_at:
            raise Stopped()
        if self.void.get(t, 0) > 0:
            self.void[t] -= 1
            return None
        self.log.append(t)
        return t * 10

    def snapshot(self, t_next, final):
        self.log.append(("final" if final else "snap", t_next))

    def note(self, text):
        self.log.append(text)


def test_steps_in_order_with_snapshots_every_k_and_a_final_one():
    exp = Counting(void={2: 1})
    seen = []
    out = run_experiment(exp, 0, 7, snapshot_every=3, on_step=seen.append)
    assert out.results == seen == [0, 10, 20, 30, 40, 50, 60]
    assert (out.first_step, out.next_step, out.interrupted, out.lost) == (0, 7, False, 1)
    assert exp.log == ["start", 0, 1, "step 2: the lights were lost during the reach; drawing "
                       "a new target for the same step", 2, ("snap", 3), 3, 4, 5, ("snap", 6),
                       6, ("final", 7)]


def test_a_resumed_run_counts_its_cadence_from_its_first_step():
    exp = Counting()
    out = run_experiment(exp, 4, 9, snapshot_every=2)
    assert out.results == [40, 50, 60, 70, 80] and out.next_step == 9
    assert [e for e in exp.log if isinstance(e, tuple)] == [("snap", 6), ("snap", 8),
                                                           ("final", 9)]


def test_the_stop_flag_ends_after_the_current_step_and_a_stopped_step_is_dropped():
    flag = []
    exp = Counting()
    out = run_experiment(exp, 0, 10, snapshot_every=100, stop=lambda: bool(flag),
                         on_step=lambda r: flag.append(1) if r == 20 else None)
    assert out.results == [0, 10, 20] and out.interrupted and out.next_step == 3
    assert exp.log[-1] == ("final", 3)
    out = run_experiment(Counting(stop_at=1), 0, 5, snapshot_every=100)
    assert out.results == [0] and out.interrupted and out.next_step == 1


def test_a_start_that_was_stopped_makes_no_step_and_no_snapshot():
    exp = Counting(started=False)
    out = run_experiment(exp, 5, 10, snapshot_every=1)
    assert exp.log == ["start"] and out.results == [] and out.interrupted
    assert out.next_step == 5


def test_lights_lost_on_most_reaches_fail_the_run_but_keep_the_final_snapshot():
    assert lost_limit(0, 0) == 60 and lost_limit(9, 5) == 100
    exp = Counting(void={1: 10 ** 6})
    with pytest.raises(ArmError, match="lost on most reaches"):
        run_experiment(exp, 0, 5, snapshot_every=100)
    assert exp.log[-1] == ("final", 1)  # step 1 never made: a resume starts there
    assert sum(isinstance(e, str) and "lights were lost" in e for e in exp.log) == \
        lost_limit(1, 0) + 1


def test_an_experiment_without_snapshots_gets_none_and_a_loop_goes_on_from_where_it_was():
    exp = Counting()
    exp.snapshots = False
    run_experiment(exp, 0, 3, snapshot_every=1)
    assert not [e for e in exp.log if isinstance(e, tuple)]
    loop = Loop(Counting(), 0)
    loop.run(2)
    loop.run(4)
    assert loop.outcome().results == [0, 10, 20, 30]

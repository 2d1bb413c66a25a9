"""The table's forgetting (control/table.py, ``forget_pairs``) on hand-computed cases: a
pair's weight is e^(-age / forget_pairs), its age the pairs stored after it, also once
the ring has wrapped; on a plant that drifted (the same lights need other pressures
now) the forgetting table's coarse move is today's plant's and the one that forgets
nothing is between the two; off, every pair weighs the same; the snapshot keeps the
ages."""

from __future__ import annotations

import numpy as np

from softarm_cli.config import load_config
from softarm_cli.control.table import TableController

A_TRUE = np.array([[4.0, 0.0, 1.0], [0.0, -3.0, 1.0], [3.0, 1.0, 0.0], [0.0, 2.0, -4.0]])
C_TRUE = np.array([300.0, 200.0, 300.0, 200.0])
DRIFT_PSI = np.array([2.0, -1.5, 1.0])  # the plant now needs this much more pressure
TARGET_P = np.array([33.0, 38.0, 41.0])


def _plant(P: np.ndarray, drifted: bool) -> np.ndarray:
    """Lights (px) at P: linear, and after the drift at P - DRIFT_PSI's old lights."""
    return C_TRUE + A_TRUE @ (P - (DRIFT_PSI if drifted else 0.0))


def _table(*sets: str, old: int = 300, new: int = 60) -> TableController:
    cfg = load_config(None, ["controller.kind=table", "controller.settings.ridge=1e-6",
                             "controller.settings.neighbours=360", *sets])
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    rng = np.random.default_rng(4)
    for drifted, n in ((False, old), (True, new)):
        for P in rng.uniform(20.0, 50.0, size=(n, 3)):
            assert ctrl.store(_plant(P, drifted), P)
    return ctrl


def test_the_weight_is_exponential_in_the_pairs_stored_since():
    cfg = load_config(None, ["controller.kind=table", "controller.settings.memory=50",
                             "controller.settings.forget_pairs=10"])
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    for i in range(80):  # the ring wraps: slot 29 holds the newest, slot 30 the oldest kept
        ctrl.store(np.full(4, float(i)), np.full(3, float(i)))
    slots = np.arange(50)
    age = 79.0 - ctrl.mem_P[slots, 0]  # what each slot holds says when it was stored
    np.testing.assert_allclose(ctrl._recency(slots), np.exp(-age / 10.0))
    assert ctrl._recency(np.array([29]))[0] == 1.0
    np.testing.assert_allclose(ctrl._recency(np.array([30]))[0], np.exp(-4.9))


def test_off_every_pair_weighs_the_same():
    ctrl = _table()
    assert ctrl.forget == 0.0 and ctrl._recency(np.arange(ctrl.size)) == 1.0


def test_a_forgetting_table_reaches_the_drifted_plant():
    want = TARGET_P  # today's plant puts the lights at target with these pressures
    target = _plant(TARGET_P, drifted=True)
    stale = _table().fit(target)[0]
    forgetting = _table("controller.settings.forget_pairs=15").fit(target)[0]
    # hand-computed: the plain fit is the weighted mean of the two plants' answers,
    # 300 old pairs against 60 new (equal kernel weights on a linear plant: 5/6 old)
    np.testing.assert_allclose(stale, want - DRIFT_PSI * 300 / 360, atol=0.15)
    # forgetting over 15 pairs: the 300 old ones weigh e^(-60/15) = 2 % of the new at most
    assert np.abs(forgetting - want).max() < 0.05
    assert np.abs(stale - want).max() > 1.0


def test_the_snapshot_keeps_the_ages():
    ctrl = _table("controller.settings.forget_pairs=15", "controller.settings.memory=200")
    again = TableController.from_arrays(ctrl.cfg, ctrl.to_arrays())
    target = _plant(TARGET_P, drifted=True)
    np.testing.assert_array_equal(again.fit(target)[0], ctrl.fit(target)[0])
    np.testing.assert_array_equal(again._recency(np.arange(200)), ctrl._recency(np.arange(200)))

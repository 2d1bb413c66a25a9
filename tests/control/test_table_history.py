"""The table's history term (control/table.py, ``history_moves``) on hand-computed cases:
the mean of the commands is the exponential mean it says, a plant whose lights depend on
that mean (creep's memory, linearised) is fitted exactly with it and missed without it,
the reach tells the table every command, and the snapshot keeps the histories; and
configs/table-coarse.toml (issue 21 item 5) keeps the controller contract."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from softarm_cli import check
from softarm_cli.config import load_config
from softarm_cli.controllers import CONTROLLERS
from softarm_cli.control.table import TableController
from softarm_cli.errors import ControllerError

A_TRUE = np.array([[4.0, 0.0, 1.0], [0.0, -3.0, 1.0], [3.0, 1.0, 0.0], [0.0, 2.0, -4.0]])
C_TRUE = np.array([300.0, 200.0, 300.0, 200.0])
CREEP = 0.05  # the effective pressure is pulled this share of the way to the history


def _plant(P: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Lights (px) at commanded P after the history h (psi): u = c + A p_e with
    p_e = P + CREEP (h - P)."""
    return C_TRUE + A_TRUE @ (P + CREEP * (h - P))


def _needed(u: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The P that puts the lights at u (on the plant's surface) after the history h."""
    p_e = np.linalg.pinv(A_TRUE) @ (u - C_TRUE)
    return (p_e - CREEP * h) / (1.0 - CREEP)


def test_the_mean_of_the_commands_is_exponential_in_commands():
    cfg = load_config(None, ["controller.kind=table", "controller.settings.history_moves=2"])
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    assert ctrl.present_history() is None
    p1, p2, p3 = np.array([10.0, 20.0, 30.0]), np.array([30.0, 20.0, 10.0]), np.zeros(3)
    np.testing.assert_array_equal(ctrl.commanded(p1), p1)  # the first: its own
    np.testing.assert_array_equal(ctrl.present_history(), p1)
    lam = 1.0 - np.exp(-0.5)
    np.testing.assert_allclose(ctrl.commanded(p2), p1)  # the mean before p2
    h2 = p1 + lam * (p2 - p1)
    np.testing.assert_allclose(ctrl.present_history(), h2)
    np.testing.assert_allclose(ctrl.commanded(p3), h2)
    np.testing.assert_allclose(ctrl.present_history(), h2 + lam * (p3 - h2))


def test_off_the_table_keeps_no_history():
    ctrl = TableController.initial(load_config(None, ["controller.kind=table"]),
                                   np.random.default_rng(1))
    assert ctrl.history_moves == 0.0
    ctrl.commanded(np.ones(3))
    assert ctrl.present_history() is None
    assert "mem_h" not in ctrl.to_arrays() and "history" not in ctrl.to_arrays()


def _creeping_table(moves: float, pairs: int = 300, seed: int = 3) -> tuple[TableController,
                                                                              np.ndarray]:
    """A table that stored ``pairs`` commands of a creeping plant; the plant's history is
    the exponential mean of 4 commands whatever the table's ``history_moves``. Returns
    the table and the plant's present history."""
    cfg = load_config(None, ["controller.kind=table", "controller.settings.ridge=1e-6",
                             f"controller.settings.history_moves={moves}",
                             f"controller.settings.neighbours={pairs}"])
    ctrl = TableController.initial(cfg, np.random.default_rng(1))
    plant = TableController.initial(load_config(None, [
        "controller.kind=table", "controller.settings.history_moves=4"]),
        np.random.default_rng(1))
    for P in np.random.default_rng(seed).uniform(20.0, 50.0, size=(pairs, 3)):
        h = plant.commanded(P)
        h_table = ctrl.commanded(P)
        assert ctrl.store(_plant(P, h), P, h_table)
    return ctrl, plant.present_history()


def test_with_the_history_the_coarse_move_is_exact_on_a_creeping_plant():
    ctrl, h_now = _creeping_table(4.0)
    np.testing.assert_allclose(ctrl.present_history(), h_now)
    u_star = C_TRUE + A_TRUE @ np.array([33.0, 38.0, 41.0])
    a, _ = ctrl.fit(u_star)
    np.testing.assert_allclose(a, _needed(u_star, h_now), atol=1e-6)


def test_without_the_history_the_same_plant_is_missed():
    ctrl, h_now = _creeping_table(0.0)
    u_star = C_TRUE + A_TRUE @ np.array([33.0, 38.0, 41.0])
    a, _ = ctrl.fit(u_star)
    miss = np.abs(a - _needed(u_star, h_now)).max()
    assert miss > 0.05  # psi: the history's share the table cannot see
    # and a table that keeps a history of another time constant misses less than none
    ctrl8, _ = _creeping_table(8.0)
    assert np.abs(ctrl8.fit(u_star)[0] - _needed(u_star, h_now)).max() < miss


def test_the_reach_tells_the_table_every_command():
    ctrl, _ = _creeping_table(3.0, pairs=40)
    before = ctrl.present_history()
    slot = ctrl.next_slot
    reach = ctrl.coarse(C_TRUE + A_TRUE @ np.array([30.0, 30.0, 30.0]))
    sent = np.array([30.0, 31.0, 32.0])
    reach.started(sent, C_TRUE + A_TRUE @ sent, learn=True)
    np.testing.assert_allclose(ctrl.mem_h[slot], before)  # the mean before the coarse move
    lam = 1.0 - np.exp(-1.0 / 3.0)
    after_coarse = before + lam * (sent - before)
    np.testing.assert_allclose(ctrl.present_history(), after_coarse)
    dP = np.array([1.0, -1.0, 0.5])
    reach.moved(dP, np.zeros(4), C_TRUE + A_TRUE @ (sent + dP), learn=False)
    # frozen: nothing stored, but the arm was still commanded, so the mean moves on
    assert ctrl.next_slot == slot + 1
    np.testing.assert_allclose(ctrl.present_history(),
                               after_coarse + lam * (sent + dP - after_coarse))


def test_the_snapshot_keeps_the_histories():
    ctrl, _ = _creeping_table(4.0, pairs=60)
    arrays = ctrl.to_arrays()
    again = TableController.from_arrays(ctrl.cfg, arrays)
    np.testing.assert_array_equal(again.present_history(), ctrl.present_history())
    u = C_TRUE + A_TRUE @ np.array([35.0, 35.0, 35.0])
    np.testing.assert_array_equal(again.fit(u)[0], ctrl.fit(u)[0])
    del arrays["mem_h"]
    with pytest.raises(ControllerError, match="lacks mem_h"):
        TableController.from_arrays(ctrl.cfg, arrays)


# `softarm check controller`'s short run (tests/test_check.py)
SHORT = ["tolerance.amplitude_px=0", "tolerance.floor_px=3.0", "fine.max_moves=10",
         "record.frames=none"]
COARSE = Path(__file__).resolve().parents[2] / "configs" / "table-coarse.toml"


def test_the_coarse_config_passes_the_pure_checks():
    # its snapshot must carry the histories, or a resumed run would not repeat the run
    cfg = load_config(COARSE, SHORT)
    assert cfg.controller.settings.history_moves > 0 and cfg.controller.settings.terms == "quadratic"
    kind = CONTROLLERS.get("table")
    for line in (check.check_determinism(kind, cfg), check.check_snapshot(kind, cfg),
                 check.check_no_io(kind, cfg)):
        assert line.ok, (line.name, line.detail)


@pytest.mark.slow
def test_the_coarse_config_passes_every_check_on_the_simulated_arm():
    lines = check.check_controller("table", load_config(COARSE, SHORT), steps=24)
    assert all(line.ok for line in lines), [(line.name, line.detail) for line in lines]

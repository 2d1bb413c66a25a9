"""Schedules of the learning loop: eq. (13), eq. (4) and the extra-move rule of III-C."""

import math

import numpy as np
import pytest

from softarm_cli.config import load_config
from softarm_cli.control.schedules import (error_euclid_px, error_max_px, extra_move,
                                           learning_rate, move_kind, orientation_learning_rate,
                                           tolerance_px)

CFG = load_config(None)


def test_tolerance_follows_eq13_at_the_papers_checkpoints():
    tol = CFG.tolerance
    assert tolerance_px(0, tol) == pytest.approx(151.51)
    assert tolerance_px(150, tol) == pytest.approx(1.51 + 150 * math.exp(-150**2 / 5000))
    assert 3.1 < tolerance_px(150, tol) < 3.3
    assert all(1.51 <= tolerance_px(t, tol) < 1.52 for t in (251, 300, 1000, 10**6))
    values = [tolerance_px(t, tol) for t in range(0, 400)]
    assert all(a >= b for a, b in zip(values, values[1:]))


def test_learning_rates():
    assert learning_rate(0, 9.0) == 1.0
    assert learning_rate(81, 9.0) == pytest.approx(math.exp(-1.0))
    assert learning_rate(900, 9.0) == pytest.approx(math.exp(-30 / 9))
    assert orientation_learning_rate(0) == 1.0
    assert orientation_learning_rate(100) == pytest.approx(math.exp(-1.0))
    assert orientation_learning_rate(50, 25.0) == pytest.approx(math.exp(-2.0))


def test_error_norms():
    u, v = np.array([10.0, 20.0, 30.0, 40.0]), np.array([13.0, 16.0, 30.0, 40.0])
    assert error_max_px(u, v) == 4.0
    assert error_euclid_px(u, v) == 5.0


def test_move_kind_inserts_an_extra_move_after_every_five_short_fine_moves():
    kinds = [move_kind(i, CFG.fine) for i in range(1, 14)]
    assert kinds == ["fine"] * 5 + ["extra"] + ["fine"] * 5 + ["extra", "fine"]
    with pytest.raises(ValueError):
        move_kind(0, CFG.fine)


def test_extra_move_is_along_the_last_fine_move():
    last = np.array([0.4, -0.2, 1.0])
    np.testing.assert_allclose(extra_move(last, 0.5), [0.2, -0.1, 0.5])
    assert extra_move(last, 0.0).tolist() == [0.0, 0.0, 0.0]


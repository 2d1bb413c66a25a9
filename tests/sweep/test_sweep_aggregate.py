"""The pause measures of softarm_cli/sweep/aggregate.py against hand-counted step lists:
how far the fine moves rise after the rest and how soon they come back."""

from __future__ import annotations

import pytest

from softarm_cli.record.events import StepSummary
from softarm_cli.sweep.aggregate import RECOVERY_FACTOR, RECOVERY_WINDOW, _pause_measures


def _steps(first: int, fine_moves: list[int]) -> list[StepSummary]:
    return [StepSummary(step=first + i, move=0, t_s=float(first + i), tolerance_px=1.0,
                        coarse_error_px=5.0, final_error_px=0.5, final_error_euclid_px=0.6,
                        final_error_mm=2.0, fine_moves=f, extra_moves=0, capped=False,
                        learning_rate=0.1, jacobian_updates=0, mean_dw_px=0.0, wall_s=0.1)
            for i, f in enumerate(fine_moves)]


def test_recovery_is_the_first_window_back_within_the_factor():
    assert (RECOVERY_WINDOW, RECOVERY_FACTOR) == (25, 1.5)
    train = _steps(0, [9] * 50 + [2] * 50 + [1] * 100)  # steps 50-99 before the rest: mean 2
    # after the rest: 10 steps of 6, then 2s: the window starting at step 100 + k holds
    # max(0, 10 - k) sixes, mean (2 * 25 + 4 * (10 - k)) / 25 <= 3 when k >= 4
    paused = _steps(100, [6] * 10 + [2] * 90)
    m = _pause_measures(train, paused, 100)
    assert m["pause_before_mean_fine_moves"] == pytest.approx(2.0)
    assert m["pause_after_mean_fine_moves"] == pytest.approx((6 * 10 + 2 * 40) / 50)
    assert m["pause_ratio"] == pytest.approx(1.4)
    assert m["no_pause_after_mean_fine_moves"] == pytest.approx(1.0)
    assert m["pause_late_ratio"] == pytest.approx(1.0)  # steps 125-149 are all 2s
    assert m["pause_recovery_steps"] == 4


def test_recovery_is_none_when_the_fine_moves_stay_high():
    train = _steps(0, [2] * 100)
    paused = _steps(100, [3, 4] * 30)  # mean 3.5 > 1.5 x 2 in every window
    m = _pause_measures(train, paused, 100)
    assert m["pause_recovery_steps"] is None
    # steps 125-149 start on a 4: thirteen 4s and twelve 3s, mean 3.52
    assert m["pause_late_ratio"] == pytest.approx(3.52 / 2)
    m = _pause_measures(train, _steps(100, [3] * 60), 100)  # 3 = 1.5 x 2: back at once
    assert m["pause_recovery_steps"] == 0


def test_a_short_paused_run_has_no_recovery_measures():
    m = _pause_measures(_steps(0, [2] * 20), _steps(20, [5] * 6), 20)
    assert m["pause_ratio"] == pytest.approx(2.5)
    assert m["pause_late_ratio"] is None and m["pause_recovery_steps"] is None


def test_the_figure_goes_logarithmic_only_for_variants_far_apart():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from softarm_cli.sweep.aggregate import _scale

    fig, (near, far) = plt.subplots(2)
    _scale(near, [1.6, 1.1, 0.9])  # the maps alone
    _scale(far, [25.0, 6.0, 1.1])  # broyden beside them
    assert near.get_yscale() == "linear" and far.get_yscale() == "symlog"
    plt.close(fig)

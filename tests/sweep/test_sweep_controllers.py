"""The controller table (`softarm sweep report DIR --table controllers`) and the
coarse-error figure (`--coarse-plot F.png`) of sweep/aggregate.py on hand-counted
trials: every cell is the mean ± sd over seeds that the step lists below give by hand,
the rows come in kind order with their approach, and the figure pools each variant's
coarse errors of t > 250 over its seeds. The same table and figure from a real sweep
folder: tests/sweep/test_sweep_run.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from softarm_cli import report
from softarm_cli.record.events import StepSummary
from softarm_cli.sweep.aggregate import (
    COARSE_GOAL_PX,
    MEASURES,
    _evaluate_measures,
    _pause_measures,
    _train_measures,
    aggregate,
    coarse_errors,
    draw_coarse_errors,
    draw_fine_moves,
    fine_move_panels,
    markdown_table,
    ordered_variants,
    setup_of,
)


def _steps(first: int, fine, coarse, final, tolerance=1.51) -> list[StepSummary]:
    """StepSummaries from step ``first`` on, one per entry of ``fine``; ``coarse``,
    ``final`` and ``tolerance`` (px) are one value for every step or one per step."""
    n = len(fine)
    per = [np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x in (coarse, final, tolerance)]
    return [StepSummary(step=first + i, move=0, t_s=float(first + i), tolerance_px=float(per[2][i]),
                        coarse_error_px=float(per[0][i]), final_error_px=float(per[1][i]),
                        final_error_euclid_px=float(per[1][i]), final_error_mm=2.0,
                        fine_moves=f, extra_moves=0, capped=f >= 30, learning_rate=0.1,
                        jacobian_updates=0, mean_dw_px=0.0, wall_s=0.1)
            for i, f in enumerate(fine)]


def _trial(variant, seed, kind, psi, train=None, **measures) -> dict:
    return {"variant": variant, "seed": seed, "recordings": {"train": f"{variant}-{seed}"},
            "setup": {"kind": kind, "approach_below_psi": psi},
            "measures": {**dict.fromkeys(MEASURES), **measures}}


# Two 300-step training runs of the paper's map (steps 0-299; t > 250 is 251-299, 49
# steps). Seed 1: no fine move after 250, coarse 1 px; final error 2 px to step 149, then
# 0.5: under 1 px from step 150. Seed 2: one fine move each after 250, coarse 3 px; final
# 2 px to step 99, 0.5 over 100-199, 2 px over 200-224 (the window 200-249's median is
# (0.5 + 2) / 2 = 1.25: back over), 0.5 from 225: under 1 px from step 250.
SEED1 = _steps(0, [5] * 251 + [0] * 49, 1.0, [2.0] * 150 + [0.5] * 150)
SEED2 = _steps(0, [5] * 251 + [1] * 49, 3.0, [2.0] * 100 + [0.5] * 100 + [2.0] * 25 + [0.5] * 75)


def test_the_step_the_final_error_stays_under_1px_from():
    assert report.under_from_step(report.step_table(SEED1)) == 150
    assert report.under_from_step(report.step_table(SEED2)) == 250
    # never under: None; under from the start: 0; under, then over in the last window: None
    assert report.under_from_step(report.step_table(_steps(0, [1] * 120, 3.0, 1.0))) is None
    assert report.under_from_step(report.step_table(_steps(0, [1] * 120, 3.0, 0.9))) == 0
    assert report.under_from_step(report.step_table(
        _steps(0, [1] * 120, 3.0, [0.5] * 100 + [1.5] * 20))) is None


def test_the_coarse_move_alone_and_the_coarse_errors_spread_after_250():
    head = report.headline(report.step_table(SEED1))
    assert head["after_250"]["coarse_only_fraction"] == 1.0
    assert head["final_error_under_1px_from_step"] == 150
    # coarse errors 1..49 px over steps 251-299: the 90th percentile is 1 + 0.9 * 48 px
    spread = _steps(0, [0] * 251 + [1] * 24 + [0] * 25, [0.0] * 251 + list(range(1, 50)), 0.5)
    head = report.headline(report.step_table(spread))["after_250"]
    assert head["p90_coarse_error_px"] == pytest.approx(1 + 0.9 * 48)
    assert head["coarse_only_fraction"] == pytest.approx(25 / 49)
    ev = report.evaluation_stats(_steps(0, [0, 3, 0, 0], 1.0, 0.5))
    assert ev["coarse_only_fraction"] == 0.75


@pytest.fixture(scope="module")
def result() -> dict:
    trials = [_trial("neural-map", 1, "neural-map", 0.0, **_train_measures(SEED1)),
              _trial("neural-map", 2, "neural-map", 0.0, **_train_measures(SEED2))]
    # the map with the approach, one seed of 1100 steps (1 fine move each, final 2 px:
    # never under 1 px), evaluated on 4 targets (warm-up 1: its 7 fine moves not
    # counted; then 0, 2 and 0) and paused at step 1000 (10 steps of 3, then 1s)
    c = _steps(0, [1] * 1100, 3.0, 2.0)
    ev = _steps(0, [7, 0, 2, 0], 5.0, 0.6)
    paused = _steps(1000, [3] * 10 + [1] * 90, 3.0, 2.0)
    trials.append(_trial("neural-map-approach", 1, "neural-map", 16.0,
                         **{**_train_measures(c), **_evaluate_measures(ev, 1),
                            **_pause_measures(c, paused, 1000)}))
    # broyden, two seeds: seed 1 under 1 px from step 0 and evaluated, seed 2 never
    # under 1 px and not evaluated
    b1 = _steps(0, [2] * 300, 10.0, 0.5)
    trials.append(_trial("broyden", 1, "broyden", 0.0,
                         **{**_train_measures(b1),
                            **_evaluate_measures(_steps(0, [4, 6], 8.0, 0.8), 0)}))
    trials.append(_trial("broyden", 2, "broyden", 0.0,
                         **_train_measures(_steps(0, [2] * 300, 10.0, 3.0))))
    trials.append(_trial("table", 1, "table", 0.0))  # measured nothing: no row
    return aggregate(Path("sweeps/hand"), trials, [])


def test_the_controller_table_is_the_hand_counted_means_and_sds(result):
    lines = markdown_table(result, "controllers").splitlines()
    assert lines[0] == ("| variant | approach | seeds | fine moves, t > 250 | coarse alone %, "
                        "t > 250 | coarse px, t > 250 | final px, t > 250 | final < 1 px from "
                        "step | evaluate: fine moves | evaluate: coarse px | evaluate: final "
                        "px | pause: ratio | pause: steps to within 1.5 x |")
    assert lines[1] == "|---" * 13 + "|"
    # fine moves 0 and 1 (0.5 ± 0.71), coarse alone 100 % and 0 % (50 ± 71), coarse 1
    # and 3 px (2 ± 1.41), final 0.5 both, under 1 px from 150 and 250 (200 ± 71)
    assert lines[2] == ("| neural-map | direct | 2 | 0.50 ± 0.71 | 50 ± 71 | 2.00 ± 1.41 | "
                        "0.50 ± 0.00 | 200 ± 71 | - | - | - | - | - |")
    # evaluate over 0, 2, 0 fine moves: 0.67; the pause as tests/sweep/test_sweep_table.py
    # counts it: ratio 1.4, back within 1.5 x after 4 steps
    assert lines[3] == ("| neural-map-approach | 16 psi below | 1 | 1.00 | 0 | 3.00 | 2.00 | - "
                        "| 0.67 | 5.00 | 0.60 | 1.40 | 4.0 |")
    # one of broyden's two seeds stayed under 1 px and was evaluated: said so
    assert lines[4] == ("| broyden | direct | 2 | 2.00 ± 0.00 | 0 ± 0 | 10.00 ± 0.00 | "
                        "1.75 ± 1.77 | 0 (1 of 2) | 5.00 (1 of 2) | 8.00 (1 of 2) | "
                        "0.80 (1 of 2) | - | - |")
    assert len(lines) == 5


def test_the_rows_come_by_kind_and_each_approach_row_beside_its_direct_one():
    names = {"mlp-approach": ("mlp", 16.0), "custom": ("my-kind", 0.0), "table": ("table", 0.0),
             "neural-map+-no-approach": ("neural-map+", 0.0),
             "neural-map+-no-anneal": ("neural-map+", 16.0), "neural-map+": ("neural-map+", 16.0),
             "broyden-approach": ("broyden", 16.0), "neural-map-approach": ("neural-map", 16.0),
             "mlp": ("mlp", 0.0), "broyden": ("broyden", 0.0), "neural-map": ("neural-map", 0.0),
             "broyden-region": ("broyden", 0.0),
             "broyden-region-approach": ("broyden", 16.0)}
    res = aggregate(Path("x"), [_trial(n, 1, k, p) for n, (k, p) in names.items()], [])
    assert ordered_variants(res, "controllers") == [
        "neural-map", "neural-map-approach", "neural-map+", "neural-map+-no-anneal",
        "neural-map+-no-approach", "broyden", "broyden-approach", "broyden-region",
        "broyden-region-approach", "table", "mlp", "mlp-approach", "custom"]
    mixed = aggregate(Path("x"), [_trial("v", 1, "broyden", 0.0), _trial("v", 2, "broyden", 16.0)],
                      [])
    assert mixed["variants"]["v"]["setup"] == {"kind": "broyden", "approach_below_psi": "mixed"}


def test_a_trial_s_setup_is_read_from_its_config():
    from softarm_cli.config import dump_toml, load_config

    assert setup_of(dump_toml(load_config(None, ["controller.kind=broyden"]))) == {
        "kind": "broyden", "approach_below_psi": 0.0}
    assert setup_of("not = [a config") == {"kind": None, "approach_below_psi": None}


def _reader(runs: dict):
    """``read`` for the figure: a trial's "recording" name -> its hand-made steps."""
    return lambda path: (report.step_table(runs[str(path)]), {})


def test_the_coarse_errors_are_pooled_over_seeds_after_250(result, tmp_path):
    runs = {"neural-map-1": SEED1, "neural-map-2": SEED2,
            "neural-map-approach-1": _steps(0, [1] * 300, 3.0, 2.0),
            "broyden-1": _steps(0, [2] * 300, 10.0, 0.5, tolerance=[100.0] * 251 + [1.51] * 49),
            "broyden-2": _steps(0, [2] * 300, 10.0, 3.0), "table-1": _steps(0, [0] * 300, 0.7, 0.5)}
    dist = coarse_errors(result, _reader(runs))
    assert dist["steps"] == "steps t > 250" and dist["tolerance_px"] == pytest.approx(1.51)
    assert list(dist["variants"]) == ["neural-map", "neural-map-approach", "broyden", "table"]
    nm = dist["variants"]["neural-map"]
    assert nm["seeds"] == 2 and sorted(set(nm["coarse_px"])) == [1.0, 3.0]
    assert list(nm["coarse_px"]) == [1.0] * 49 + [3.0] * 49  # seed 1's steps 251-299, then 2's
    assert list(nm["fine_moves"]) == [0] * 49 + [1] * 49
    # one short trial: every trial's last 50 steps instead
    short = dict(runs, **{"table-1": _steps(0, [0] * 60, 0.7, 0.5, tolerance=30.0)})
    dist = coarse_errors(result, _reader(short))
    assert dist["steps"] == "each run's last 50 steps"
    assert dist["variants"]["neural-map"]["coarse_px"].size == 100
    assert dist["variants"]["table"]["coarse_px"].size == 50

    from matplotlib.image import imread

    one = draw_coarse_errors(result, tmp_path / "coarse.png", _reader(runs))
    assert one.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    h4, w4 = imread(one).shape[:2]
    two = aggregate(Path("sweeps/hand"), result["trials"][:2], [])  # neural-map alone
    h1, w1 = imread(draw_coarse_errors(two, tmp_path / "one.png", _reader(runs))).shape[:2]
    # one panel, a row per variant: four rows are taller than one by three rows
    assert h4 > h1 + 3 * 40  # 0.42 in (50 px at 120 dpi) a row
    assert COARSE_GOAL_PX == 1.5


def test_a_controller_table_s_fine_moves_get_a_panel_per_kind(tmp_path):
    from matplotlib.image import imread

    # 12 variants of 3 kinds, with and without the approach
    names = {f"{k}-{i}{'-approach' if i % 2 else ''}": (k, 16.0 if i % 2 else 0.0)
             for k in ("table", "broyden", "neural-map") for i in range(4)}
    trials = [_trial(n, 1, k, p) for n, (k, p) in names.items()]
    res = aggregate(Path("sweeps/hand"), trials, [])
    panels = fine_move_panels(res)
    # the controller table's order of kinds, not the order the trials came in
    assert list(panels) == ["neural-map", "broyden", "table"]
    assert sorted(panels["broyden"]) == ["broyden-0", "broyden-1-approach", "broyden-2",
                                         "broyden-3-approach"]
    # ten variants or fewer, one kind, or a kind unknown: one panel for all
    assert list(fine_move_panels(aggregate(Path("x"), trials[:10], []))) == [""]
    assert list(fine_move_panels(aggregate(Path("x"), [
        _trial(f"nm-{i}", 1, "neural-map", 0.0) for i in range(12)], []))) == [""]
    unknown = aggregate(Path("x"), trials[:11] + [_trial("odd", 1, None, None)], [])
    assert list(fine_move_panels(unknown)) == [""]
    # drawn: three rows of panels are taller than the one panel of four variants
    runs = {f"{n}-1": _steps(0, [3] * 100 + [1] * 100, 2.0, 0.5) for n in names}
    grid = imread(draw_fine_moves(res, tmp_path / "grid.png", _reader(runs))).shape[:2]
    one = imread(draw_fine_moves(aggregate(Path("x"), trials[:4], []), tmp_path / "one.png",
                                 _reader(runs))).shape[:2]
    assert grid[0] > 1.5 * one[0]


def test_the_two_figures_may_not_be_one_file(tmp_path):
    from typer.testing import CliRunner

    from softarm_cli.cli import app

    fig = str(tmp_path / "f.png")
    res = CliRunner().invoke(app, ["sweep", "report", str(tmp_path), "--plot", fig,
                                   "--coarse-plot", fig])
    assert res.exit_code == 2
    assert res.stderr.strip() == f"error: --plot and --coarse-plot both name {fig}; give two files"
    assert not (tmp_path / "f.png").exists()

"""`softarm sweep report DIR --table learning|evaluate|pause` (sweep/aggregate.py's
markdown_table) on hand-counted trials: every cell is the mean ± sd over seeds that the
step lists below give by hand; and once through the CLI on a real sweep folder."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from softarm_cli.errors import UsageError
from softarm_cli.record.events import StepSummary
from softarm_cli.sweep.aggregate import (
    MEASURES,
    _evaluate_measures,
    _pause_measures,
    _train_measures,
    aggregate,
    markdown_table,
)


def _steps(first: int, fine, coarse: float, final: float, mm: float, lost_at=()):
    """StepSummaries from ``first`` on, one per entry of ``fine`` (fine moves); every step
    has the given coarse and final errors, 0.1 s of wall time, and the steps in
    ``lost_at`` threw one target away (out of frame) before theirs."""
    return [StepSummary(step=first + i, move=0, t_s=float(first + i), tolerance_px=1.0,
                        coarse_error_px=coarse, final_error_px=final,
                        final_error_euclid_px=final, final_error_mm=mm, fine_moves=f,
                        extra_moves=0, capped=f >= 30, learning_rate=0.1, jacobian_updates=0,
                        mean_dw_px=0.0, wall_s=0.1,
                        targets_lost_out_of_frame=int(first + i in lost_at),
                        targets_lost_hidden_or_faint=0, targets_lost_merged=0,
                        targets_lost_extra=0, coarse_lost=0, fine_lost=0,
                        abandoned_fine_moves=0)
            for i, f in enumerate(fine)]


def _trial(variant: str, seed: int, **measures) -> dict:
    return {"variant": variant, "seed": seed, "recordings": {},
            "measures": {**dict.fromkeys(MEASURES), **measures}}


@pytest.fixture(scope="module")
def result() -> dict:
    # neural-map, 300 steps: 5 fine moves up to step 250, then 1 (seed 1) or 2 (seed 2);
    # coarse 4 / 6 px, final 0.5 / 0.7 px, 2 / 3 mm; seed 2 threw away 100 targets
    # (300 steps + 100 = 400 drawn: 25 %), seed 1 none.
    a = _steps(0, [5] * 251 + [1] * 49, 4.0, 0.5, 2.0)
    b = _steps(0, [5] * 251 + [2] * 49, 6.0, 0.7, 3.0, lost_at=range(100))
    trials = [_trial("neural-map", 1, **_train_measures(a)),
              _trial("neural-map", 2, **_train_measures(b))]
    # neural-map+, one seed, 1100 steps, 1 fine move each; evaluated on 4 targets (warm
    # up 1: the first, 7 fine moves, is not counted) and paused at step 1000
    c = _steps(0, [1] * 1100, 3.0, 0.4, 1.5)
    ev = _steps(0, [7, 1, 2, 30], 5.0, 0.6, 2.5)
    paused = _steps(1000, [3] * 10 + [1] * 90, 3.0, 0.4, 1.5)
    m = {**_train_measures(c), **_evaluate_measures(ev, 1), **_pause_measures(c, paused, 1000)}
    trials.append(_trial("neural-map+", 1, **m))
    trials.append(_trial("broyden", 1))  # a trial that measured nothing: no row anywhere
    return aggregate(Path("sweeps/hand"), trials, [])


def test_the_learning_table_is_the_hand_counted_means_and_sds(result):
    lines = markdown_table(result, "learning").splitlines()
    # the longest trial has 1100 steps: "most" is over steps 485-1099
    assert lines[0] == ("| variant | seeds | fine moves, t > 250 | most, 485-1099 | coarse "
                        "error px, t > 250 | final error px | final error mm | fine moves, "
                        "last 50 | lost targets % | steps/s |")
    assert lines[1] == "|---" * 10 + "|"
    # t > 250: steps 251-299, 1 and 2 fine moves: mean 1.5, sd sqrt(0.5) = 0.71; the last
    # window (steps 250-299) holds step 250's 5: 54/50 = 1.08 and 103/50 = 2.06 (sd 0.69);
    # lost 0 % and 25 % (sd 17.68); 10 steps/s both
    assert lines[2] == ("| neural-map | 2 | 1.50 ± 0.71 | - | 5.00 ± 1.41 | 0.600 ± 0.141 | "
                        "2.50 ± 0.71 | 1.57 ± 0.69 | 12.50 ± 17.68 | 10.0 ± 0.0 |")
    # one seed: no sd; most over 485-1099 is 1
    assert lines[3] == ("| neural-map+ | 1 | 1.00 | 1.0 | 3.00 | 0.400 | 1.50 | 1.00 | 0.00 "
                        "| 10.0 |")
    assert len(lines) == 4  # broyden has no measure


def test_the_evaluate_and_pause_tables_only_list_variants_that_ran_them(result):
    ev = markdown_table(result, "evaluate").splitlines()
    assert ev[0] == ("| variant | seeds | evaluate: fine moves | evaluate: coarse px | "
                     "evaluate: final px |")
    # after the warm-up (the first target's 7 not counted): 1, 2 and 30 fine moves, mean 11
    assert ev[2:] == ["| neural-map+ | 1 | 11.00 | 5.00 | 0.600 |"]
    pause = markdown_table(result, "pause").splitlines()
    # before: steps 950-999, 1 each; after: 10 x 3 + 40 x 1 = 70/50 = 1.4; steps
    # 1025-1049: 1 (ratio 1.0); the first 25-step window from the rest within 1.5: the
    # window from step 1000 + k holds 10 - k threes, (25 + 2 (10 - k)) / 25 <= 1.5 at k = 4
    assert pause[2:] == ["| neural-map+ | 1 | 1.00 | 1.40 | 1.40 | 1.00 | 4.0 | 1.00 |"]


def test_a_table_no_trial_has_is_one_usage_error(result):
    short = aggregate(Path("sweeps/short"), result["trials"][:2], [])
    with pytest.raises(UsageError, match=r"^sweeps/short: no trial has a pause stage "
                                         r"\(session.pause_at_step\); nothing for --table pause$"):
        markdown_table(short, "pause")
    with pytest.raises(UsageError, match="--table 'fig9': allowed learning, evaluate, pause"):
        markdown_table(short, "fig9")


@pytest.mark.slow
def test_the_cli_prints_the_table_of_a_real_sweep(tmp_path, softarm_exe):
    spec = tmp_path / "tiny.toml"
    base = Path(__file__).resolve().parents[2] / "configs" / "paper-position.toml"
    spec.write_text(f'base = "{base}"\nseeds = [1]\n[session]\nsteps = 6\nevaluate_targets = 2\n'
                    '[overrides]\n"record.camera_frames" = false\n[variants.paper]\n')
    out = tmp_path / "sweep"
    run = subprocess.run([softarm_exe, "sweep", str(spec), "--out", str(out), "--workers", "1"],
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    res = subprocess.run([softarm_exe, "sweep", "report", str(out), "--table", "evaluate"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("| variant | seeds | evaluate: fine moves |")
    assert len(lines) == 3 and lines[2].startswith("| paper | 1 | ")
    bad = subprocess.run([softarm_exe, "sweep", "report", str(out), "--table", "pause"],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.strip().endswith("nothing for --table pause")

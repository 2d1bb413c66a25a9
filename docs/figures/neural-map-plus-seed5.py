"""Draws docs/figures/neural-map-plus-seed5.png: neural-map+'s first 300 steps at seeds
1-22, coarse error (px, rolling median of 25 steps) and fine moves per target (rolling
mean), with the two that fail (5 and 14) and seed 5 of the code before commit 546613f.

    # RUNS: neural-map+-seedS.mcap, S = 1..22, of today's code (at least 300 steps):
    softarm train --config configs/neural-map-plus.toml --set record.frames=none \
        --seed S --steps 300 --out RUNS/neural-map+-seedS.mcap
    # and neural-map+-seed5-before-546613f.mcap, the same command (250 steps) at 546613f^
    python docs/figures/neural-map-plus-seed5.py RUNS docs/figures/neural-map-plus-seed5.png

With two more arguments it also draws docs/figures/neural-map-plus-epsilon.png: the fine
moves of the same 22 seeds beside 22 runs at eq. (11)'s epsilon 0.1 (the paper's; the
controller table's neural-map+-no-jacobian-rate):

    # RUNS01: neural-map+-seedS.mcap, S = 1..22
    softarm train --set controller.kind=neural-map+ --set approach.below_psi=16 \
        --set record.frames=none --seed S --steps 300 --out RUNS01/neural-map+-seedS.mcap
    python docs/figures/neural-map-plus-seed5.py RUNS docs/figures/neural-map-plus-seed5.png \
        RUNS01 docs/figures/neural-map-plus-epsilon.png

Reads the recordings' step summaries only; writes one PNG (two with RUNS01).
docs/controllers.md says what they show.
"""

import sys
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from numpy.lib.stride_tricks import sliding_window_view  # noqa: E402

from softarm_cli.record.events import StepSummary  # noqa: E402
from softarm_cli.record.reader import open_recording  # noqa: E402
from softarm_cli.report import step_table  # noqa: E402

WINDOW = 25  # steps per rolling window
FAILING = (5, 14)  # over steps 250-300 more than 5 fine moves a target (the rest: under 3)
PART_STEP = 88  # where seed 5's two runs first differ (a fine move, by 0.0003 px)


def series(run: Path):
    """(steps, rolling median coarse error px, rolling mean fine moves) over the first
    300 steps, from the step summaries (the moves the controller table counts)."""
    table = step_table(open_recording(run).events(kinds=(StepSummary,)))
    first = table["step"] < 300
    t, coarse, fine = (table[k][first] for k in ("step", "coarse_error_px", "fine_moves"))
    # full windows only: a half window at the ends is noise
    med = np.median(sliding_window_view(coarse, WINDOW), axis=1)
    mean = np.mean(sliding_window_view(fine, WINDOW), axis=1)
    h = WINDOW // 2
    return t[h:len(t) - h], med, mean


def main(runs: Path, out: Path) -> None:
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.5))
    others = [s for s in range(1, 23) if s not in FAILING]
    for i, s in enumerate(others):
        t, m, n = series(runs / f"neural-map+-seed{s}.mcap")
        label = f"the other {len(others)} seeds of 1-22 (today)" if i == 0 else None
        a1.plot(t, m, color="0.7", lw=1, label=label)
        a2.plot(t, n, color="0.7", lw=1)
    for name, label, colour in [("neural-map+-seed5.mcap", "seed 5, today (fails)", "C3"),
                                ("neural-map+-seed14.mcap", "seed 14, today (fails)", "C1"),
                                ("neural-map+-seed5-before-546613f.mcap",
                                 "seed 5, before 546613f", "C0")]:
        t, m, n = series(runs / name)
        a1.plot(t, m, color=colour, lw=2, label=label)
        a2.plot(t, n, color=colour, lw=2)
    a1.set_yscale("log")
    a1.set_ylabel(f"coarse error, px (median of {WINDOW} steps)")
    a2.set_ylabel(f"fine moves per target (mean of {WINDOW} steps; cap 30)")
    for a in (a1, a2):
        a.set_xlabel("learning step")
        a.axvline(PART_STEP, color="k", ls=":", lw=1)
    a1.text(PART_STEP + 2, a1.get_ylim()[1] * 0.6, "step 88: the runs part\n(0.0003 px)",
            fontsize=8)
    a1.legend(fontsize=8, loc="lower left")
    fig.suptitle("neural-map+ (configs/neural-map-plus.toml), first 300 steps: "
                 "seeds 5 and 14 do not unfold")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def epsilon(runs03: Path, runs01: Path, out: Path) -> None:
    """Fine moves per target (rolling mean) of seeds 1-22 at epsilon 0.3 and 0.1."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True)
    for a, runs, title in ((axes[0], runs03, "epsilon 0.3 (configs/neural-map-plus.toml)"),
                           (axes[1], runs01, "epsilon 0.1 (the paper's eq. (11) rate)")):
        folded = 0
        for s in range(1, 23):
            t, _, n = series(runs / f"neural-map+-seed{s}.mcap")
            colour = dict(zip(FAILING, ("C3", "C1"))).get(s, "0.7")
            label = f"seed {s}" if s in FAILING else ("seeds 1-22" if s == 1 else None)
            a.plot(t, n, color=colour, lw=2 if s in FAILING else 1, label=label,
                   zorder=3 if s in FAILING else 2)
            folded += bool(n[-1] > 5)
        a.set_title(f"{title}: {folded} of 22 end above 5", fontsize=10)
        a.set_xlabel("learning step")
        a.axhline(5, color="k", ls=":", lw=1)
        a.legend(fontsize=8, loc="upper right")
    axes[0].set_ylabel(f"fine moves per target (mean of {WINDOW} steps; cap 30)")
    fig.suptitle("neural-map+ with the approach from below, first 300 steps, seeds 1-22")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
    if len(sys.argv) == 5:
        epsilon(Path(sys.argv[1]), Path(sys.argv[3]), Path(sys.argv[4]))

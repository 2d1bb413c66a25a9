"""The README's controller table from `softarm sweep report DIR --json` (stdin).

    softarm sweep report recordings/sweep-maps --json | python measure/sweep_table.py [--table pause]

Prints one Markdown row per variant, in the order given by --order (then the rest):
mean ± sd over seeds of the sweep report's measures, the learning and evaluation
columns (--table learning, the default) or the one-hour pause's (--table pause, the
variants that made it). Pure text work, no I/O but stdio.
"""

from __future__ import annotations

import argparse
import json
import sys

TABLES = {  # name -> (header, measure, format, scale) per column
    "learning": (
        ("fine moves, t > 250", "mean_fine_moves_after_250", "{:.2f}", 1),
        ("most, 485-1484", "max_fine_moves_485_1484", "{:.1f}", 1),
        ("coarse error px, t > 250", "median_coarse_error_px_after_250", "{:.2f}", 1),
        ("final error px", "median_final_error_px_after_250", "{:.3f}", 1),
        ("final error mm", "median_final_error_mm_after_250", "{:.2f}", 1),
        ("fine moves, last 50", "last_window_mean_fine_moves", "{:.2f}", 1),
        ("lost targets %", "lost_targets_fraction", "{:.2f}", 100),
        ("evaluate: fine moves", "eval_mean_fine_moves", "{:.2f}", 1),
        ("evaluate: coarse px", "eval_median_coarse_error_px", "{:.2f}", 1),
        ("evaluate: final px", "eval_median_final_error_px", "{:.3f}", 1),
        ("steps/s", "steps_per_s", "{:.1f}", 1),
    ),
    "pause": (
        ("fine moves 950-999", "pause_before_mean_fine_moves", "{:.2f}", 1),
        ("1000-1049 after the rest", "pause_after_mean_fine_moves", "{:.2f}", 1),
        ("ratio", "pause_ratio", "{:.2f}", 1),
        ("ratio, 1025-1049", "pause_late_ratio", "{:.2f}", 1),
        ("steps to within 1.5 x", "pause_recovery_steps", "{:.1f}", 1),
        ("1000-1049 without the rest", "no_pause_after_mean_fine_moves", "{:.2f}", 1),
    ),
}


def cell(m: dict, fmt: str, scale: float) -> str:
    if m["mean"] is None:
        return "-"
    text = fmt.format(m["mean"] * scale)
    if m["sd"] is not None and m["n"] > 1:
        text += " ± " + fmt.format(m["sd"] * scale)
    return text


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--order", nargs="*", default=["neural-map", "neural-map+"])
    ap.add_argument("--table", choices=sorted(TABLES), default="learning")
    args = ap.parse_args()
    columns = TABLES[args.table]
    data = json.load(sys.stdin)
    variants = data["variants"]
    names = [v for v in args.order if v in variants] + sorted(set(variants) - set(args.order))
    print("| variant | seeds | " + " | ".join(c[0] for c in columns) + " |")
    print("|---" * (len(columns) + 2) + "|")
    for name in names:
        v = variants[name]
        cells = [cell(v["measures"][key], fmt, scale) for _, key, fmt, scale in columns]
        if all(c == "-" for c in cells):
            continue  # e.g. a variant without the pause stage, in the pause table
        seeds = max(v["measures"][key]["n"] for _, key, _, _ in columns)
        print(f"| {name} | {seeds} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

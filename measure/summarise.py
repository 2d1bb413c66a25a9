"""The README's controller table from measure/results/*.json (one file per trial, made by
measure/run_trial.sh from `softarm report --json`): per variant, mean +- sd over its seeds.

Definitions (all read from the report JSON, the same for every trial):
- fine moves: headline.after_250.mean_fine_moves (mean fine moves per step, t > 250);
- most fine moves: headline.mature_485_1484.max_fine_moves;
- coarse error: the median of the 50-step windows' median coarse errors over steps 250-1499;
- final error: headline.after_250.median_final_error_px (and _mm);
- lost lights: lost_lights.targets_lost_fraction.total and moves_lost_fraction;
- the 250-599 view (every trial, 600-step ones too): the mean of the windows' mean fine
  moves and the median of their median coarse and final errors over steps 250-599;
- pause (trials run with `rest`): the mean fine moves of the resumed run's steps 1000-1049
  (after `--rest-s 3600`) over those of the original run's steps 950-999 (before it), and
  report --compare's ratio over steps 1000-1099 against the run without the pause.
usage: python measure/summarise.py [--json]   (prints a Markdown table)
"""

from __future__ import annotations

import json
import math
import statistics
import sys
from pathlib import Path

ORDER = ["neural-map", "neural-map+", "nm+-no-babble", "nm+-no-anneal", "nm+-no-floor",
         "nm+-no-secant", "broyden", "table"]


def window(report: dict, start: int) -> dict | None:
    return next((w for w in report["windows"] if w["start"] == start), None)


def trial_numbers(r: dict) -> dict:
    rep = r["report"]
    late = rep["headline"]["after_250"]
    coarse = [w["median_coarse_error_px"] for w in rep["windows"] if w["start"] >= 250]
    lost = rep["lost_lights"] or {}
    early = [w for w in rep["windows"] if 250 <= w["start"] < 600]
    out = {"seed": r["seed"], "steps": rep["headline"]["steps"],
           # the view every trial has, 600-step ones too: steps 250-599 (7 windows of 50)
           "fine_moves_250_599": statistics.fmean(w["mean_fine_moves"] for w in early),
           "coarse_error_250_599": statistics.median(w["median_coarse_error_px"] for w in early),
           "final_error_250_599": statistics.median(w["median_final_error_px"] for w in early),
           "fine_moves": late["mean_fine_moves"],
           "max_fine_moves": rep["headline"]["mature_485_1484"]["max_fine_moves"],
           "coarse_error_px": statistics.median(coarse),
           "final_error_px": late["median_final_error_px"],
           "final_error_mm": late["median_final_error_mm"],
           "active_neurons": rep["active_neurons"],
           "targets_lost": lost.get("targets_lost_fraction", {}).get("total"),
           "moves_lost": lost.get("moves_lost_fraction"),
           "steps_per_s": (rep["headline"]["steps"] / r["train_wall_s"]
                           if math.isfinite(r["train_wall_s"]) else None)}
    if r.get("rest"):
        rest = r["rest"]
        pre, post = window(rep, 950), window(rest, 1000)
        out["pause_before"] = pre["mean_fine_moves"]
        out["pause_after_50"] = post["mean_fine_moves"]
        out["pause_ratio_50"] = post["mean_fine_moves"] / pre["mean_fine_moves"]
        out["pause_compare_ratio_100"] = rest["comparison"]["first_steps"]["mean_fine_moves_ratio"]
    return out


def summarise(results: Path) -> dict:
    by: dict[str, list[dict]] = {}
    for f in sorted(results.glob("*.json")):
        r = json.loads(f.read_text())
        by.setdefault(r["variant"], []).append(trial_numbers(r))
    out = {}
    for v, trials in list(by.items()):
        long = [t for t in trials if t["steps"] >= 1500]
        if long and len(long) < len(trials):  # 1500-step and shorter trials: apart
            by[v] = long
            by[f"{v} (600 steps)"] = [t for t in trials if t["steps"] < 1500]
    for v, trials in by.items():
        row = {"seeds": sorted(t["seed"] for t in trials), "trials": trials}
        for k in trials[0]:
            if k == "seed":
                continue
            xs = [t[k] for t in trials if t.get(k) is not None]
            if xs:
                row[k] = {"mean": statistics.fmean(xs),
                          "sd": statistics.stdev(xs) if len(xs) > 1 else None, "n": len(xs)}
        out[v] = row
    return out


def _cell(row: dict, k: str, digits: int = 2) -> str:
    s = row.get(k)
    if s is None:
        return "-"
    if s["sd"] is None:
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} ± {s['sd']:.{digits}f}"


def table(summary: dict) -> str:
    head = ("| variant | seeds | fine moves, t > 250 | most, 485-1484 | coarse error px | "
            "final error px | final error mm | active neurons | lost targets % | steps/s |")
    lines = [head, "|" + "---|" * 10]
    for v in [v for v in ORDER if v in summary] + [v for v in summary if v not in ORDER]:
        row = summary[v]
        if row["steps"]["mean"] < 1500:  # t > 250 and 485-1484 mean other steps there
            continue
        lost = row.get("targets_lost")
        lost_s = "-" if lost is None else f"{100 * lost['mean']:.2f}"
        lines.append(f"| {v} | {len(row['seeds'])} | {_cell(row, 'fine_moves')} | "
                     f"{_cell(row, 'max_fine_moves', 1)} | {_cell(row, 'coarse_error_px')} | "
                     f"{_cell(row, 'final_error_px')} | {_cell(row, 'final_error_mm')} | "
                     f"{_cell(row, 'active_neurons', 0)} | {lost_s} | "
                     f"{_cell(row, 'steps_per_s', 1)} |")
    lines += ["", "Steps 250-599, every trial (the 600-step ones too; pilot-*: the runs that "
              "chose neural-map+'s defaults):", "",
              "| variant | seeds | steps run | fine moves, 250-599 | coarse error px, 250-599 | "
              "final error px, 250-599 |", "|" + "---|" * 6]
    for v in [v for v in ORDER if v in summary] + [v for v in summary if v not in ORDER]:
        row = summary[v]
        lines.append(f"| {v} | {len(row['seeds'])} | {int(row['steps']['mean'])} | "
                     f"{_cell(row, 'fine_moves_250_599')} | {_cell(row, 'coarse_error_250_599')} | "
                     f"{_cell(row, 'final_error_250_599')} |")
    pause = [(v, summary[v]) for v in summary if "pause_ratio_50" in summary[v]]
    if pause:
        lines += ["", "| variant | trials with the pause | fine moves 950-999 | after the pause, "
                  "1000-1049 | ratio | ratio to no pause, 1000-1099 |", "|" + "---|" * 6]
        for v, row in pause:
            lines.append(f"| {v} | {row['pause_ratio_50']['n']} | {_cell(row, 'pause_before')} | "
                         f"{_cell(row, 'pause_after_50')} | {_cell(row, 'pause_ratio_50')} | "
                         f"{_cell(row, 'pause_compare_ratio_100')} |")
    return "\n".join(lines)


if __name__ == "__main__":
    s = summarise(Path(__file__).parent / "results")
    print(json.dumps(s, indent=1) if "--json" in sys.argv else table(s))

"""``softarm bench pause``: what the paper's one-hour pause does to the fine moves.

    softarm bench pause [--steps 1000] [--after 100] [--rest-s 3600] [--set k=v ...]

Section III-C of the paper: after 1000 learning steps the arm was left motionless for
an hour, then the run continued from the network of step 1000 with the same targets;
the mean number of fine moves per target went from about 2 to about 10.

Here, exactly what the commands run (``runner.run_train``): `softarm train --steps
STEPS` on the config's arm, then twice `softarm train --resume RUN --at-step STEPS
--steps STEPS+AFTER`, once straight on (``--rest-s 0``) and once after ``rest_s`` s of
rest with the pressures of step STEPS held. A resumed run restores the network and
the session's random generator of the snapshot (so both continuations draw the same
targets) and rebuilds the arm's state by replaying the run's pressure commands (on the
simulator: the state it had, sessions/resume.py). Prints, for both continuations, the
mean and largest fine moves per target, the mean over their first 20 steps, the median
coarse and final errors, the void steps drawn again and the tube temperatures of joints
1-3 at their first observation (and at the training's last); and the ratio of the mean
fine moves, rest over no rest. The recordings go to a temporary folder, removed after.
Blocks for the training and the two continuations (about 2-3 min for 1000 + 2 x 100
steps on a 2-core machine).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from softarm_cli import runner
from softarm_cli.config import Config
from softarm_cli.record.events import GroundTruthEvent, Target
from softarm_cli.record.reader import open_recording

ARGV = ["softarm", "bench", "pause"]


def _temperatures(path: Path, last: bool) -> list[float] | None:
    """Joints 1-3's tube temperatures (deg C) at the recording's first (or last)
    observation's ground truth; None without ground truth temperatures."""
    found = None
    for e in open_recording(path).events(kinds=(GroundTruthEvent,)):
        found = e
        if not last:
            break
    if found is None or not found.tube_temperature_c:
        return None
    return [round(t, 3) for t in found.tube_temperature_c[:3]]


def _continuation(run: runner.Run) -> dict:
    s = run.outcome.summaries
    fine = [x.fine_moves for x in s]
    return {
        "first_step": run.outcome.first_step,
        "steps": len(s),
        "mean_fine_moves": float(np.mean(fine)),
        "max_fine_moves": int(max(fine)),
        "mean_fine_moves_first_20": float(np.mean(fine[:20])),
        "coarse_error_median_px": round(float(np.median([x.coarse_error_px for x in s])), 3),
        "final_error_median_px": round(float(np.median([x.final_error_px for x in s])), 3),
        "lost": run.outcome.lost,
        "tube_temperature_c_first_observation": _temperatures(run.out, last=False),
    }


def bench_pause(cfg: Config, steps: int = 1000, after: int = 100, rest_s: float = 3600.0,
                say=lambda _line: None) -> dict:
    """The training and its two continuations (see module doc); ``say`` gets a progress
    line per run. Keys: steps, after, rest_s, tube_temperature_c_end_of_training,
    no_rest and rest (each continuation's numbers), same_targets (both continuations
    drew the same target pressures, as the comparison needs: a target whose lights were
    lost in one of them only is drawn again there, and the two part), fine_move_ratio
    (rest / no rest; null when the run without rest made no fine move), wall_s."""
    quiet = lambda _line: None  # noqa: E731
    t0 = time.perf_counter()
    out: dict = {"steps": steps, "after": after, "rest_s": rest_s}
    targets: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        trained = Path(tmp) / "train.mcap"
        say(f"training {steps} steps")
        tenth = max(steps // 10, 1)

        def progress(summary) -> None:
            if (summary.step + 1) % tenth == 0:
                say(f"  step {summary.step + 1} of {steps} ({time.perf_counter() - t0:.0f} s)")

        runner.run_train(cfg, trained, None, steps, None, ARGV, say=quiet, warn=say,
                         info={"bench": "pause"}, on_step=progress)
        out["tube_temperature_c_end_of_training"] = _temperatures(trained, last=True)
        for label, rest in (("no_rest", 0.0), ("rest", rest_s)):
            say(f"continuing {after} steps from step {steps} after {rest:g} s of rest "
                f"({time.perf_counter() - t0:.0f} s so far)")
            run = runner.run_train(cfg, Path(tmp) / f"{label}.mcap", trained, steps + after,
                                   None, ARGV, say=quiet, warn=say, at_step=steps,
                                   rest_s=rest, info={"bench": "pause"})
            out[label] = _continuation(run)
            targets[label] = [e.pressures_psi for e in
                              open_recording(run.out).events(kinds=(Target,))]
    out["same_targets"] = targets["no_rest"] == targets["rest"]
    a, b = out["rest"]["mean_fine_moves"], out["no_rest"]["mean_fine_moves"]
    out["fine_move_ratio"] = round(a / b, 4) if b else None
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out

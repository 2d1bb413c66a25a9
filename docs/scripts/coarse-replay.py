"""Offline, with the real TableController: rebuild a table run's memory pair by pair from
its Move events and ask, for each target, what the coarse move a (psi) of other settings
would have sent; score a against the pressures Pf that reached the target (a reach that
ended within 0.8 px), max-norm px through the data prior A (px/psi), median over the
targets after step START. docs/controllers.md ("The coarse move that needs no fine
move") quotes it. Its reference favours the run's own settings: a reach that took no
fine move ended on its coarse move, so those settings score 0 on it. To compare
settings, docs/scripts/coarse-prequential.py scores every coarse pair one pair ahead
instead (it found table-coarse's kernel, ridge and forgetting, which this replay had
called a flat optimum).

    python docs/scripts/coarse-replay.py RUN.mcap START [KEY=VALUE[,KEY=VALUE] ...] [--bias]

One line per settings on stdout (no settings: the table's defaults). With --bias, also
whether the miss carries over from one reach to the next: the residual r = Pf - a's
correlation per joint between reaches 1, 2, 5 and 20 apart, and the median of a + b,
b an exponentially weighted mean (time constant tau = 1-100 reaches) of the residuals of
the reaches before: a correction for whatever the memory misses that consecutive reaches
share (the tubes' warming, the creep's slow mode), learnt from the controller's own
commands and sightings only.
"""

import sys

import numpy as np

from softarm_cli.config import load_config
from softarm_cli.control.table import TableController
from softarm_cli.record.events import Move, Target
from softarm_cli.record.reader import open_recording

WITHIN_PX = 0.8  # a reach whose final pressures are the score's reference


def replay(target: dict, steps: dict, settings: str):
    """Each target's step, the residual Pf - a (psi) and whether its reach is a reference."""
    sets = ["controller.kind=table"] + [f"controller.settings.{kv}"
                                        for kv in settings.split(",") if kv]
    ctrl = TableController.initial(load_config(None, sets), np.random.default_rng(0))
    t_of, res, ok = [], [], []
    for t in sorted(steps):
        ms = steps[t]
        if t in target:
            a, _ = ctrl.fit(target[t])
            t_of.append(t)
            res.append(np.array(ms[-1].pressures_psi) - a)
            ok.append(ms[-1].error_px <= WITHIN_PX)
        for m in ms:  # what the table stores, in order (history: commanded() as it ran)
            Pm = np.array(m.pressures_psi)
            ctrl.store(np.array(m.u), Pm, ctrl.commanded(Pm))
    return np.array(t_of), np.array(res), np.array(ok)


def main(run: str, start: int, variants: list[str], bias: bool) -> None:
    target, steps = {}, {}
    for e in open_recording(run).events(kinds=(Move, Target)):
        if isinstance(e, Target):
            target[e.step] = np.array(e.u)
        elif e.kind in ("coarse", "fine"):
            steps.setdefault(e.step, []).append(e)
    P = np.array([m.pressures_psi for ms in steps.values() for m in ms])
    U = np.array([m.u for ms in steps.values() for m in ms])
    A = np.linalg.lstsq(np.hstack([np.ones((len(P), 1)), P]), U, rcond=None)[0][1:].T
    recorded = np.median([ms[0].error_px for t, ms in steps.items()
                          if t > start and t in target and ms[-1].error_px <= WITHIN_PX])
    for v in variants:
        t_of, res, ok = replay(target, steps, v)
        scored = ok & (t_of > start)
        px = np.abs(res @ A.T).max(axis=1)
        print(f"{v or 'defaults':45s} n={scored.sum()} median {np.median(px[scored]):5.2f} px "
              f"mean {np.mean(px[scored]):5.2f}   (recorded coarse median {recorded:.2f})",
              flush=True)
        if not bias:
            continue
        for lag in (1, 2, 5, 20):
            c = [np.corrcoef(res[:-lag, j], res[lag:, j])[0, 1] for j in range(res.shape[1])]
            print(f"  residual correlation {lag:2d} reaches apart, per joint: "
                  + " ".join(f"{x:+.2f}" for x in c))
        for tau in (1, 3, 10, 30, 100):
            b, corrected = np.zeros(res.shape[1]), []
            for r, good in zip(res, ok):
                corrected.append(np.abs(A @ (r - b)).max())
                if good:  # only a reach whose end is a reference teaches the correction
                    b = b + (r - b) / tau
            print(f"  corrected, tau {tau:3d} reaches: median "
                  f"{np.median(np.array(corrected)[scored]):.2f} px")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--bias"]
    main(args[0], int(args[1]), args[2:] or [""], "--bias" in sys.argv[1:])

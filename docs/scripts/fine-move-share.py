"""How much of the error a controller's fine move closes: for each fine move after step
500 (a learnt controller) whose error before it was over 0.5 px, the share
(v' - v) . (u* - v) / |u* - v|^2 (u* the target, v and v' the lights before and after
it, 4 px), and the error after it over the error before (Euclidean). 1 is a move that
lands on the target, under 1 undershoots, over 1 overshoots; for a kind that scales
its Jacobian's step by a gain, share / gain is what the unscaled step would close.

    python docs/scripts/fine-move-share.py RUN.mcap [RUN.mcap ...]

One line per recording on stdout (medians, quartiles of the share). Reads the Target
and Move events only; docs/controllers.md (mlp's gain) quotes it.
"""

import sys

import numpy as np

from softarm_cli.record.events import Move, Target
from softarm_cli.record.reader import open_recording

AFTER_STEP = 500
MIN_ERROR_PX = 0.5


def shares(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(share of the error closed, error after / before) per fine move of ``path``."""
    target = before = None
    share, ratio = [], []
    for e in open_recording(path).events(kinds=(Target, Move)):
        if isinstance(e, Target):
            target, before = np.asarray(e.u, dtype=float), None
            continue
        v = np.asarray(e.u, dtype=float)
        if e.kind == "fine" and before is not None and e.step > AFTER_STEP:
            want = target - before
            if np.linalg.norm(want) > MIN_ERROR_PX:
                share.append((v - before) @ want / (want @ want))
                ratio.append(np.linalg.norm(target - v) / np.linalg.norm(want))
        before = v
    return np.asarray(share), np.asarray(ratio)


if __name__ == "__main__":
    for run in sys.argv[1:]:
        s, r = shares(run)
        q1, med, q3 = np.percentile(s, [25, 50, 75])
        print(f"{run}: {len(s)} fine moves, share of the error closed {med:.2f} "
              f"(quartiles {q1:.2f}-{q3:.2f}), error after/before {np.median(r):.2f}")

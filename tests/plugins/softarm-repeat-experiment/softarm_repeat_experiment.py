"""An example experiment for softarm, installed as a plug-in: "repeat". Every step sends
the arm to a random start posture, then to one fixed posture (the middle of the target
pressure range), and says in a Note how far (px, max-norm) the lights landed from where
they did at the first step: the hysteresis of the tubes, seen from the cameras.

Written against softarm's public protocol only: the Experiment of
softarm_cli.sessions.experiment (built from a Setup; start, step, snapshot, note) and the
Observer of softarm_cli.sessions.observe (commands and observations, recorded as events).
Run it with `softarm run repeat --steps 10`. Blocks on the arm.
"""

from __future__ import annotations

import numpy as np

from softarm_cli.sessions.experiment import Setup, Stopped
from softarm_cli.sessions.observe import Observer

JOINTS = (0, 1, 2)


class Repeat:
    section = "targets"  # it reads the target pressure range
    prefix = "repeat"
    workcell = False
    snapshots = False

    def __init__(self, setup: Setup) -> None:
        self.setup = setup
        self.observer = Observer(setup.arm, setup.cfg, setup.sink, setup.timer)
        t = setup.cfg.targets
        self.lo, self.hi = np.asarray(t.pressure_min_psi), np.asarray(t.pressure_max_psi)
        self.first = None

    def start(self) -> bool:
        return True

    def step(self, t: int):
        obs = self.observer
        obs.step = t
        rng = np.random.default_rng([self.setup.seed, t])
        obs.send_joints(JOINTS, rng.uniform(self.lo, self.hi))
        obs.settle()
        obs.send_joints(JOINTS, 0.5 * (self.lo + self.hi))
        seen = obs.look("repeat")
        if self.setup.stop():
            raise Stopped()
        if not seen.ok:
            return None
        u = np.asarray(seen.u, dtype=float)
        if self.first is None:
            self.first = u
        off = float(np.max(np.abs(u - self.first)))
        obs.note(f"step {t}: {off:.2f} px from the first arrival", "info")
        return off

    def snapshot(self, t_next: int, final: bool) -> None:
        pass

    def note(self, text: str) -> None:
        self.observer.note(text)

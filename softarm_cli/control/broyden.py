"""Uncalibrated visual servoing as its literature runs it (Hosoda and Asada 1994;
Jägersand, Fuentes and Nelson 1997), the "broyden" controller.

The controller estimates the forward image Jacobian M (4 x 3, px/psi: how the lights
move for a change of pressures) and moves by its pseudo-inverse J = M+ (3 x 4,
psi/px, the least-squares step). It knows no map; what it keeps is:

- **Exploratory initialisation.** While M is not estimated (the first targets, and
  after a reset) a reach's first fine moves are small orthogonal probes, one joint at
  a time, ``explore_psi`` psi up (down when up would leave the target pressure box).
  Probe j's observed dv / dP_j is column j of M; after the third, J = pinv(M). The
  probes go through ``Reach.correction`` / ``Reach.moved`` like any fine move, so the
  session counts them as fine moves (a target's ``fine_moves`` includes them: their
  cost is reported, not hidden). A probe whose lights moved less than
  ``network.min_dv_px`` (the tubes' play took it up) is made again. With ``explore``
  off, M starts as the pseudo-inverse of a random J (controller.random_jacobian, the
  old start) and is never re-estimated: the ablation.
- **Broyden's rule** on M after every fine and extra move that is not a probe:
  M += rate (dv - M dP) dP^T / |dP|^2, so that M dP = dv afterwards at rate 1 (skipped
  when |dv| < network.min_dv_px or anything is not finite).
- **An adaptive trust region**: a fine move changes no pressure by more than the
  radius (psi, max-norm), which starts at ``trust_psi``, grows x ``trust_grow`` (up
  to ``trust_max_psi``) after a fine move that reduced the max-norm error and shrinks
  x ``trust_shrink`` (down to ``trust_min_psi``) after one that made it grow
  (:func:`adapt_trust`). Probes and extra moves leave it alone.
- **Reset**: after ``reset_after`` fine moves in a row that made the error grow, the
  Jacobian of the posture's region is re-estimated by probes (``resets`` counts them;
  0 = never), and the radius goes back to ``trust_psi``.
- **Regions** (``regions`` R > 1): the target pressure box is cut into R cells per
  joint (R^3 cells), and each cell has its own M, learnt from the moves that start in
  it. The first cell is estimated by probes; a cell never learnt in moves with the M
  of the nearest estimated cell (cell-index distance), which it copies when it first
  learns, so it costs no probes; a cell that was reset is probed again. R = 1 is one
  global Jacobian.

Every move starts from a posture the controller itself commanded: per cell, the last
pressures sent there P_r (psi) and where the lights were seen, v_r (px). The coarse
move for a target u starts from the cell whose v_r is nearest u (max-norm), a step
J_r (u - v_r) limited to ``max_step_psi``; before any posture was seen it is the
middle of the target pressure range. Every move is kept in that range (outside it
the lights are often lost). The coarse move itself is not learnt from (see
``BroydenReach.started``), and the target's own pressures are never used.

The state (the snapshot's arrays) is M, each cell's state (never learnt, estimated,
to re-estimate), P_r and v_r (and whether the cell was seen yet), the probes of an exploration under
way, the radius, the run of error-growing moves and the counts of updates, probes
and resets. Pure numpy, no I/O, no clock; nothing blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_cli.config.fields import field_spec
from softarm_cli.config.schema import Config
from softarm_cli.control.controller import (NO_ORIENTATION_NETWORK, broyden_update, limit_step,
                                            pressure_box, random_jacobian, require_arrays,
                                            within_box)
from softarm_cli.errors import ControllerError

_KEYS = ("M", "cell_state", "seen", "p_last", "v_last", "probe_M", "probe_cell", "probe_next",
         "probe_dir", "trust_psi", "growing", "updates", "probes", "resets")
# a cell's state (cell_state)
UNVISITED, ESTIMATED, REESTIMATE = 0, 1, 2


@dataclass(frozen=True)
class BroydenSettings:
    """broyden's settings ([controller.settings])."""

    rate: float = field_spec(1.0, "step of Broyden's rule on the forward Jacobian, 1 = the "
                             "full secant update", 0.0, 1.0)
    max_step_psi: float = field_spec(40.0, "the coarse move changes no pressure by more than "
                                     "this from the posture it starts from", 0.1, 100.0)
    explore: bool = field_spec(True, "estimate the Jacobian by exploratory probes, one per "
                               "joint (false: a random initial Jacobian, never re-estimated)")
    explore_psi: float = field_spec(2.0, "size of each exploratory probe", 0.05, 20.0)
    trust_psi: float = field_spec(3.0, "initial trust radius: a fine move changes no pressure "
                                  "by more than this", 0.01, 100.0)
    trust_min_psi: float = field_spec(0.25, "the trust radius never shrinks below this",
                                      0.01, 100.0)
    trust_max_psi: float = field_spec(10.0, "the trust radius never grows beyond this",
                                      0.01, 100.0)
    trust_grow: float = field_spec(1.5, "the radius x this after a fine move that reduced the "
                                   "max-norm error", 1.0, 10.0)
    trust_shrink: float = field_spec(0.5, "the radius x this after a fine move that made the "
                                     "max-norm error grow", 0.01, 1.0)
    reset_after: int = field_spec(3, "re-estimate the Jacobian by probes after this many fine "
                                  "moves in a row made the error grow (0: never)", 0, 1000)
    regions: int = field_spec(1, "cells per joint over the target pressure range, each with "
                              "its own Jacobian (1: one global Jacobian)", 1, 10)


def adapt_trust(radius: float, before_px: float, after_px: float, grow: float,
                shrink: float, lo: float, hi: float) -> float:
    """The trust radius (psi) after a fine move that took the max-norm error from
    ``before_px`` to ``after_px``: x ``grow`` (at most ``hi``) when it fell, x
    ``shrink`` (at least ``lo``) when it grew, unchanged when equal or not finite."""
    if not (np.isfinite(before_px) and np.isfinite(after_px)):
        return radius
    if after_px < before_px:
        return min(radius * grow, hi)
    if after_px > before_px:
        return max(radius * shrink, lo)
    return radius


def region_of(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, regions: int) -> int:
    """The cell of pressures ``p`` (psi) in a grid of ``regions`` cells per joint over
    [lo, hi] (outside it: the nearest cell), numbered c1 R^2 + c2 R + c3."""
    frac = (np.asarray(p, dtype=float) - lo) / np.where(hi > lo, hi - lo, 1.0)
    c = np.clip(np.floor(frac * regions), 0, regions - 1).astype(int)
    return int((c[0] * regions + c[1]) * regions + c[2])


def _cell_index(r: int, regions: int) -> np.ndarray:
    return np.array([r // (regions * regions), (r // regions) % regions, r % regions])


def forward_update(M: np.ndarray, dP: np.ndarray, dv: np.ndarray, rate: float,
                   min_dv: float) -> bool:
    """Broyden's rule on a forward image Jacobian M (4, 3) px/psi, in place:
    M += rate (dv - M dP) dP^T / |dP|^2 (controller.broyden_update with x = dP); skipped
    when |dv| < ``min_dv`` px or dP is 0."""
    return broyden_update(M, dP, dv, rate, dv, min_dv)


def inverse(M: np.ndarray) -> np.ndarray:
    """J = pinv(M) (3, 4) psi/px of a forward Jacobian M (4, 3) px/psi: the
    least-squares fine move; 0 for M = 0 (nothing estimated moves nothing)."""
    return np.linalg.pinv(np.asarray(M, dtype=float))


class BroydenReach:
    """A reach: the moves from the posture the controller commanded last."""

    def __init__(self, ctrl: "BroydenController", u: np.ndarray) -> None:
        self.ctrl = ctrl
        self.u = np.asarray(u, dtype=float)
        self.pressures_psi = ctrl.coarse_pressures(self.u)
        self._p = self.pressures_psi.copy()  # until started() says what was sent
        self._learn = True
        # what the last correction() asked for: ("probe", joint), ("step", None), or None
        # (the fine loop's extra moves call moved() without a correction())
        self._asked: tuple[str, int | None] | None = None

    def started(self, sent_psi: np.ndarray, v: np.ndarray, learn: bool) -> None:
        # Not learnt from: the arm came to the coarse pressures from the target's posture,
        # not from P_r, so v - v_r also holds the hysteresis of that detour (tried with the
        # global Jacobian: it kept J from converging), and dP from the target's posture
        # would use the target's pressures.
        self._p = np.array(sent_psi, dtype=float)
        self._learn = bool(learn)
        self.ctrl.at(self._p, np.asarray(v, dtype=float))

    def correction(self, v: np.ndarray) -> np.ndarray:
        ctrl = self.ctrl
        probe = ctrl.probe_joint(self._p) if self._learn else None
        if probe is not None:
            self._asked = ("probe", probe)
            return ctrl.probe_move(self._p, probe)
        self._asked = ("step", None)
        J = inverse(ctrl.jacobian_at(self._p))
        step = limit_step(J @ (self.u - np.asarray(v, dtype=float)), ctrl.trust)
        return within_box(ctrl.cfg, self._p, step)

    def moved(self, dP: np.ndarray, v_before: np.ndarray, v_after: np.ndarray,
              learn: bool) -> bool:
        ctrl = self.ctrl
        dP = np.asarray(dP, dtype=float)
        v_before = np.asarray(v_before, dtype=float)
        v_after = np.asarray(v_after, dtype=float)
        p_from = self._p
        self._p = p_from + dP
        asked, self._asked = self._asked, None
        ctrl.at(self._p, v_after)
        dv = v_after - v_before
        if asked is not None and asked[0] == "probe":
            return learn and ctrl.probed(p_from, asked[1], dP, dv)
        if asked is not None:  # a Jacobian step: the trust region and the reset watch it
            before = float(np.max(np.abs(self.u - v_before)))
            after = float(np.max(np.abs(self.u - v_after)))
            ctrl.judge(before, after, p_from, learn)
        return learn and ctrl.update(p_from, dP, dv)


class BroydenController:
    """The :class:`~softarm_cli.control.controller.Controller` of kind "broyden"."""

    kind = "broyden"
    Settings = BroydenSettings
    grasp_refusal = NO_ORIENTATION_NETWORK

    def __init__(self, cfg: Config, arrays: dict[str, np.ndarray]) -> None:
        self.cfg = cfg
        s: BroydenSettings = cfg.controller.settings
        self.s = s
        self.rate = s.rate
        self.min_dv = cfg.network.min_dv_px
        self.lo, self.hi = pressure_box(cfg)
        self.R = s.regions
        self.M = np.array(arrays["M"], dtype=float)
        self.cell_state = np.array(arrays["cell_state"], dtype=np.int64)
        self.seen = np.array(arrays["seen"], dtype=np.int64)
        self.p_last = np.array(arrays["p_last"], dtype=float)
        self.v_last = np.array(arrays["v_last"], dtype=float)
        self.probe_M = np.array(arrays["probe_M"], dtype=float)
        self.probe_cell = int(np.asarray(arrays["probe_cell"]))
        self.probe_next = int(np.asarray(arrays["probe_next"]))
        self.probe_dir = np.array(arrays["probe_dir"], dtype=float)
        self.trust = float(np.asarray(arrays["trust_psi"]))
        self.growing = int(np.asarray(arrays["growing"]))
        self.updates = int(np.asarray(arrays["updates"]))
        self.probes = int(np.asarray(arrays["probes"]))
        self.resets = int(np.asarray(arrays["resets"]))

    @classmethod
    def initial(cls, cfg: Config, rng: np.random.Generator,
                seen_px: np.ndarray | None = None) -> "BroydenController":
        """Nothing estimated (M = 0: probes come first) with ``explore``; without it every
        cell's M is pinv of one random J (controller.random_jacobian, drawn from
        ``rng``). No posture seen yet; the radius at ``trust_psi``."""
        s: BroydenSettings = cfg.controller.settings
        n = s.regions ** 3
        if s.explore:
            M = np.zeros((n, 4, 3))
            state = np.full(n, UNVISITED, dtype=np.int64)
        else:
            M = np.repeat(inverse(random_jacobian(cfg, rng))[None], n, axis=0)
            state = np.full(n, ESTIMATED, dtype=np.int64)
        return cls(cfg, {"M": M, "cell_state": state, "seen": np.zeros(n, dtype=np.int64),
                         "p_last": np.zeros((n, 3)), "v_last": np.zeros((n, 4)), "probe_M": np.zeros((4, 3)),
                         "probe_cell": -1, "probe_next": 0, "probe_dir": np.zeros(3),
                         "trust_psi": s.trust_psi, "growing": 0, "updates": 0, "probes": 0, "resets": 0})

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> "BroydenController":
        if "J" in arrays and "M" not in arrays:  # the one global inverse J of before
            raise ControllerError("broyden snapshot is of the broyden before issue 21 (one "
                                  "inverse Jacobian J, no exploration): today's broyden "
                                  "cannot continue it; `softarm report` and `softarm replay` "
                                  "still read its recording")
        require_arrays(arrays, _KEYS, "broyden",
                       finite=("M", "p_last", "v_last", "probe_M", "trust_psi"))
        n = cfg.controller.settings.regions ** 3
        want = {"M": (n, 4, 3), "cell_state": (n,), "seen": (n,), "p_last": (n, 3), "v_last": (n, 4),
                "probe_M": (4, 3), "probe_dir": (3,)}
        shapes = {k: np.shape(arrays[k]) for k in want}
        if shapes != want:
            raise ControllerError(f"broyden snapshot has shapes {shapes}; expected {want} "
                                  f"(controller.settings.regions = "
                                  f"{cfg.controller.settings.regions})")
        return cls(cfg, arrays)

    # ------------------------------------------------------------------ postures
    def region(self, p: np.ndarray) -> int:
        return region_of(p, self.lo, self.hi, self.R)

    def jacobian_at(self, p: np.ndarray) -> np.ndarray:
        """The forward Jacobian M (4, 3) px/psi that moves from pressures ``p``: its cell's
        when estimated, else the nearest estimated cell's, else its cell's own (0 before
        anything was estimated)."""
        return self.M[self._source(self.region(p))]

    def _source(self, r: int) -> int:
        """The cell whose M serves cell ``r``."""
        if self.cell_state[r] == ESTIMATED:
            return r
        done = np.flatnonzero(self.cell_state == ESTIMATED)
        if done.size == 0:
            return r
        d = np.sum((np.array([_cell_index(c, self.R) for c in done])
                    - _cell_index(r, self.R)) ** 2, axis=1)
        return int(done[int(np.argmin(d))])  # ties: the lowest cell number

    def at(self, p: np.ndarray, v: np.ndarray) -> None:
        """The arm was last sent to ``p`` psi and seen at ``v`` px: its cell's start."""
        r = self.region(p)
        p, v = np.asarray(p, dtype=float), np.asarray(v, dtype=float)
        if np.all(np.isfinite(p)) and np.all(np.isfinite(v)):
            self.p_last[r], self.v_last[r], self.seen[r] = p, v, 1

    def coarse_pressures(self, u: np.ndarray) -> np.ndarray:
        """From the seen posture (P_r, v_r) whose v_r is nearest ``u`` (px, max-norm), one
        Jacobian step P_r + J (u - v_r) psi limited to max_step_psi and kept in the
        target pressure range; the middle of the range before any posture was seen."""
        u = np.asarray(u, dtype=float)
        seen = np.flatnonzero(self.seen)
        if seen.size == 0:
            return 0.5 * (self.lo + self.hi)
        d = np.max(np.abs(self.v_last[seen] - u), axis=1)
        r = int(seen[int(np.argmin(d))])
        p = self.p_last[r]
        step = inverse(self.jacobian_at(p)) @ (u - self.v_last[r])
        return p + within_box(self.cfg, p, limit_step(step, self.s.max_step_psi))

    # ------------------------------------------------------------------ exploration
    def probe_joint(self, p: np.ndarray) -> int | None:
        """The joint (0-2) the next fine move from ``p`` psi probes, None when the
        Jacobian there is estimated (or borrowed from a neighbour) and a step is due."""
        if not self.s.explore:
            return None
        r = self.region(p)
        st = self.cell_state[r]
        if st == ESTIMATED or (st == UNVISITED and np.any(self.cell_state == ESTIMATED)):
            return None
        return self.probe_next if self.probe_cell == r else 0

    def probe_move(self, p: np.ndarray, joint: int) -> np.ndarray:
        """The probe of ``joint`` from ``p`` psi: explore_psi up, or down when up would
        leave the target pressure box (then shortened to stay inside). A probe made
        again (its lights did not move) goes the way the failed one went when it fits,
        so that the tubes' play is taken up instead of met again the other way."""
        dP = np.zeros(3)
        sign = self.probe_dir[joint] if self.probe_dir[joint] != 0.0 else 1.0
        if not self.lo[joint] <= p[joint] + sign * self.s.explore_psi <= self.hi[joint]:
            sign = -sign
        dP[joint] = sign * self.s.explore_psi
        return within_box(self.cfg, p, dP)

    def probed(self, p_from: np.ndarray, joint: int, dP: np.ndarray, dv: np.ndarray) -> bool:
        """A probe of ``joint`` from ``p_from`` moved the lights by ``dv`` px for ``dP``
        psi: column ``joint`` of the cell's M; after the last joint the cell is
        estimated. False (probe again) when the lights moved less than min_dv_px."""
        self.probes += 1
        r = self.region(p_from)
        if self.probe_cell != r:  # an exploration starts (or moves to this cell)
            self.probe_cell, self.probe_next = r, 0
            self.probe_M[:] = 0.0
            self.probe_dir[:] = 0.0
        step = float(dP[joint])
        ok = (step != 0.0 and np.all(np.isfinite(dv)) and np.all(np.isfinite(dP))
              and float(np.sqrt(dv @ dv)) >= self.min_dv)
        if joint != self.probe_next:
            return False
        if not ok:
            self.probe_dir[joint] = np.sign(step)
            return False
        self.probe_M[:, joint] = dv / step
        self.probe_dir[joint] = 0.0
        self.probe_next += 1
        if self.probe_next == 3:
            self.M[r] = self.probe_M
            self.cell_state[r] = ESTIMATED
            self.probe_cell, self.probe_next = -1, 0
            self.probe_M[:] = 0.0
            self.probe_dir[:] = 0.0
            self.trust = self.s.trust_psi
            self.growing = 0
        return True

    # ------------------------------------------------------------------ learning
    def judge(self, before_px: float, after_px: float, p_from: np.ndarray,
              learn: bool) -> None:
        """After a fine move (a Jacobian step from ``p_from``) that took the max-norm
        error from ``before_px`` to ``after_px``: the trust region adapts; the
        ``reset_after``-th error-growing move in a row marks the cell's Jacobian for
        re-estimation (when learning, exploring and reset_after > 0)."""
        s = self.s
        self.trust = adapt_trust(self.trust, before_px, after_px, s.trust_grow,
                                 s.trust_shrink, s.trust_min_psi, s.trust_max_psi)
        self.growing = self.growing + 1 if after_px > before_px else 0
        if learn and s.explore and s.reset_after > 0 and self.growing >= s.reset_after:
            self.cell_state[self.region(p_from)] = REESTIMATE
            self.resets += 1
            self.growing = 0
            self.trust = s.trust_psi

    def update(self, p_from: np.ndarray, dP: np.ndarray, dv: np.ndarray) -> bool:
        """Broyden's rule on the M of ``p_from``'s cell (psi) with dP psi and dv px (a
        never-learnt cell first takes the M it borrowed); False when nothing changed."""
        r = self.region(p_from)
        if self.cell_state[r] == REESTIMATE:
            return False  # its probes are due; the old M is not worth correcting
        src = self._source(r)
        if self.cell_state[src] != ESTIMATED:
            return False  # nothing estimated yet (probes still to come)
        M = self.M[src].copy()
        if not forward_update(M, dP, dv, self.rate, self.min_dv):
            return False
        self.M[r] = M
        self.cell_state[r] = ESTIMATED
        self.updates += 1
        return True

    # ------------------------------------------------------------------ protocol
    def coarse(self, u: np.ndarray) -> BroydenReach:
        return BroydenReach(self, u)

    def finish(self, reach: BroydenReach, t: int, learn: bool) -> float:
        return 0.0  # every move was learnt from as it was made

    def learning_rate(self, t: int) -> float:
        return self.rate

    def map_state(self) -> None:
        return None

    def to_arrays(self) -> dict[str, np.ndarray]:
        i = np.int64
        return {"M": self.M.copy(), "cell_state": self.cell_state.copy(),
                "seen": self.seen.copy(),
                "p_last": self.p_last.copy(), "v_last": self.v_last.copy(),
                "probe_M": self.probe_M.copy(), "probe_cell": np.array(self.probe_cell, i),
                "probe_next": np.array(self.probe_next, i),
                "probe_dir": self.probe_dir.copy(),
                "trust_psi": np.array(self.trust, dtype=float),
                "growing": np.array(self.growing, i), "updates": np.array(self.updates, i),
                "probes": np.array(self.probes, i), "resets": np.array(self.resets, i)}

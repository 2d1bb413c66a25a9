"""Memory-based learning (Atkeson, Moore and Schaal: locally weighted regression), the
"table" controller.

Every observed pair (u, P) is stored: the lights' position u (px) after a move and
the pressures P (psi) the controller sent for it (the coarse move's and every fine
and extra move's; never a target's, which the controller did not command). For a
target u* the ``neighbours`` nearest stored u are fitted with a weighted
linear model P(u) = a + B (u - u*), Gaussian weights e^{-d^2 / 2h^2} with h the
distance of the farthest of them, and a ridge of ``ridge`` pairs' weight that
pulls the slope towards a prior Jacobian so a fit over few or collinear pairs stays
defined. The coarse move is a. A fine move changes no pressure by more than
``max_step_psi`` (the trust region broyden uses too) and none leaves the target
pressure range.

The fine-move Jacobian B (psi/px) has switchable parts, each a key of
:class:`TableSettings` (docs/controllers.md has their ablation):

- ``jacobian``: "inverse", the slope of the fit P(u) above; or "forward", the
  pseudo-inverse of the slope A (px/psi) of the fit u(P) = c + A (P - P0) over the same
  pairs. The lights u are the noisy side of a pair (the tubes' hysteresis scatters them
  by several px for one P; P is what was sent, exactly), so regressing P on u flattens
  the slope (errors in the regressor), and u lies on a 3-D surface of the 4-D image
  space, so P(u)'s slope across that surface is whatever the ridge says; A^+ maps the
  across-surface part of an error to no move at all.
- ``prior``: what the ridge pulls towards: "random", the random Jacobian of the map's
  initial magnitude drawn at the start (as before); or "data", the pseudo-inverse of
  one linear fit u(P) over the whole memory (the fit's own data, no draw).
- ``jacobian_neighbours``: the nearest pairs of B's fit (0: ``neighbours``, the
  coarse move's); a wider neighbourhood averages more scatter away, at the cost of
  curvature.
- ``refit``: when B is fitted within a reach: "none" (once, at the target, before the
  coarse move's pair is stored), "coarse" (once the coarse move's pair is stored, as
  before), "every" (again after every fine move: the reach's own pairs lie along one
  line near u*, the nearest and heaviest of the fit).
- ``secant``: within the reach, Broyden's rule corrects B after every move by what it
  did (B += secant (dP - B dv) dv^T / |dv|^2; moves of |dv| < 1 px are skipped); 0: off.
  Like neural-map+'s secant it acts also when learning is frozen (it is the reach's
  estimate, not the memory).
- ``bandwidth`` and ``terms``: the weights' width h is the distance of the neighbour at
  ``bandwidth`` of the nearest (1: the farthest, as before); ``terms = "quadratic"`` adds
  the 10 second-order terms of u - u* to the fit (ridged towards none), so the coarse
  move follows the map's curvature across the neighbourhood.
- ``forget_pairs``: the plant drifts (the tubes warm with use, 0.125 psi of effective
  pressure per degree, and cool in a rest), so a pair stored long ago says less of the
  plant today: each pair's weight in the fits is multiplied by e^{-age / forget_pairs},
  its age the number of pairs stored after it (a count, not a clock: the controller
  stays pure). 0: off.
- ``history_moves``: the tubes' creep remembers the postures before a move (two modes,
  20 s and 120 s, 5 % of a step in the end: relaxation.*), so the same pressures
  reached from below put the lights up to a few px apart after different histories
  (docs/controllers.md, "The coarse move that needs no fine move"). With ``history_moves`` > 0
  the table keeps h, an exponentially weighted mean (time constant ``history_moves``
  commands) of the pressures it commanded, stores the h before each command beside its
  pair, and fits P(u, h) = a + B (u - u*) + C (h - h*) about the target and the present
  h*: the coarse move is a, the pressures that would reach u* after this history. C's
  three columns get the ridge too, towards 0 (no history effect). 0: off (h unused).

Cost: a brute-force nearest-neighbour search over a memory capped at
``memory`` pairs (the oldest overwritten first), O(memory) per fit (the data prior is
one more O(memory) fit); a k-d tree would pay off only for memories far beyond the
~4000 pairs of a 1500-step run. Before 6 pairs are stored the coarse move is the middle
of the target pressure range and B the random prior. Pure numpy, no I/O, no clock;
nothing blocks. The snapshot is the memory (with each pair's h and the present h when
``history_moves`` > 0) and the random prior: the data prior and
B's fits are computed from the memory, and the secant lives within one reach.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_cli.config.fields import field_spec
from softarm_cli.config.schema import Config
from softarm_cli.control.controller import (NO_ORIENTATION_NETWORK, limit_step, pressure_box,
                                            random_jacobian, require_arrays, secant_update,
                                            within_box)
from softarm_cli.control.neural import SECANT_MIN_DV_PX
from softarm_cli.errors import ControllerError

MIN_PAIRS = 6  # a linear fit of 3 pressures over 4 coordinates needs 5 pairs; one spare
_KEYS = ("mem_u", "mem_P", "next_slot", "prior_jacobian")
_HISTORY_KEYS = ("mem_h", "history")  # only with history_moves > 0
JACOBIANS = ("inverse", "forward")
PRIORS = ("random", "data")
REFITS = ("none", "coarse", "every")
TERMS = ("linear", "quadratic")
_PAIRS_4 = [(i, j) for i in range(4) for j in range(i, 4)]  # the second-order terms of u


@dataclass(frozen=True)
class TableSettings:
    """table's settings ([controller.settings])."""

    memory: int = field_spec(4000, "(u, P) pairs kept; the oldest is overwritten beyond this "
                             "(brute-force search: cost O(memory) a fit)", 10, 1_000_000)
    neighbours: int = field_spec(64, "nearest pairs in each locally weighted fit", 6, 10_000)
    ridge: float = field_spec(1.0, "weight (in pairs) of the prior Jacobian in each fit, so "
                              "that a fit over few or collinear pairs stays defined", 0.0, 1e6)
    max_step_psi: float = field_spec(5.0, "a fine move changes no pressure by more than this "
                                     "(the trust region broyden uses too)", 0.1, 100.0)
    jacobian: str = field_spec("inverse", "the fine-move Jacobian: the slope of the fit P(u) "
                               "(inverse) or the pseudo-inverse of the fit u(P)'s (forward)",
                               choices=JACOBIANS)
    prior: str = field_spec("data", "what the ridge pulls the slope towards: the random "
                            "Jacobian drawn at the start, or the pseudo-inverse of one linear "
                            "fit u(P) over the whole memory (data)", choices=PRIORS)
    jacobian_neighbours: int = field_spec(0, "nearest pairs in the fine-move Jacobian's fit "
                                          "(0: neighbours; at least 6)", 0, 10_000)
    refit: str = field_spec("coarse", "when the fine-move Jacobian is fitted in a reach: at "
                            "the target only (none), once the coarse move's pair is stored "
                            "(coarse), after every move (every)", choices=REFITS)
    secant: float = field_spec(1.0, "within a reach, Broyden's rule at this rate corrects the "
                               "fine-move Jacobian after every move (0: off)", 0.0, 1.0)
    bandwidth: float = field_spec(1.0, "the Gaussian weights' width h is the distance of the "
                                  "neighbour at this fraction of the nearest (1: the farthest; "
                                  "smaller: a tighter kernel, less of the map's curvature)",
                                  0.05, 1.0)
    terms: str = field_spec("linear", "the local model of P(u): linear, or quadratic (the 10 "
                            "second-order terms of u - u* too; B is its slope at the target)",
                            choices=TERMS)
    history_moves: float = field_spec(0.0, "time constant, in commands, of the mean of the "
                                      "commanded pressures the fits also regress on (the "
                                      "creep's memory of earlier postures; 0: off)", 0.0, 1e4)
    forget_pairs: float = field_spec(0.0, "each stored pair weighs e^(-age / this) in the "
                                     "fits, its age the pairs stored after it (the plant "
                                     "drifts as the tubes warm: old pairs say less; 0: off, "
                                     "every pair weighs the same)", 0.0, 1e7)
    gain: float = field_spec(1.0, "a fine move is gain * B (u* - v) before the step limit "
                             "(1: the fit's own step; above 1 makes up for the small "
                             "direct moves the tubes' hysteresis shortens, as mlp's gain)",
                             0.1, 5.0)


class TableReach:
    """A reach through the memory: the fit around the target, refitted or corrected by
    the secant after moves (the keys ``refit`` and ``secant``)."""

    def __init__(self, ctrl: "TableController", u: np.ndarray) -> None:
        self.ctrl = ctrl
        self.u = np.asarray(u, dtype=float)
        self.pressures_psi, self.jacobian = ctrl.fit(self.u)
        self._p = self.pressures_psi.copy()  # until the coarse move says what was sent

    def started(self, sent_psi: np.ndarray, v: np.ndarray, learn: bool) -> None:
        self._p = np.asarray(sent_psi, dtype=float)
        h = self.ctrl.commanded(self._p)
        if learn:
            self.ctrl.store(v, self._p, h)
            if self.ctrl.refit != "none":
                _, self.jacobian = self.ctrl.fit(self.u)

    def correction(self, v: np.ndarray) -> np.ndarray:
        e = self.u - np.asarray(v, dtype=float)  # px, the error the move aims to close
        step = limit_step(self.ctrl.gain * (self.jacobian @ e), self.ctrl.max_step)
        return within_box(self.ctrl.cfg, self._p, step)

    def moved(self, dP: np.ndarray, v_before: np.ndarray, v_after: np.ndarray,
              learn: bool) -> bool:
        dP = np.asarray(dP, dtype=float)
        self._p = self._p + dP
        h = self.ctrl.commanded(self._p)
        stored = learn and self.ctrl.store(v_after, self._p, h)
        if stored and self.ctrl.refit == "every":
            _, self.jacobian = self.ctrl.fit(self.u)
        if self.ctrl.secant > 0.0:  # the reach's own estimate, also when frozen
            dv = np.asarray(v_after, dtype=float) - np.asarray(v_before, dtype=float)
            secant_update(self.jacobian, dP, dv, self.ctrl.secant, SECANT_MIN_DV_PX)
        return stored


class TableController:
    """The :class:`~softarm_cli.control.controller.Controller` of kind "table"."""

    kind = "table"
    Settings = TableSettings
    grasp_refusal = NO_ORIENTATION_NETWORK

    def __init__(self, cfg: Config, mem_u: np.ndarray, mem_P: np.ndarray, next_slot: int,
                 prior_jacobian: np.ndarray, mem_h: np.ndarray | None = None,
                 history: np.ndarray | None = None) -> None:
        c: TableSettings = cfg.controller.settings
        self.cfg = cfg
        self.capacity = c.memory
        self.k = c.neighbours
        self.k_jacobian = max(c.jacobian_neighbours, MIN_PAIRS) if c.jacobian_neighbours else 0
        self.ridge = c.ridge
        self.max_step = c.max_step_psi
        self.jacobian_rule = c.jacobian
        self.prior_rule = c.prior
        self.refit = c.refit
        self.secant = c.secant
        self.gain = c.gain
        self.history_moves = c.history_moves
        # the share of the way to a new command the mean moves (time constant history_moves)
        self._history_rate = 1.0 - np.exp(-1.0 / c.history_moves) if c.history_moves else 0.0
        self.bandwidth = c.bandwidth
        self.forget = c.forget_pairs
        self.quadratic = c.terms == "quadratic"
        mem_u = np.asarray(mem_u, dtype=float).reshape(-1, 4)
        mem_P = np.asarray(mem_P, dtype=float).reshape(-1, 3)
        if len(mem_u) != len(mem_P) or len(mem_u) > self.capacity:
            raise ValueError(f"memory of {len(mem_u)} positions and {len(mem_P)} pressures "
                             f"for controller.settings.memory = {self.capacity}")
        self.mem_u = np.zeros((self.capacity, 4))
        self.mem_P = np.zeros((self.capacity, 3))
        self.size = len(mem_u)
        self.mem_u[: self.size] = mem_u
        self.mem_P[: self.size] = mem_P
        # h: the mean of the commands before each stored pair's (psi); NaN until the first
        self.mem_h = np.zeros((self.capacity, 3))
        self.history = np.full(3, np.nan)
        if self.history_moves > 0.0:
            mem_h = np.asarray(mem_h if mem_h is not None else mem_P, dtype=float).reshape(-1, 3)
            if len(mem_h) != len(mem_P):
                raise ValueError(f"memory of {len(mem_P)} pressures and {len(mem_h)} histories")
            self.mem_h[: self.size] = mem_h
            if history is not None:
                self.history = np.asarray(history, dtype=float).reshape(3).copy()
        self.next_slot = int(next_slot) % self.capacity
        self.prior = np.array(prior_jacobian, dtype=float).reshape(3, 4)
        lo, hi = pressure_box(cfg)
        self._middle = 0.5 * (lo + hi)

    @classmethod
    def initial(cls, cfg: Config, rng: np.random.Generator,
                seen_px: np.ndarray | None = None) -> "TableController":
        """An empty memory and a random prior Jacobian (controller.random_jacobian; drawn
        whatever ``prior`` says, so every setting draws the same from the session's rng)."""
        return cls(cfg, np.zeros((0, 4)), np.zeros((0, 3)), 0, random_jacobian(cfg, rng))

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> "TableController":
        keys = _KEYS + (_HISTORY_KEYS if cfg.controller.settings.history_moves > 0 else ())
        require_arrays(arrays, keys, "table", finite=("mem_u", "mem_P", "prior_jacobian"))
        try:
            return cls(cfg, arrays["mem_u"], arrays["mem_P"], int(np.asarray(arrays["next_slot"])),
                       arrays["prior_jacobian"], arrays.get("mem_h"), arrays.get("history"))
        except ValueError as exc:
            raise ControllerError(f"table snapshot does not fit the configuration: {exc}") from None

    def commanded(self, P: np.ndarray) -> np.ndarray:
        """Tell the table it commanded P (psi); returns h, the mean of the commands before
        it (P itself for the first), and moves the mean on by one command."""
        P = np.asarray(P, dtype=float)
        h = P.copy() if np.any(np.isnan(self.history)) else self.history.copy()
        if self.history_moves > 0.0 and np.all(np.isfinite(P)):
            self.history = h + self._history_rate * (P - h)
        return h

    def present_history(self) -> np.ndarray | None:
        """h* (psi), the mean of the commands so far; None while off or before any."""
        if self.history_moves <= 0.0 or np.any(np.isnan(self.history)):
            return None
        return self.history.copy()

    def store(self, u: np.ndarray, P: np.ndarray, h: np.ndarray | None = None) -> bool:
        """Keep the pair (u px, P psi) and the mean h (psi) of the commands before P's,
        over the oldest when the memory is full; False (nothing stored) when a value is
        not finite."""
        u = np.asarray(u, dtype=float)
        P = np.asarray(P, dtype=float)
        h = P if h is None else np.asarray(h, dtype=float)
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(P)) and np.all(np.isfinite(h))):
            return False
        self.mem_u[self.next_slot] = u
        self.mem_P[self.next_slot] = P
        self.mem_h[self.next_slot] = h
        self.next_slot = (self.next_slot + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return True

    def data_prior(self) -> np.ndarray | None:
        """A (4, 3) px/psi: the slope of one unweighted linear fit u(P) over the whole
        memory; None when the stored pressures do not span 3 directions."""
        if self.size < MIN_PAIRS:
            return None
        mu, mp = self.mem_u[: self.size], self.mem_P[: self.size]
        dp = mp - mp.mean(axis=0)
        gram = dp.T @ dp
        s = np.linalg.svd(gram, compute_uv=False)
        if not (np.all(np.isfinite(s)) and s[-1] > 1e-9 * max(s[0], 1e-300)):
            return None
        A_t = np.linalg.solve(gram, dp.T @ (mu - mu.mean(axis=0)))  # (3, 4) = A^T
        return A_t.T.copy() if np.all(np.isfinite(A_t)) else None

    def priors(self) -> tuple[np.ndarray, np.ndarray]:
        """(the inverse fit's prior slope (3, 4) psi/px, the forward fit's (4, 3) px/psi):
        the random Jacobian and its pseudo-inverse, or (``prior`` "data") the data prior
        and its pseudo-inverse (the random one while the memory cannot give it)."""
        if self.prior_rule == "data":
            A = self.data_prior()
            if A is not None:
                return np.linalg.pinv(A), A
        return self.prior, np.linalg.pinv(self.prior)

    def _nearest(self, u: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(indices of the k stored u nearest to ``u``, nearest first, and every stored
        pair's squared distance px^2)."""
        diff = self.mem_u[: self.size] - u
        d2 = np.einsum("ij,ij->i", diff, diff)
        near = np.argpartition(d2, k - 1)[:k]
        return near[np.lexsort((near, d2[near]))], d2  # deterministic order for equal distances

    def _recency(self, near: np.ndarray) -> np.ndarray | float:
        """The pairs ``near``'s weights for their age, e^(-age / ``forget_pairs``), the
        age the pairs stored since (the ring's newest slot is next_slot - 1); 1 when off."""
        if self.forget <= 0.0:
            return 1.0
        age = (self.next_slot - 1 - near) % self.capacity
        return np.exp(-age / self.forget)

    def _inverse_fit(self, u: np.ndarray, near: np.ndarray, d2: np.ndarray,
                     prior_B: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(a, B) of the weighted fit P(u) = a + B (u - u*) over the pairs ``near``; with a
        history (``history_moves``), P(u, h) = a + B (u - u*) + C (h - h*)."""
        k = len(near)
        diff = self.mem_u[near] - u
        # px^2: the distance of the neighbour at ``bandwidth`` of the nearest (near is sorted)
        h2 = max(float(d2[near[int(round(self.bandwidth * (k - 1)))]]), 1.0)
        wt = np.exp(-0.5 * d2[near] / h2) * self._recency(near)
        cols = [np.ones((k, 1)), diff]
        # ridge: the prior slope counts as ``ridge`` pairs at distance h in every direction
        ridge = [0.0] + [self.ridge * h2] * 4
        prior = [np.zeros((1, 3)), prior_B.T]
        if self.quadratic:  # the curvature, pulled towards none by the same ridge
            cols.append(np.stack([diff[:, i] * diff[:, j] for i, j in _PAIRS_4], axis=1))
            ridge += [self.ridge * h2 * h2] * len(_PAIRS_4)
            prior.append(np.zeros((len(_PAIRS_4), 3)))
        h_now = self.present_history()
        if h_now is not None:
            dh = self.mem_h[near] - h_now
            hh2 = max(float(np.einsum("ij,ij->i", dh, dh).max()), 1.0)  # psi^2
            cols.append(dh)
            ridge += [self.ridge * hh2] * 3  # towards C = 0, as many pairs' weight
            prior.append(np.zeros((3, 3)))
        X = np.hstack(cols)  # (k, 5), + 10 second-order terms, + 3 history columns
        Y = self.mem_P[near]  # (k, 3)
        reg = np.diag(ridge)
        prior = np.vstack(prior)
        lhs = X.T @ (wt[:, None] * X) + reg
        rhs = X.T @ (wt[:, None] * Y) + reg @ prior
        try:
            beta = np.linalg.solve(lhs + 1e-9 * np.eye(len(ridge)), rhs)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(beta)):
            return None
        return beta[0].copy(), beta[1:5].T.copy()

    def _forward_jacobian(self, near: np.ndarray, d2: np.ndarray,
                          prior_A: np.ndarray) -> np.ndarray | None:
        """B = A^+ (3, 4) psi/px, A (4, 3) px/psi the slope of the weighted fit
        u(P) = c + A (P - P0) over the pairs ``near`` (P0 the nearest pair's; the
        intercept is free, so P0 changes nothing but the conditioning)."""
        k = len(near)
        h2 = max(float(d2[near].max()), 1.0)
        wt = np.exp(-0.5 * d2[near] / h2) * self._recency(near)
        dp = self.mem_P[near] - self.mem_P[near[0]]
        X = np.hstack([np.ones((k, 1)), dp])  # (k, 4)
        Y = self.mem_u[near]  # (k, 4)
        # ridge: the prior slope counts as ``ridge`` pairs at the farthest neighbour's
        # pressure distance in every direction
        hp2 = max(float(np.einsum("ij,ij->i", dp, dp).max()), 1.0)  # psi^2
        reg = self.ridge * hp2 * np.diag([0.0, 1.0, 1.0, 1.0])
        prior = np.vstack([np.zeros((1, 4)), prior_A.T])  # (4, 4)
        lhs = X.T @ (wt[:, None] * X) + reg
        rhs = X.T @ (wt[:, None] * Y) + reg @ prior
        try:
            beta = np.linalg.solve(lhs + 1e-9 * np.eye(4), rhs)
            B = np.linalg.pinv(beta[1:].T)
        except np.linalg.LinAlgError:
            return None
        return B if np.all(np.isfinite(B)) else None

    def fit(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a (3,) psi, B (3, 4) psi/px): the coarse move and the fine-move Jacobian of the
        locally weighted fits at ``u`` px (the keys ``jacobian``, ``prior``,
        ``jacobian_neighbours``)."""
        if self.size < MIN_PAIRS:
            return self._middle.copy(), self.prior.copy()
        u = np.asarray(u, dtype=float)
        k = min(self.k, self.size)
        kj = min(self.k_jacobian or self.k, self.size)
        near, d2 = self._nearest(u, max(k, kj))
        prior_B, prior_A = self.priors()
        fitted = self._inverse_fit(u, near[:k], d2, prior_B)
        if fitted is None:
            return self.mem_P[near[0]].copy(), prior_B.copy()
        a, B = fitted
        if self.jacobian_rule == "forward":
            B = self._forward_jacobian(near[:kj], d2, prior_A)
        elif kj != k:
            wide = self._inverse_fit(u, near[:kj], d2, prior_B)
            B = None if wide is None else wide[1]
        return a, (prior_B.copy() if B is None else B)

    def coarse(self, u: np.ndarray) -> TableReach:
        return TableReach(self, u)

    def finish(self, reach: TableReach, t: int, learn: bool) -> float:
        return 0.0  # every pair was stored as it was observed

    def learning_rate(self, t: int) -> float:
        return 1.0

    def map_state(self) -> None:
        return None

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {"mem_u": self.mem_u[: self.size].copy(),
                  "mem_P": self.mem_P[: self.size].copy(),
                  "next_slot": np.array(self.next_slot, dtype=np.int64),
                  "prior_jacobian": self.prior.copy()}
        if self.history_moves > 0.0:
            arrays["mem_h"] = self.mem_h[: self.size].copy()
            arrays["history"] = self.history.copy()
        return arrays

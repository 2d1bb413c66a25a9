"""Memory-based learning (Atkeson, Moore and Schaal: locally weighted regression), the
"table" controller.

Every observed pair (u, P) is stored: the lights' position u (px) after a move and
the pressures P (psi) the controller sent for it (the coarse move's and every fine
and extra move's; never a target's, which the controller did not command). For a
target u* the ``neighbours`` nearest stored u are fitted with a weighted
linear model P(u) = a + B (u - u*), Gaussian weights e^{-d^2 / 2h^2} with h the
distance of the farthest of them, and a ridge of ``ridge`` pairs' weight that
pulls B towards a prior Jacobian (a random one of the map's initial magnitude) so a
fit over few or collinear pairs stays defined. The coarse move is a, the fine-move
Jacobian is B (psi/px) of the fit made once the coarse move's pair is stored (refits
after every fine move were tried: the reach's own pairs lie along one line and made
B worse); a fine move changes no pressure by more than ``max_step_psi``
(the trust region broyden uses too) and none leaves the target pressure range.

Cost: a brute-force nearest-neighbour search over a memory capped at
``memory`` pairs (the keys of :class:`TableSettings`) (the oldest overwritten first), O(memory) per fit; a k-d tree
would pay off only for memories far beyond the ~4000 pairs of a 1500-step run.
Before 6 pairs are stored the coarse move is the middle of the target pressure range.
Pure numpy, no I/O, no clock; nothing blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_cli.config.fields import field_spec
from softarm_cli.config.schema import Config
from softarm_cli.control.controller import (NO_ORIENTATION_NETWORK, limit_step, pressure_box,
                                            random_jacobian, require_arrays, within_box)
from softarm_cli.errors import ControllerError

MIN_PAIRS = 6  # a linear fit of 3 pressures over 4 coordinates needs 5 pairs; one spare
_KEYS = ("mem_u", "mem_P", "next_slot", "prior_jacobian")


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


class TableReach:
    """A reach through the memory: the fit around the target, refitted after moves."""

    def __init__(self, ctrl: "TableController", u: np.ndarray) -> None:
        self.ctrl = ctrl
        self.u = np.asarray(u, dtype=float)
        self.pressures_psi, self.jacobian = ctrl.fit(self.u)
        self._p = self.pressures_psi.copy()  # until the coarse move says what was sent

    def started(self, sent_psi: np.ndarray, v: np.ndarray, learn: bool) -> None:
        self._p = np.asarray(sent_psi, dtype=float)
        if learn:
            self.ctrl.store(v, self._p)
            _, self.jacobian = self.ctrl.fit(self.u)

    def correction(self, v: np.ndarray) -> np.ndarray:
        step = limit_step(self.jacobian @ (self.u - np.asarray(v, dtype=float)),
                          self.ctrl.max_step)
        return within_box(self.ctrl.cfg, self._p, step)

    def moved(self, dP: np.ndarray, v_before: np.ndarray, v_after: np.ndarray,
              learn: bool) -> bool:
        self._p = self._p + np.asarray(dP, dtype=float)
        return learn and self.ctrl.store(v_after, self._p)


class TableController:
    """The :class:`~softarm_cli.control.controller.Controller` of kind "table"."""

    kind = "table"
    Settings = TableSettings
    grasp_refusal = NO_ORIENTATION_NETWORK

    def __init__(self, cfg: Config, mem_u: np.ndarray, mem_P: np.ndarray, next_slot: int,
                 prior_jacobian: np.ndarray) -> None:
        c: TableSettings = cfg.controller.settings
        self.cfg = cfg
        self.capacity = c.memory
        self.k = c.neighbours
        self.ridge = c.ridge
        self.max_step = c.max_step_psi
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
        self.next_slot = int(next_slot) % self.capacity
        self.prior = np.array(prior_jacobian, dtype=float).reshape(3, 4)
        lo, hi = pressure_box(cfg)
        self._middle = 0.5 * (lo + hi)

    @classmethod
    def initial(cls, cfg: Config, rng: np.random.Generator,
                seen_px: np.ndarray | None = None) -> "TableController":
        """An empty memory and a random prior Jacobian (controller.random_jacobian)."""
        return cls(cfg, np.zeros((0, 4)), np.zeros((0, 3)), 0, random_jacobian(cfg, rng))

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> "TableController":
        require_arrays(arrays, _KEYS, "table", finite=("mem_u", "mem_P", "prior_jacobian"))
        try:
            return cls(cfg, arrays["mem_u"], arrays["mem_P"], int(np.asarray(arrays["next_slot"])),
                       arrays["prior_jacobian"])
        except ValueError as exc:
            raise ControllerError(f"table snapshot does not fit the configuration: {exc}") from None

    def store(self, u: np.ndarray, P: np.ndarray) -> bool:
        """Keep the pair (u px, P psi), over the oldest when the memory is full; False
        (nothing stored) when either is not finite."""
        u = np.asarray(u, dtype=float)
        P = np.asarray(P, dtype=float)
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(P))):
            return False
        self.mem_u[self.next_slot] = u
        self.mem_P[self.next_slot] = P
        self.next_slot = (self.next_slot + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        return True

    def fit(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a (3,) psi, B (3, 4) psi/px): the locally weighted linear fit at ``u`` px."""
        if self.size < MIN_PAIRS:
            return self._middle.copy(), self.prior.copy()
        mu, mp = self.mem_u[: self.size], self.mem_P[: self.size]
        diff = mu - u
        d2 = np.einsum("ij,ij->i", diff, diff)
        k = min(self.k, self.size)
        near = np.argpartition(d2, k - 1)[:k]
        near = near[np.lexsort((near, d2[near]))]  # deterministic order for equal distances
        h2 = max(float(d2[near].max()), 1.0)  # px^2: the farthest neighbour's distance
        wt = np.exp(-0.5 * d2[near] / h2)
        X = np.hstack([np.ones((k, 1)), diff[near]])  # (k, 5)
        Y = mp[near]  # (k, 3)
        # ridge: the prior slope counts as ``ridge`` pairs at distance h in every direction
        reg = self.ridge * h2 * np.diag([0.0, 1.0, 1.0, 1.0, 1.0])
        prior = np.vstack([np.zeros((1, 3)), self.prior.T])  # (5, 3)
        lhs = X.T @ (wt[:, None] * X) + reg
        rhs = X.T @ (wt[:, None] * Y) + reg @ prior
        try:
            beta = np.linalg.solve(lhs + 1e-9 * np.eye(5), rhs)
        except np.linalg.LinAlgError:
            return mp[near[0]].copy(), self.prior.copy()
        if not np.all(np.isfinite(beta)):
            return mp[near[0]].copy(), self.prior.copy()
        return beta[0].copy(), beta[1:].T.copy()

    def coarse(self, u: np.ndarray) -> TableReach:
        return TableReach(self, u)

    def finish(self, reach: TableReach, t: int, learn: bool) -> float:
        return 0.0  # every pair was stored as it was observed

    def learning_rate(self, t: int) -> float:
        return 1.0

    def map_state(self) -> None:
        return None

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"mem_u": self.mem_u[: self.size].copy(), "mem_P": self.mem_P[: self.size].copy(),
                "next_slot": np.array(self.next_slot, dtype=np.int64),
                "prior_jacobian": self.prior.copy()}

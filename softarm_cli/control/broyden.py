"""Uncalibrated visual servoing: one global image Jacobian learnt by Broyden's rule
(Hosoda and Asada 1994; Jägersand, Fuentes and Nelson 1997), the "broyden" controller.

The controller holds one inverse image Jacobian J (3 x 4, psi/px) for the whole
workspace and the last posture it commanded: pressures P_last (psi) and where the
lights were seen there, v_last (px). It has no map, so a target starts from that
posture: the coarse move is one Jacobian step P_last + J (u - v_last), and the fine
moves are J (u - v); every step is limited to ``max_step_psi`` per joint (its :class:`BroydenSettings`)
(a trust region, as such servoing loops use: the early Jacobian is poor) and kept in
the target pressure range (outside it the lights are often lost). After every fine
and extra move Broyden's rule J += rate (dP - J dv) dv^T / |dv|^2 makes J map the
observed dv onto the dP that produced it. The coarse move is not learnt from (see
``BroydenReach.started``), and the target's own pressures are never used.

The state is J, P_last and v_last (NaN until a posture was seen) and a count of
updates. Pure numpy, no I/O, no clock; nothing blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_cli.config.fields import field_spec
from softarm_cli.config.schema import Config
from softarm_cli.control.controller import (NO_ORIENTATION_NETWORK, limit_step, pressure_box,
                                            random_jacobian, require_arrays, secant_update,
                                            within_box)
from softarm_cli.errors import ControllerError

_KEYS = ("J", "p_last", "v_last", "updates")


@dataclass(frozen=True)
class BroydenSettings:
    """broyden's settings ([controller.settings])."""

    rate: float = field_spec(1.0, "step of Broyden's rule, 1 = the full secant update", 0.0, 1.0)
    max_step_psi: float = field_spec(5.0, "a coarse or fine move changes no pressure by more "
                                     "than this (a trust region: a poor early Jacobian would "
                                     "otherwise throw the lights out of view)", 0.1, 100.0)


class BroydenReach:
    """A reach with the global Jacobian: remembers the posture it moved from."""

    def __init__(self, ctrl: "BroydenController", u: np.ndarray) -> None:
        self.ctrl = ctrl
        self.u = np.asarray(u, dtype=float)
        self.pressures_psi = ctrl.coarse_pressures(self.u)
        self._p = ctrl.p_last.copy()
        self._v = ctrl.v_last.copy()

    def started(self, sent_psi: np.ndarray, v: np.ndarray, learn: bool) -> None:
        # Not learnt from: the arm came to the coarse pressures from the target's posture,
        # not from P_last, so v - v_last also holds the hysteresis of that detour (tried:
        # it kept J from converging), and dP from the target's posture would use the
        # target's pressures.
        sent = np.asarray(sent_psi, dtype=float)
        v = np.asarray(v, dtype=float)
        self._p, self._v = sent, v
        self.ctrl.at(sent, v)

    def correction(self, v: np.ndarray) -> np.ndarray:
        step = limit_step(self.ctrl.J @ (self.u - np.asarray(v, dtype=float)), self.ctrl.max_step)
        return within_box(self.ctrl.cfg, self._p, step)

    def moved(self, dP: np.ndarray, v_before: np.ndarray, v_after: np.ndarray,
              learn: bool) -> bool:
        dP = np.asarray(dP, dtype=float)
        v_after = np.asarray(v_after, dtype=float)
        self._p = self._p + dP
        self._v = v_after
        self.ctrl.at(self._p, v_after)
        return learn and self.ctrl.update(dP, v_after - np.asarray(v_before, dtype=float))


class BroydenController:
    """The :class:`~softarm_cli.control.controller.Controller` of kind "broyden"."""

    kind = "broyden"
    Settings = BroydenSettings
    grasp_refusal = NO_ORIENTATION_NETWORK

    def __init__(self, cfg: Config, J: np.ndarray, p_last: np.ndarray, v_last: np.ndarray,
                 updates: int = 0) -> None:
        self.cfg = cfg
        self.J = np.array(J, dtype=float).reshape(3, 4)
        self.p_last = np.array(p_last, dtype=float).reshape(3)
        self.v_last = np.array(v_last, dtype=float).reshape(4)
        self.updates = int(updates)
        settings: BroydenSettings = cfg.controller.settings
        self.rate = settings.rate
        self.max_step = settings.max_step_psi
        self.min_dv = cfg.network.min_dv_px

    @classmethod
    def initial(cls, cfg: Config, rng: np.random.Generator,
                seen_px: np.ndarray | None = None) -> "BroydenController":
        """J random of the neural map's initial magnitude (controller.random_jacobian),
        P_last the middle of the target pressure range, v_last not yet seen."""
        lo, hi = pressure_box(cfg)
        return cls(cfg, random_jacobian(cfg, rng), 0.5 * (lo + hi), np.full(4, np.nan))

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> "BroydenController":
        require_arrays(arrays, _KEYS, "broyden", finite=("J", "p_last"))
        shapes = {k: np.shape(arrays[k]) for k in ("J", "p_last", "v_last")}
        if shapes != {"J": (3, 4), "p_last": (3,), "v_last": (4,)}:
            raise ControllerError(f"broyden snapshot has shapes {shapes}; expected J (3, 4), "
                                  "p_last (3,), v_last (4,)")
        return cls(cfg, arrays["J"], arrays["p_last"], arrays["v_last"],
                   int(np.asarray(arrays["updates"])))

    def coarse_pressures(self, u: np.ndarray) -> np.ndarray:
        """P_last + J (u - v_last) psi, the step limited to max_step_psi;
        P_last before any posture was seen."""
        if not np.all(np.isfinite(self.v_last)):
            return self.p_last.copy()
        step = self.J @ (np.asarray(u, dtype=float) - self.v_last)
        return self.p_last + within_box(self.cfg, self.p_last, limit_step(step, self.max_step))

    def update(self, dP: np.ndarray, dv: np.ndarray) -> bool:
        """Broyden's rule with dP psi and dv px; False (nothing changed) when |dv| is
        under network.min_dv_px or not finite."""
        ok = secant_update(self.J, dP, dv, self.rate, self.min_dv)
        self.updates += int(ok)
        return ok

    def at(self, p: np.ndarray, v: np.ndarray) -> None:
        """The arm was last sent to ``p`` psi and seen at ``v`` px: the next start."""
        self.p_last = np.array(p, dtype=float)
        self.v_last = np.array(v, dtype=float)

    def coarse(self, u: np.ndarray) -> BroydenReach:
        return BroydenReach(self, u)

    def finish(self, reach: BroydenReach, t: int, learn: bool) -> float:
        return 0.0  # every move was learnt from as it was made

    def learning_rate(self, t: int) -> float:
        return self.rate

    def map_state(self) -> None:
        return None

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"J": self.J.copy(), "p_last": self.p_last.copy(),
                "v_last": self.v_last.copy(), "updates": np.array(self.updates, dtype=np.int64)}

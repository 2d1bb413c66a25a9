"""The neural-map controllers: the paper's map (kind "neural-map") and neural-map+.

"neural-map" is the NeuralMap of control/network.py driven exactly as section III
says: coarse move eq. (6), fine moves eq. (8), eq. (11) after every fine move, eq.
(10) and (3) and the topology after the reach.

"neural-map+" aims at the two shortfalls the paper reports (about 2 fine moves with
"rather widely spaced" neurons; fine moves up from 2 to 10 after an hour's pause,
when learning had stopped). Four components, each a [controller] key:

- ``plus_init_targets``: a babbling start, w at that many observed target positions,
  so that all neurons sit on the workspace and take part (the paper's random start
  leaves about half of them off it);
- ``plus_anneal_steps``, ``plus_sigma_end``: an annealed neighbourhood (the neural
  gas's own schedule, Martinetz and Schulten): the rank scales of learning and of
  averaging shrink from the paper's 5 to ``plus_sigma_end``, so that each neuron ends
  up with a local model of its own part of the workspace rather than a blend;
- ``plus_rate_floor``: the time factor of eq. (4) never falls below the floor, so
  the map keeps learning, and tracks a plant that drifts, after the schedule ends;
- ``plus_secant``: second-order fine moves: within a reach the averaged Jacobian of
  eq. (8) is corrected by Broyden's rule after every move (the secant through what
  the move did), so a second fine move uses what the first one showed;
- ``plus_jacobian_rate``: eq. (11)'s epsilon for the Jacobians (the paper's 0.1 is
  slow: about 20 fine moves near a neuron before its Jacobian has taken in most of
  what they showed; 0.3, in 600-step pilots, cut the first fine move's residual
  from about 22 % of the coarse error to 16 %);
- ``plus_approach_psi``, ``plus_approach_s``: every move reaches its pressures from
  below (the unidirectional approach of machine tools with backlash). The tubes'
  hysteresis makes the posture at a pressure depend on the way there: over the
  paper-scale target range the same pressures, reached from 5 random postures,
  put the lights 8.2 px (max-norm, mean over 12 targets) from where they arrive on
  average, against 0.4 px when each joint comes up from 16 psi below
  (``softarm characterize repeatability``): the play elements of the
  Prandtl-Ishlinskii operator, 2 x 8 psi wide at most, then all sit on their rising
  edge. So the map learns one branch of the hysteresis instead of a blur of both,
  and a fine move changes the posture by what its Jacobian learnt.

Pure numpy, no I/O, no clock; nothing blocks.
"""

from __future__ import annotations

import numpy as np

from softarm_cli.config import Config
from softarm_cli.control.controller import pressure_box, secant_update, visual_box
from softarm_cli.control.network import NeuralMap, Ranking, learning_rate

#: neural-map+'s snapshot key: the step its annealed scales were set for
PLUS_STEP_KEY = "plus_annealed_to"
#: the secant of a fine move shorter than this (px) is mostly camera noise: not used
SECANT_MIN_DV_PX = 1.0


class PlusMap(NeuralMap):
    """A NeuralMap whose eq. (4) time factor never falls below ``rate_floor`` and whose
    rank scales shrink over ``anneal_steps`` steps to ``sigma_end`` (:meth:`anneal`)."""

    rate_floor = 0.0
    anneal_steps = 0
    anneal_from = 0
    sigma_end = 1.0
    annealed_to = 0  # the step the scales are set for

    def time_factor(self, t: int) -> float:
        """max(e^{-sqrt(t)/gamma}, rate_floor)."""
        return max(learning_rate(t, self.cfg.gamma), self.rate_floor)

    def anneal(self, t: int) -> None:
        """Set the scales of step ``t``: sigma (sigma_end / sigma)^x with x = (t - anneal_from)
        / anneal_steps clipped to 0..1,
        alpha_scale shrunk by the same factor (the neural gas's annealed neighbourhood,
        Martinetz and Schulten; the paper keeps both at 5)."""
        self.annealed_to = int(t)
        if self.anneal_steps <= 0:
            return
        done = min(max(t - self.anneal_from, 0) / self.anneal_steps, 1.0)
        f = (self.sigma_end / self.cfg.sigma) ** done
        self.set_scales(self.cfg.sigma * f, self.cfg.alpha_scale * f)


def build_map(cfg: Config, rng: np.random.Generator, seen_px: np.ndarray | None = None,
              cls: type[NeuralMap] = NeuralMap) -> NeuralMap:
    """A fresh map, P uniform over the target pressure range (psi).

    Without ``seen_px``, w is uniform over the central half of each camera image; with
    target positions already observed ((K, 4) px), w starts at randomly chosen ones
    plus ``network.init_spread_px`` of noise, and the Jacobians' scale follows their
    spread. Only visual positions are used: the map still never sees a pressure."""
    p_lo, p_hi = pressure_box(cfg)
    if seen_px is None:
        vis_lo, vis_hi = visual_box(cfg)
        return cls.initial(cfg.network, rng, vis_lo, vis_hi, p_lo, p_hi)
    seen = np.asarray(seen_px, dtype=float).reshape(-1, 4)
    vis_lo, vis_hi = seen.min(axis=0), seen.max(axis=0)
    vis_hi = np.maximum(vis_hi, vis_lo + 1.0)  # a degenerate sample still gives a box
    net = cls.initial(cfg.network, rng, vis_lo, vis_hi, p_lo, p_hi)
    pick = rng.integers(len(seen), size=len(net.w))
    net.w[:] = seen[pick] + rng.normal(0.0, cfg.network.init_spread_px, size=net.w.shape)
    return net


class MapReach:
    """A reach through the map: the target's ranking, the coarse move's outcome and,
    with the secant component, the reach's own Jacobian (M, D) psi/px."""

    def __init__(self, ctrl: "MapController", u: np.ndarray, ranking: Ranking) -> None:
        self.ctrl = ctrl
        self.u = u
        self.ranking = ranking
        self.pressures_psi = ctrl.net.coarse(u, ranking)
        self.jacobian = ctrl.net.mean_jacobian(ranking).copy() if ctrl.secant else None
        self.sent_coarse: np.ndarray | None = None
        self.v_coarse: np.ndarray | None = None

    def started(self, sent_psi: np.ndarray, v: np.ndarray, learn: bool) -> None:
        # eq. (10) waits for the end of the reach (the paper's order); nothing learns
        # from the move off the target's posture
        self.sent_coarse = np.asarray(sent_psi, dtype=float)
        self.v_coarse = np.asarray(v, dtype=float)

    def correction(self, v: np.ndarray) -> np.ndarray:
        if self.jacobian is None:
            return self.ctrl.net.fine(self.u, v, self.ranking)
        return self.jacobian @ (self.u - np.asarray(v, dtype=float))

    def moved(self, dP: np.ndarray, v_before: np.ndarray, v_after: np.ndarray,
              learn: bool) -> bool:
        dv = np.asarray(v_after, dtype=float) - np.asarray(v_before, dtype=float)
        if self.jacobian is not None:  # the reach's own estimate, also when frozen
            secant_update(self.jacobian, dP, dv, 1.0, SECANT_MIN_DV_PX)
        return learn and self.ctrl.net.learn_jacobian(self.ranking, dP, dv)


class MapController:
    """The :class:`~softarm_cli.control.controller.Controller` of the two map kinds."""

    def __init__(self, cfg: Config, net: NeuralMap) -> None:
        self.kind = cfg.controller.kind
        self.net = net
        plus = self.kind == "neural-map+"
        self.secant = plus and cfg.controller.plus_secant
        self.approach_psi = cfg.controller.plus_approach_psi if plus else 0.0
        self.approach_s = cfg.controller.plus_approach_s if plus else 0.0
        if isinstance(net, PlusMap):
            c = cfg.controller
            net.rate_floor = c.plus_rate_floor
            net.anneal_steps, net.sigma_end = c.plus_anneal_steps, c.plus_sigma_end
            net.anneal_from = c.plus_anneal_from
            if c.plus_jacobian_rate > 0.0:
                net.jacobian_rate = c.plus_jacobian_rate

    @classmethod
    def initial(cls, cfg: Config, rng: np.random.Generator,
                seen_px: np.ndarray | None = None) -> "MapController":
        return cls(cfg, build_map(cfg, rng, seen_px, _map_class(cfg)))

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> "MapController":
        ctrl = cls(cfg, _map_class(cfg).from_arrays(cfg.network, arrays))
        if isinstance(ctrl.net, PlusMap):
            ctrl.net.anneal(int(np.asarray(arrays.get(PLUS_STEP_KEY, 0))))
        return ctrl

    def coarse(self, u: np.ndarray) -> MapReach:
        return MapReach(self, u, self.net.ranking(u))

    def finish(self, reach: MapReach, t: int, learn: bool) -> float:
        if not learn:
            return 0.0
        # the pressures actually sent (clipped, quantised) produced v_coarse
        stats = self.net.learn_position(reach.u, reach.v_coarse, reach.sent_coarse,
                                        reach.ranking, t)
        self.net.update_topology(reach.ranking)
        if isinstance(self.net, PlusMap):
            self.net.anneal(t + 1)
        return stats.mean_dw_px

    def learning_rate(self, t: int) -> float:
        return self.net.time_factor(t)

    def map_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.net.w.astype(np.float32).copy(), self.net.edges()

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = self.net.to_arrays()
        if isinstance(self.net, PlusMap):
            arrays[PLUS_STEP_KEY] = np.array(self.net.annealed_to, dtype=np.int64)
        return arrays


def _map_class(cfg: Config) -> type[NeuralMap]:
    return PlusMap if cfg.controller.kind == "neural-map+" else NeuralMap

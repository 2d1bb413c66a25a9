"""The neural-map controllers: the paper's map (kind "neural-map") and neural-map+.

"neural-map" is the NeuralMap of control/network.py driven exactly as section III
says: coarse move eq. (6), fine moves eq. (8), eq. (11) after every fine move, eq.
(10) and (3) and the topology after the reach.

"neural-map+" aims at the two shortfalls the paper reports (about 2 fine moves with
"rather widely spaced" neurons; fine moves up from 2 to 10 after an hour's pause,
when learning had stopped). Its components are the keys of its own settings
(:class:`PlusSettings`, the table ``[controller.settings]``), each switched off by its
off value; the babbling start (``network.init_targets``) and eq. (11)'s epsilon
(``network.epsilon``) are the map's own keys, which both kinds read:

- ``anneal_steps``, ``anneal_from``, ``sigma_end``: an annealed neighbourhood (the
  neural gas's own schedule, Martinetz and Schulten): the rank scales of learning and
  of averaging shrink from the paper's 5 to ``sigma_end``, so that each neuron ends
  up with a local model of its own part of the workspace rather than a blend;
- ``rate_floor``: the time factor of eq. (4) never falls below the floor, so the map
  keeps learning, and tracks a plant that drifts, after the schedule ends;
- ``secant``: second-order fine moves: within a reach the averaged Jacobian of eq. (8)
  is corrected by Broyden's rule after every move (the secant through what the move
  did), so a second fine move uses what the first one showed;
- ``learn_from``: the posture eq. (10) learns P from when the reach ends: the coarse
  move's (the paper's) or the last move's ("final"), which is within tolerance of the
  target, so the Jacobian term of eq. (10), A (u - v), which carries the Jacobian's
  error, is small. Off by default: in a 400-step pilot (seed 1) it lowered the median
  coarse error over t > 250 from 6.60 to 5.34 px but not the fine moves (1.63 ->
  1.72; docs/controllers.md);
- the approach from below, first measured here, is no longer neural-map+'s: it is
  the move's, ``[approach]`` of the config (config/schema.py, ``ApproachConfig``),
  for every kind; neural-map+ is measured with ``approach.below_psi = 16``
  (configs/neural-map-plus.toml). Why it helps: docs/controllers.md. (With eq. 11's
  epsilon at 0.3 instead of the paper's 0.1, in 600-step pilots, the first fine
  move's residual fell from about 22 % of the coarse error to 16 %:
  ``network.epsilon = 0.3``.)

Pure numpy, no I/O, no clock; nothing blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_cli.config.fields import field_spec
from softarm_cli.config.schema import Config
from softarm_cli.control.controller import pressure_box, secant_update, visual_box
from softarm_cli.control.network import NeuralMap, Ranking, learning_rate

#: neural-map+'s snapshot key: the step its annealed scales were set for
PLUS_STEP_KEY = "plus_annealed_to"
#: the secant of a fine move shorter than this (px) is mostly camera noise: not used
SECANT_MIN_DV_PX = 1.0


@dataclass(frozen=True)
class MapSettings:
    """The paper's map has no settings of its own: they are [network]'s."""


@dataclass(frozen=True)
class PlusSettings:
    """neural-map+'s components ([controller.settings]); each off at its off value."""

    rate_floor: float = field_spec(0.05, "the time factor of eq. (4) never falls below this, so "
                                   "the map keeps tracking the plant (0: the paper's, which "
                                   "decays towards 0)", 0.0, 1.0)
    anneal_steps: int = field_spec(500, "over this many steps the rank scales of learning "
                                   "(network.sigma) and averaging (network.alpha_scale) shrink "
                                   "geometrically to sigma_end (0: the paper's fixed scales)",
                                   0, 10_000_000)
    anneal_from: int = field_spec(300, "the step the annealing starts at (the paper's scales "
                                  "until then, while the map unfolds)", 0, 10_000_000)
    sigma_end: float = field_spec(2.0, "the learning neighbourhood's rank scale after the "
                                  "annealing (the averaging's shrinks by the same factor)",
                                  0.01, 1000.0)
    secant: bool = field_spec(False, "within a reach, Broyden's rule corrects the reach's "
                              "Jacobian after every fine move (false: eq. 8 alone)")
    learn_from: str = field_spec("coarse", "the posture eq. (10) learns P from at the end of "
                                 "a reach: coarse (the paper's: the coarse move's pressures "
                                 "and lights) or final (the last move's, within tolerance of "
                                 "the target, so eq. 10's Jacobian term A (u - v) is small)",
                                 choices=("coarse", "final"))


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
    """A fresh position map, P uniform over the target pressure range (psi): the one
    factory of a position map (the map kinds' ``initial``, which
    ``controllers.new_controller`` calls, the grasp session's position network and
    `softarm bench network` all come here; ``cls`` is the kind's map class).

    Without ``seen_px``, w is uniform over the central half of each camera image; with
    target positions already observed ((K, 4) px), w starts at randomly chosen ones
    plus ``network.init_spread_px`` of noise, and the Jacobians' scale follows their
    spread. Only visual positions are used: the map still never sees a pressure."""
    p_lo, p_hi = pressure_box(cfg)
    if seen_px is None:
        vis_lo, vis_hi = visual_box(cfg)
        return cls.uniform(cfg.network, rng, vis_lo, vis_hi, p_lo, p_hi)
    seen = np.asarray(seen_px, dtype=float).reshape(-1, 4)
    vis_lo, vis_hi = seen.min(axis=0), seen.max(axis=0)
    vis_hi = np.maximum(vis_hi, vis_lo + 1.0)  # a degenerate sample still gives a box
    net = cls.uniform(cfg.network, rng, vis_lo, vis_hi, p_lo, p_hi)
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
        # the last posture of the reach: pressures commanded (psi), lights seen (px)
        self.sent_last: np.ndarray | None = None
        self.v_last: np.ndarray | None = None

    def started(self, sent_psi: np.ndarray, v: np.ndarray, learn: bool) -> None:
        # eq. (10) waits for the end of the reach (the paper's order); nothing learns
        # from the move off the target's posture
        self.sent_coarse = np.asarray(sent_psi, dtype=float)
        self.v_coarse = np.asarray(v, dtype=float)
        self.sent_last, self.v_last = self.sent_coarse, self.v_coarse

    def correction(self, v: np.ndarray) -> np.ndarray:
        if self.jacobian is None:
            return self.ctrl.net.fine(self.u, v, self.ranking)
        return self.jacobian @ (self.u - np.asarray(v, dtype=float))

    def moved(self, dP: np.ndarray, v_before: np.ndarray, v_after: np.ndarray,
              learn: bool) -> bool:
        dv = np.asarray(v_after, dtype=float) - np.asarray(v_before, dtype=float)
        if self.sent_last is not None:
            self.sent_last = self.sent_last + np.asarray(dP, dtype=float)
            self.v_last = np.asarray(v_after, dtype=float)
        if self.jacobian is not None:  # the reach's own estimate, also when frozen
            secant_update(self.jacobian, dP, dv, 1.0, SECANT_MIN_DV_PX)
        return learn and self.ctrl.net.learn_jacobian(self.ranking, dP, dv)


class MapController:
    """The :class:`~softarm_cli.control.controller.Controller` of the paper's map, kind
    "neural-map" (and, as :class:`PlusMapController`, of neural-map+)."""

    kind = "neural-map"
    Settings = MapSettings
    map_class: type[NeuralMap] = NeuralMap
    grasp_refusal = ""  # `softarm grasp train` learns with the paper's maps

    def __init__(self, cfg: Config, net: NeuralMap) -> None:
        self.net = net
        self.secant = False
        self.learn_final = False  # eq. (10) from the coarse move's posture, the paper's

    @classmethod
    def initial(cls, cfg: Config, rng: np.random.Generator,
                seen_px: np.ndarray | None = None) -> "MapController":
        return cls(cfg, build_map(cfg, rng, seen_px, cls.map_class))

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> "MapController":
        return cls(cfg, cls.map_class.from_arrays(cfg.network, arrays))

    @classmethod
    def babble_targets(cls, cfg: Config) -> int:
        """Target positions observed before learning for w to start at
        (``network.init_targets``; 0: the paper's random start)."""
        return cfg.network.init_targets

    def coarse(self, u: np.ndarray) -> MapReach:
        return MapReach(self, u, self.net.ranking(u))

    def finish(self, reach: MapReach, t: int, learn: bool) -> float:
        if not learn:
            return 0.0
        # the pressures actually sent (clipped, quantised) produced v_coarse; with
        # learn_from = "final", the last move's pressures produced v_last
        v, sent = ((reach.v_last, reach.sent_last) if self.learn_final
                   else (reach.v_coarse, reach.sent_coarse))
        stats = self.net.learn_position(reach.u, v, sent, reach.ranking, t)
        self.net.update_topology(reach.ranking)
        self.learnt(t)
        return stats.mean_dw_px

    def learnt(self, t: int) -> None:
        """After the position learning of step ``t`` (neural-map+ anneals here)."""

    def learning_rate(self, t: int) -> float:
        return self.net.time_factor(t)

    def map_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.net.w.astype(np.float32).copy(), self.net.edges()

    def to_arrays(self) -> dict[str, np.ndarray]:
        return self.net.to_arrays()


class PlusMapController(MapController):
    """neural-map+: the paper's map with :class:`PlusSettings`' components."""

    kind = "neural-map+"
    Settings = PlusSettings
    map_class = PlusMap
    grasp_refusal = ("its secant moves and annealing are written for "
                     "position control; `softarm grasp train` learns with the paper's maps "
                     "(controller.kind = \"neural-map\")")

    def __init__(self, cfg: Config, net: NeuralMap) -> None:
        super().__init__(cfg, net)
        c: PlusSettings = cfg.controller.settings
        self.secant = c.secant
        self.learn_final = c.learn_from == "final"
        net.rate_floor = c.rate_floor
        net.anneal_steps, net.sigma_end = c.anneal_steps, c.sigma_end
        net.anneal_from = c.anneal_from

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> "PlusMapController":
        ctrl = super().from_arrays(cfg, arrays)
        ctrl.net.anneal(int(np.asarray(arrays.get(PLUS_STEP_KEY, 0))))
        return ctrl

    def learnt(self, t: int) -> None:
        self.net.anneal(t + 1)

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = self.net.to_arrays()
        arrays[PLUS_STEP_KEY] = np.array(self.net.annealed_to, dtype=np.int64)
        return arrays

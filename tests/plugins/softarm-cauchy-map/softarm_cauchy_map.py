"""An example controller kind for softarm, installed as a plug-in: "cauchy-map", the
paper's neural map (section III-B) whose learning neighbourhood is Cauchy,
1 / (1 + (r / (width * sigma))^2), instead of e^{-r/sigma}: far ranks keep a share of
every update, so the whole map unfolds from the first steps.

Written against softarm's public protocol only: the Controller and Reach of
softarm_cli.control.controller (coarse, correction, started, moved, finish), the
NeuralMap of softarm_cli.control.network (its neighbourhood() is the seam) and the map
factory softarm_cli.control.neural.build_map. Its setting ``width`` is the table
[controller.settings]. Registered by the entry point in pyproject.toml. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_cli.config import field_spec
from softarm_cli.control.network import NeuralMap
from softarm_cli.control.neural import build_map


@dataclass(frozen=True)
class Settings:
    width: float = field_spec(1.0, "the Cauchy neighbourhood's scale, in units of "
                              "network.sigma", 0.01, 100.0)


class CauchyNet(NeuralMap):
    width = 1.0

    def neighbourhood(self, ranks, sigma):
        return 1.0 / (1.0 + (np.asarray(ranks, dtype=float) / (self.width * sigma)) ** 2)


def _net(cls_width: float) -> type[NeuralMap]:
    return type("CauchyNet", (CauchyNet,), {"width": cls_width})


class CauchyReach:
    def __init__(self, net: NeuralMap, u: np.ndarray) -> None:
        self.net, self.u = net, np.asarray(u, dtype=float)
        self.ranking = net.ranking(self.u)
        self.pressures_psi = net.coarse(self.u, self.ranking)
        self.sent = self.v = None

    def started(self, sent_psi, v, learn) -> None:
        self.sent, self.v = np.asarray(sent_psi, dtype=float), np.asarray(v, dtype=float)

    def correction(self, v) -> np.ndarray:
        return self.net.fine(self.u, np.asarray(v, dtype=float), self.ranking)

    def moved(self, dP, v_before, v_after, learn) -> bool:
        dv = np.asarray(v_after, dtype=float) - np.asarray(v_before, dtype=float)
        return learn and self.net.learn_jacobian(self.ranking, np.asarray(dP, dtype=float), dv)


class CauchyMapController:
    Settings = Settings
    grasp_refusal = "an example kind: position control only"
    kind = "cauchy-map"

    def __init__(self, net: NeuralMap) -> None:
        self.net = net

    @classmethod
    def initial(cls, cfg, rng, seen_px=None) -> "CauchyMapController":
        return cls(build_map(cfg, rng, seen_px, _net(cfg.controller.settings.width)))

    @classmethod
    def from_arrays(cls, cfg, arrays) -> "CauchyMapController":
        return cls(_net(cfg.controller.settings.width).from_arrays(cfg.network, arrays))

    @classmethod
    def babble_targets(cls, cfg) -> int:
        return cfg.network.init_targets

    def coarse(self, u) -> CauchyReach:
        return CauchyReach(self.net, u)

    def finish(self, reach: CauchyReach, t: int, learn: bool) -> float:
        if not learn:
            return 0.0
        stats = self.net.learn_position(reach.u, reach.v, reach.sent, reach.ranking, t)
        self.net.update_topology(reach.ranking)
        return stats.mean_dw_px

    def learning_rate(self, t: int) -> float:
        return self.net.time_factor(t)

    def map_state(self):
        return self.net.w.astype(np.float32).copy(), self.net.edges()

    def to_arrays(self) -> dict:
        return self.net.to_arrays()

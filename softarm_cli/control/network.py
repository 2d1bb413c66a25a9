"""The neural map of section III-B: neural gas with a local linear map per neuron.

Each of the N neurons k holds a visual position w_k (px), the pressures P_k that
bring the gripper there (psi, joints 1-3) and a Jacobian A_k (psi/px) that corrects
the pressures for a target u near w_k, P(u) = P_k + A_k (u - w_k) (eq. 5). Neurons
are ranked by their Euclidean distance to the target u (rank r = 0 for the closest).

- coarse move, eq. (6): P_bar = sum_{r<=S} alpha(r) (P_k(r) + A_k(r) (u - w_k(r)))
- fine move, eq. (8):   dP    = sum_{r<=S} alpha(r) A_k(r) (u - v)
  with alpha(r) = e^{-r/alpha_scale} normalised to sum to 1 (the paper leaves the
  normalisation implicit; without it the pressures would scale with S).
- learning, with h = e^{-r/sigma} e^{-sqrt(t)/gamma} (eq. 4) for the ranks whose
  e^{-r/sigma} is at least ``weight_cutoff``:
  P_k += h (P_bar - (P_k + A_k (u - w_k)) + A_k (u - v_coarse))   (eq. 10)
  w_k += h (u - w_k)                                                (eq. 3)
  and after every fine move, with dv = v_j - v_i:
  A_k += epsilon e^{-r/sigma} (dP - A_k dv) dv^T / |dv|^2          (eq. 11)
- topology: competitive Hebbian learning (Martinetz and Schulten) connects the two
  neurons closest to each input; the winner's other edges age and are dropped when
  older than ``edge_max_age``. The edges only serve views and reports: the averaging
  above is by rank.

Only the K closest neurons matter (K = max(S + 1, ranks with weight >= cutoff)), so
a ranking is a partial sort, O(N). Pure numpy: no I/O, no clock; nothing blocks. A
non-finite input never reaches the arrays: the learning calls skip instead.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from softarm_cli.config.schema import NetworkConfig
# tolerance_px and learning_rate are re-exported: sessions import them from here too
from softarm_cli.control.schedules import (  # noqa: F401
    ORIENTATION_RATE_TIME_SCALE, learning_rate, orientation_learning_rate, tolerance_px)
from softarm_cli.errors import ControllerError

_COUNTERS = ("position_updates", "jacobian_updates", "jacobian_skips", "topology_updates")


@dataclass(frozen=True)
class Ranking:
    """The K neurons closest to an input ``u``, closest first.

    ``indices[r]`` is the neuron of rank r; ``distances_px[r]`` its Euclidean distance
    |u - w_k| in px. Valid for the network state it was computed from.
    """

    u: np.ndarray  # (D,) the input that was ranked, px
    indices: np.ndarray  # (K,) int64, neuron labels in rank order
    distances_px: np.ndarray  # (K,) float, |u - w_k(r)|, px

    @property
    def winner(self) -> int:
        """The closest neuron (rank 0)."""
        return int(self.indices[0])


@dataclass(frozen=True)
class PositionStats:
    """What one call of :meth:`NeuralMap.learn_position` did."""

    mean_dw_px: float  # mean |delta w_k| over the updated neurons, px
    neurons_updated: int  # 0 when the update was skipped (non-finite input or result)
    learning_rate: float  # the time factor of eq. (4) at this step


def _vector(x: np.ndarray, n: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} values, got shape {a.shape}")
    return a


def _finite_vector(x: np.ndarray, n: int, name: str) -> np.ndarray:
    a = _vector(x, n, name)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected {n} finite values, got {a.tolist()}")
    return a


class NeuralMap:
    """N neurons with positions ``w`` (N, D) px, pressures ``P`` (N, M) psi and Jacobians
    ``A`` (N, M, D) psi/px; D = 4 image coordinates, M = 3 joints for position control.

    Made fresh by :meth:`uniform` (the draw in given boxes, from a seed) or rebuilt by
    :meth:`from_arrays` (a snapshot). Neither picks the boxes: a position map is made
    by control.neural.build_map alone (the orientation network by
    sessions.grasp.build_orientation_map). The arrays are public for views; change
    them only through the learning calls.
    """

    def __init__(self, cfg: NetworkConfig, w: np.ndarray, P: np.ndarray, A: np.ndarray,
                 edges: np.ndarray | None = None, edge_ages: np.ndarray | None = None,
                 counters: dict[str, int] | None = None) -> None:
        w = np.array(w, dtype=float)
        P = np.array(P, dtype=float)
        A = np.array(A, dtype=float)
        if w.ndim != 2 or P.ndim != 2 or A.ndim != 3:
            raise ValueError(f"w, P, A must be (N, D), (N, M), (N, M, D); got "
                             f"{w.shape}, {P.shape}, {A.shape}")
        n, d = w.shape
        m = P.shape[1]
        if P.shape[0] != n or A.shape != (n, m, d):
            raise ValueError(f"w, P, A must be (N, D), (N, M), (N, M, D); got "
                             f"{w.shape}, {P.shape}, {A.shape}")
        if n != cfg.neurons:
            raise ValueError(f"network has {n} neurons but network.neurons = {cfg.neurons}")
        if n < 2:
            raise ValueError(f"a neural map needs at least 2 neurons, got {n}")
        self.cfg = cfg
        self.w, self.P, self.A = w, P, A
        self.n_neurons, self.dim_in, self.dim_out = n, d, m

        self.set_scales(cfg.sigma, cfg.alpha_scale)

        self._adj: list[dict[int, int]] = [dict() for _ in range(n)]
        if edges is not None:
            ages = np.zeros(len(edges), dtype=np.int64) if edge_ages is None else edge_ages
            for (a, b), age in zip(np.asarray(edges, dtype=np.int64), np.asarray(ages)):
                a, b, age = int(a), int(b), int(age)
                if not (0 <= a < n and 0 <= b < n) or a == b:
                    raise ValueError(f"edge ({a}, {b}) does not join two of the {n} neurons")
                self._adj[a][b] = age
                self._adj[b][a] = age
        self.counters = {k: 0 for k in _COUNTERS}
        for k, v in (counters or {}).items():
            if k not in self.counters:
                raise ValueError(f"unknown counter {k!r}; known: {', '.join(_COUNTERS)}")
            self.counters[k] = int(v)

    def set_scales(self, sigma: float, alpha_scale: float) -> None:
        """The rank scales of the learning neighbourhood e^{-r/sigma} (eq. 4) and of the
        averaging alpha(r) = e^{-r/alpha_scale} (eq. 6, 8); the config's at start."""
        n, cfg = self.n_neurons, self.cfg
        weights = np.asarray(self.neighbourhood(np.arange(n), sigma), dtype=float)
        n_weight = int(np.count_nonzero(weights >= cfg.weight_cutoff))
        #: ranks whose neighbourhood weight e^{-r/sigma} counts (learning updates them)
        self.n_update = max(n_weight, 1)
        #: ranks averaged in the coarse and fine moves: r = 0..S
        self.n_average = min(cfg.average_ranks + 1, n)
        #: ranks a :meth:`ranking` returns
        self.n_ranks = min(n, max(self.n_average, self.n_update))
        self._neigh = weights[: self.n_update].copy()
        alpha = np.exp(-np.arange(self.n_average) / alpha_scale)
        self._alpha = alpha / alpha.sum()

    def neighbourhood(self, ranks: np.ndarray, sigma: float) -> np.ndarray:
        """The learning neighbourhood's weight of each rank (eq. 4): e^{-r/sigma}, 1 at
        rank 0 and falling; a map with another neighbourhood function overrides this
        (ranks whose weight is under ``weight_cutoff`` are not updated). Pure."""
        return np.exp(-np.asarray(ranks, dtype=float) / sigma)

    # ---------------------------------------------------------------- construction

    @classmethod
    def uniform(cls, cfg: NetworkConfig, rng: np.random.Generator,
                visual_low: np.ndarray, visual_high: np.ndarray,
                pressure_low: np.ndarray, pressure_high: np.ndarray) -> "NeuralMap":
        """A fresh network in the boxes given: w uniform in the visual box (px), P uniform
        in the pressure box (psi), A random of the right order of magnitude. (The boxes of
        a position map are control.neural.build_map's choice; call that.)

        Entry (i, j) of each A_k is jacobian_init_scale * span(P_i) / span(u_j) times a
        factor uniform in [0.5, 1.5] with a random sign: all-zero Jacobians would give
        zero fine moves and never learn. Deterministic for a given ``rng`` state.
        """
        vlo = np.asarray(visual_low, dtype=float).ravel()
        vhi = np.asarray(visual_high, dtype=float).ravel()
        plo = np.asarray(pressure_low, dtype=float).ravel()
        phi = np.asarray(pressure_high, dtype=float).ravel()
        if vlo.shape != vhi.shape or plo.shape != phi.shape or vlo.size == 0 or plo.size == 0:
            raise ValueError("visual_low/high and pressure_low/high must be pairs of equal length")
        if not np.all(np.isfinite(np.r_[vlo, vhi, plo, phi])):
            raise ValueError("visual and pressure boxes must be finite")
        if np.any(vhi <= vlo):
            raise ValueError(f"visual_high {vhi.tolist()} must exceed visual_low {vlo.tolist()} "
                             "in every coordinate")
        if np.any(phi < plo):
            raise ValueError(f"pressure_high {phi.tolist()} must not be below pressure_low "
                             f"{plo.tolist()}")
        n, d, m = cfg.neurons, vlo.size, plo.size
        w = rng.uniform(vlo, vhi, size=(n, d))
        P = rng.uniform(plo, phi, size=(n, m))
        ratio = (phi - plo)[:, None] / (vhi - vlo)[None, :]
        magnitude = rng.uniform(0.5, 1.5, size=(n, m, d))
        sign = np.where(rng.random(size=(n, m, d)) < 0.5, -1.0, 1.0)
        A = cfg.jacobian_init_scale * ratio[None] * magnitude * sign
        return cls(cfg, w, P, A)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The complete state as named arrays (copies), for an .npz snapshot.

        Keys: w (N, D), P (N, M), A (N, M, D) float64; edges (E, 2) and edge_ages (E,)
        int64; and one 0-d int64 array per counter (position_updates, jacobian_updates,
        jacobian_skips, topology_updates). :meth:`from_arrays` restores it exactly.
        """
        edges, ages = self._edge_table()
        out = {"w": self.w.copy(), "P": self.P.copy(), "A": self.A.copy(),
               "edges": edges, "edge_ages": ages}
        for k, v in self.counters.items():
            out[k] = np.array(v, dtype=np.int64)
        return out

    @classmethod
    def from_arrays(cls, cfg: NetworkConfig, arrays: dict[str, np.ndarray]) -> "NeuralMap":
        """The network saved by :meth:`to_arrays`; raises ControllerError when the arrays
        are missing, malformed or do not fit ``cfg`` (another number of neurons)."""
        missing = [k for k in ("w", "P", "A", "edges", "edge_ages") if k not in arrays]
        if missing:
            raise ControllerError(f"network snapshot lacks {', '.join(missing)}; "
                                  "expected w, P, A, edges, edge_ages")
        w = np.asarray(arrays["w"])
        if w.ndim != 2 or w.shape[0] != cfg.neurons:
            raise ControllerError(f"network snapshot has w of shape {w.shape}; "
                                  f"expected ({cfg.neurons}, D) for network.neurons = "
                                  f"{cfg.neurons}")
        edges = np.asarray(arrays["edges"]).reshape(-1, 2)
        ages = np.asarray(arrays["edge_ages"]).reshape(-1)
        if len(edges) != len(ages):
            raise ControllerError(f"network snapshot has {len(edges)} edges but {len(ages)} ages")
        for name in ("w", "P", "A"):
            if not np.all(np.isfinite(np.asarray(arrays[name], dtype=float))):
                raise ControllerError(f"network snapshot: {name} holds non-finite values")
        counters = {k: int(np.asarray(arrays[k])) for k in _COUNTERS if k in arrays}
        try:
            return cls(cfg, w, arrays["P"], arrays["A"], edges, ages, counters)
        except ValueError as exc:
            raise ControllerError(f"network snapshot does not fit the configuration: "
                                  f"{exc}") from None

    # ---------------------------------------------------------------- the moves

    def ranking(self, u: np.ndarray) -> Ranking:
        """The ``n_ranks`` neurons closest to ``u`` (px, D finite values), closest first.

        A partial sort (np.argpartition), then a sort of only those K; equal distances
        are ordered by neuron label so the result is deterministic.
        """
        u = _finite_vector(u, self.dim_in, "u")
        diff = self.w - u
        d2 = np.einsum("ij,ij->i", diff, diff)
        k = self.n_ranks
        cand = np.argpartition(d2, k - 1)[:k] if k < self.n_neurons else np.arange(k)
        order = np.lexsort((cand, d2[cand]))
        idx = cand[order].astype(np.int64)
        return Ranking(u=u.copy(), indices=idx, distances_px=np.sqrt(d2[idx]))

    def coarse(self, u: np.ndarray, ranking: Ranking) -> np.ndarray:
        """Eq. (6): pressures P_bar (M,) psi for target ``u`` (px), averaged over ranks 0..S."""
        u = self._check_ranking(u, ranking)
        idx = ranking.indices[: self.n_average]
        pred = self.P[idx] + np.einsum("kmd,kd->km", self.A[idx], u - self.w[idx])
        return self._alpha @ pred

    def fine(self, u: np.ndarray, v: np.ndarray, ranking: Ranking) -> np.ndarray:
        """Eq. (8): pressure change dP (M,) psi that should move the gripper from the
        observed ``v`` to the target ``u`` (px); ``ranking`` is the target's."""
        u = self._check_ranking(u, ranking)
        v = _finite_vector(v, self.dim_in, "v")
        return self.mean_jacobian(ranking) @ (u - v)

    def mean_jacobian(self, ranking: Ranking) -> np.ndarray:
        """sum_{r<=S} alpha(r) A_k(r): the averaged Jacobian (M, D) psi/px of eq. (8)."""
        idx = ranking.indices[: self.n_average]
        return np.einsum("k,kmd->md", self._alpha, self.A[idx])

    # ---------------------------------------------------------------- learning

    def time_factor(self, t: int) -> float:
        """e^{-sqrt(t)/gamma}, the time part of eq. (4)."""
        return learning_rate(t, self.cfg.gamma)

    def learn_position(self, u: np.ndarray, v_coarse: np.ndarray, P_bar: np.ndarray,
                       ranking: Ranking, t: int) -> PositionStats:
        """Eq. (10) then eq. (3) for the ranks with e^{-r/sigma} >= weight_cutoff.

        ``u`` target (px), ``v_coarse`` position observed after the coarse move (px),
        ``P_bar`` the coarse pressures actually commanded (psi, after any clipping),
        ``ranking`` the target's ranking, ``t`` the learning step. Eq. (10) uses each
        w_k before its eq. (3) update. Skipped (neurons_updated = 0) when an input or
        the result is not finite.
        """
        u = self._check_ranking(u, ranking)
        lr = self.time_factor(t)
        v = np.asarray(v_coarse, dtype=float)
        pb = np.asarray(P_bar, dtype=float)
        if v.shape != (self.dim_in,) or pb.shape != (self.dim_out,):
            raise ValueError(f"v_coarse and P_bar must have {self.dim_in} and {self.dim_out} "
                             f"values, got shapes {v.shape} and {pb.shape}")
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(pb))):
            return PositionStats(0.0, 0, lr)
        n = min(self.n_update, len(ranking.indices))
        idx = ranking.indices[:n]
        h = (self._neigh[:n] * lr)[:, None]
        wk, Pk, Ak = self.w[idx], self.P[idx], self.A[idx]
        with np.errstate(all="ignore"):  # overflow is caught by the finiteness check
            to_u = u - wk
            pred = Pk + np.einsum("kmd,kd->km", Ak, to_u)
            corr = pb - pred + np.einsum("kmd,d->km", Ak, u - v)
            new_P = Pk + h * corr
            dw = h * to_u
            new_w = wk + dw
            finite = bool(np.all(np.isfinite(new_P)) and np.all(np.isfinite(new_w)))
        if not finite:
            return PositionStats(0.0, 0, lr)
        self.P[idx] = new_P
        self.w[idx] = new_w
        self.counters["position_updates"] += 1
        return PositionStats(float(np.mean(np.linalg.norm(dw, axis=1))), int(n), lr)

    def learn_jacobian(self, ranking: Ranking, dP: np.ndarray, dv: np.ndarray) -> bool:
        """Eq. (11) after a fine (or extra) move: dP (M,) psi commanded, dv = v_j - v_i
        (D,) px observed. Returns False, changing nothing, when |dv| < min_dv_px, when
        anything is not finite, or when the result would not be finite."""
        dP = np.asarray(dP, dtype=float)
        dv = np.asarray(dv, dtype=float)
        if dP.shape != (self.dim_out,) or dv.shape != (self.dim_in,):
            raise ValueError(f"dP and dv must have {self.dim_out} and {self.dim_in} values, "
                             f"got shapes {dP.shape} and {dv.shape}")
        with np.errstate(all="ignore"):
            ok = bool(np.all(np.isfinite(dP)) and np.all(np.isfinite(dv)))
            n2 = float(dv @ dv) if ok else float("nan")
            ok = ok and np.isfinite(n2) and n2 > 0.0 and np.sqrt(n2) >= self.cfg.min_dv_px
            if ok:
                n = min(self.n_update, len(ranking.indices))
                idx = ranking.indices[:n]
                Ak = self.A[idx]
                resid = dP - np.einsum("kmd,d->km", Ak, dv)
                c = (self.cfg.epsilon * self._neigh[:n])[:, None, None]  # eq. (11)'s epsilon
                new_A = Ak + c * resid[:, :, None] * (dv / n2)[None, None, :]
                ok = bool(np.all(np.isfinite(new_A)))
        if not ok:
            self.counters["jacobian_skips"] += 1
            return False
        self.A[idx] = new_A
        self.counters["jacobian_updates"] += 1
        return True

    # ---------------------------------------------------------------- topology

    def update_topology(self, ranking: Ranking) -> None:
        """Competitive Hebbian rule for the input of ``ranking``: the winner's edges age
        by one, edges older than edge_max_age are dropped, and the edge between the two
        closest neurons is created (or refreshed) with age 0."""
        i, j = int(ranking.indices[0]), int(ranking.indices[1])
        mine = self._adj[i]
        limit = self.cfg.edge_max_age
        for k in list(mine):
            age = mine[k] + 1
            if age > limit:
                del mine[k]
                del self._adj[k][i]
            else:
                mine[k] = age
                self._adj[k][i] = age
        mine[j] = 0
        self._adj[j][i] = 0
        self.counters["topology_updates"] += 1

    def edges(self) -> np.ndarray:
        """The topology as (E, 2) int64 rows (a, b) with a < b, sorted."""
        return self._edge_table()[0]

    def edge_ages(self) -> np.ndarray:
        """Ages (E,) int64 of the rows of :meth:`edges`."""
        return self._edge_table()[1]

    def _edge_table(self) -> tuple[np.ndarray, np.ndarray]:
        rows = [(a, b, age) for a, nb in enumerate(self._adj) for b, age in nb.items() if a < b]
        if not rows:
            return np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64)
        table = np.array(rows, dtype=np.int64)
        table = table[np.lexsort((table[:, 1], table[:, 0]))]
        return table[:, :2].copy(), table[:, 2].copy()

    # ---------------------------------------------------------------- helpers

    def _check_ranking(self, u: np.ndarray, ranking: Ranking) -> np.ndarray:
        u = _finite_vector(u, self.dim_in, "u")
        if not np.array_equal(u, ranking.u):
            raise ValueError("ranking was computed for another input; call ranking(u) first")
        return u


class OrientationMap(NeuralMap):
    """The orientation network of section IV: the same neurons and rules over the 4-D
    orientation input (the unit vectors between the lights in both cameras), with a
    1 x 4 Jacobian per neuron for the pressure of joint 4 (psi), and the learning rate
    e^{-t/T} (T = 100 in the paper, which calls it gamma) instead of e^{-sqrt(t)/gamma}.

    Its config is an :class:`OrientationNetworkConfig` (build it with
    :func:`orientation_config`): T is its ``rate_time_scale``, ``min_dv_px`` is read in
    the orientation input's units. The session gives joint 5 the opposite change of
    joint 4 so that the gripper rolls about its axis.
    """

    def time_factor(self, t: int) -> float:
        """e^{-t/T}, the paper's learning rate for orientation (IV-C), T = rate_time_scale."""
        return orientation_learning_rate(t, self.cfg.rate_time_scale)


@dataclass(frozen=True)
class OrientationNetworkConfig(NetworkConfig):
    """The orientation network's settings: a NetworkConfig's fields and the time scale T
    of its learning rate e^{-t/T} (``grasp.rate_time_scale``). Its ``gamma`` (eq. 4's
    e^{-sqrt(t)/gamma}, the position map's) is not read."""

    rate_time_scale: float = ORIENTATION_RATE_TIME_SCALE


def orientation_config(network: NetworkConfig,
                       rate_time_scale: float = ORIENTATION_RATE_TIME_SCALE,
                       min_dv: float = 0.01) -> OrientationNetworkConfig:
    """The config of an :class:`OrientationMap`: the position network's neurons, sigma,
    epsilon and averaging, with the orientation's ``rate_time_scale`` T (of e^{-t/T})
    and a ``min_dv`` in unit-vector units (a light moving ~0.2 px on a ~20 px light
    separation)."""
    fields = {f.name: getattr(network, f.name) for f in dataclasses.fields(NetworkConfig)}
    return OrientationNetworkConfig(**{**fields, "min_dv_px": float(min_dv)},
                                    rate_time_scale=float(rate_time_scale))

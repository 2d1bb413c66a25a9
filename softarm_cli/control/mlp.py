"""Direct inverse modelling by a multilayer perceptron (Kuperstein and Rubinstein 1989,
Kuperstein 1991; Cooperstock and Milios 1992: the paper's refs. 19-21, compared in its
section III-C), the "mlp" controller: the paper's own comparison. Those works learnt
from the target's joint angles; this kind keeps the paper's rule instead and learns
only from the pressures it sent itself.

A small perceptron (scikit-learn's ``MLPRegressor``, Adam, ``partial_fit``) maps the
lights u (4 px, normalised to [-1, 1] over each camera image) to the pressures P of
joints 1-3 (psi, normalised to [-1, 1] over the target pressure range). It learns online
from the pairs the controller itself commanded and observed: the coarse move's sent
pressures with the lights seen after it, and every fine and extra move's pressures with
the lights seen after it (never a target's pressures, which it did not command). Each
new pair is stored in a memory of ``memory`` pairs (the oldest overwritten first) and
followed by ``updates`` Adam steps, each on one batch of ``replay`` pairs: the newest
half of them and the rest drawn from the whole memory (by a generator seeded with the
controller's seed and its count of updates, so that a resumed run draws the same).

The coarse move is the network's P(u) for the target. A fine move uses the network's
own derivative: J(v) = dP/du at the lights seen, v (psi/px, computed analytically from
the weights and the activation's derivative), and dP = gain J(v) (u - v), no pressure
changed by more than ``max_step_psi`` and none leaving the target pressure range.

The weights start as scikit-learn's do (Glorot uniform), drawn from a generator seeded
by the session's rng; the state is the weights, Adam's moments and step count, the
estimator's counters, the memory and the seed, all saved by :meth:`to_arrays`, so a
resumed run continues bit for bit. Pure computation (numpy, scikit-learn), no I/O, no
clock: scikit-learn is imported when the first mlp controller is built (it costs about
two seconds, which no other kind should pay), and ``softarm check controller mlp``
watches the learning itself with its audit hook.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_cli.config.fields import field_spec
from softarm_cli.config.schema import Config
from softarm_cli.control.controller import (NO_ORIENTATION_NETWORK, limit_step, pressure_box,
                                            require_arrays, within_box)
from softarm_cli.errors import ControllerError

_ACTIVATIONS = ("tanh", "relu", "logistic")
_BETA1, _BETA2, _EPS = 0.9, 0.999, 1e-8  # Adam's defaults (scikit-learn's too)
_KEYS = ("mem_u", "mem_P", "next_slot", "seed", "updates", "adam_t", "fit_t",
         "fit_iterations", "best_loss", "no_improvement")


@dataclass(frozen=True)
class MLPSettings:
    """mlp's settings ([controller.settings])."""

    hidden: int = field_spec(32, "neurons in each hidden layer", 1, 1024)
    layers: int = field_spec(1, "hidden layers", 1, 4)
    activation: str = field_spec("tanh", "the hidden layers' activation", choices=_ACTIVATIONS)
    learning_rate: float = field_spec(0.01, "Adam's step size (MLPRegressor.learning_rate_init)",
                                      1e-6, 1.0)
    alpha: float = field_spec(1e-4, "L2 penalty on the weights (MLPRegressor.alpha)", 0.0, 10.0)
    memory: int = field_spec(2000, "(u, P) pairs kept for replay; the oldest is overwritten "
                             "beyond this", 1, 1_000_000)
    replay: int = field_spec(64, "pairs in each update's batch: the newest half, the rest "
                             "drawn from the memory", 1, 200)
    updates: int = field_spec(8, "Adam steps (partial_fit calls) after each new pair", 1, 100)
    gain: float = field_spec(1.5, "a fine move is gain * J(v) (u - v), J the network's own "
                             "derivative at the lights seen (which underestimates the "
                             "plant's slope: a fitted inverse model is flatter)", 0.0, 2.0)
    max_step_psi: float = field_spec(5.0, "a fine move changes no pressure by more than this "
                                     "(the trust region broyden and table use too)", 0.1, 100.0)


def _layer_units(s: MLPSettings) -> list[int]:
    return [4] + [s.hidden] * s.layers + [3]


def _glorot(units: list[int], activation: str, rng: np.random.Generator
            ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Weights and biases drawn as MLPRegressor._init_coef draws them (uniform within
    sqrt(factor / (fan_in + fan_out)), factor 2 for the logistic, else 6)."""
    factor = 2.0 if activation == "logistic" else 6.0
    coefs, intercepts = [], []
    for fan_in, fan_out in zip(units[:-1], units[1:]):
        bound = np.sqrt(factor / (fan_in + fan_out))
        coefs.append(rng.uniform(-bound, bound, (fan_in, fan_out)))
        intercepts.append(rng.uniform(-bound, bound, fan_out))
    return coefs, intercepts


def _act(name: str, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(activation, its derivative) at z."""
    if name == "tanh":
        a = np.tanh(z)
        return a, 1.0 - a * a
    if name == "relu":
        return np.maximum(z, 0.0), (z > 0.0).astype(float)
    a = 1.0 / (1.0 + np.exp(-z))
    return a, a * (1.0 - a)


class MLPReach:
    """A reach through the network: its P(u) and, at each seen v, its dP/du."""

    def __init__(self, ctrl: "MLPController", u: np.ndarray) -> None:
        self.ctrl = ctrl
        self.u = np.asarray(u, dtype=float)
        lo, hi = pressure_box(ctrl.cfg)
        self.pressures_psi = np.clip(ctrl.predict(self.u)[0], lo, hi)
        self._p = self.pressures_psi.copy()  # until the coarse move says what was sent

    def started(self, sent_psi: np.ndarray, v: np.ndarray, learn: bool) -> None:
        self._p = np.asarray(sent_psi, dtype=float).copy()
        if learn:
            self.ctrl.learn(v, self._p)

    def correction(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        _, J = self.ctrl.predict(v)
        step = limit_step(self.ctrl.gain * (J @ (self.u - v)), self.ctrl.max_step)
        return within_box(self.ctrl.cfg, self._p, step)

    def moved(self, dP: np.ndarray, v_before: np.ndarray, v_after: np.ndarray,
              learn: bool) -> bool:
        self._p = self._p + np.asarray(dP, dtype=float)
        return learn and self.ctrl.learn(v_after, self._p)


class MLPController:
    """The :class:`~softarm_cli.control.controller.Controller` of kind "mlp"."""

    kind = "mlp"
    Settings = MLPSettings
    grasp_refusal = NO_ORIENTATION_NETWORK

    def __init__(self, cfg: Config, arrays: dict[str, np.ndarray]) -> None:
        from sklearn.neural_network import MLPRegressor
        from sklearn.neural_network._stochastic_optimizers import AdamOptimizer

        s: MLPSettings = cfg.controller.settings
        self.cfg = cfg
        self.activation = s.activation
        self.gain = s.gain
        self.max_step = s.max_step_psi
        self.capacity = s.memory
        self.replay = s.replay
        self.steps_per_pair = s.updates
        units = _layer_units(s)
        n = len(units) - 1
        coefs = [np.array(arrays[f"coef_{i}"], dtype=float) for i in range(n)]
        intercepts = [np.array(arrays[f"intercept_{i}"], dtype=float) for i in range(n)]
        for i, (fan_in, fan_out) in enumerate(zip(units[:-1], units[1:])):
            if coefs[i].shape != (fan_in, fan_out) or intercepts[i].shape != (fan_out,):
                raise ValueError(f"layer {i} has weights {coefs[i].shape} and biases "
                                 f"{intercepts[i].shape}; hidden = {s.hidden}, layers = "
                                 f"{s.layers} need ({fan_in}, {fan_out}) and ({fan_out},)")
        mem_u = np.asarray(arrays["mem_u"], dtype=float).reshape(-1, 4)
        mem_P = np.asarray(arrays["mem_P"], dtype=float).reshape(-1, 3)
        if len(mem_u) != len(mem_P) or len(mem_u) > self.capacity:
            raise ValueError(f"memory of {len(mem_u)} positions and {len(mem_P)} pressures "
                             f"for controller.settings.memory = {self.capacity}")
        self.mem_u = np.zeros((self.capacity, 4))
        self.mem_P = np.zeros((self.capacity, 3))
        self.size = len(mem_u)
        self.mem_u[: self.size] = mem_u
        self.mem_P[: self.size] = mem_P
        self.next_slot = int(np.asarray(arrays["next_slot"])) % self.capacity
        self.seed = int(np.asarray(arrays["seed"]))
        self.updates = int(np.asarray(arrays["updates"]))

        # the estimator, set up as partial_fit leaves it after its first call, with the
        # saved weights, Adam's saved moments and the saved counters
        net = MLPRegressor(hidden_layer_sizes=(s.hidden,) * s.layers, activation=s.activation,
                           solver="adam", alpha=s.alpha, batch_size="auto",
                           learning_rate_init=s.learning_rate, shuffle=False,
                           random_state=self.seed, beta_1=_BETA1, beta_2=_BETA2,
                           epsilon=_EPS, early_stopping=False)
        net.coefs_, net.intercepts_ = coefs, intercepts
        net.n_features_in_ = 4
        net.n_outputs_ = 3
        net.n_layers_ = len(units)
        net.out_activation_ = "identity"
        net.t_ = int(np.asarray(arrays["fit_t"]))
        net.n_iter_ = int(np.asarray(arrays["fit_iterations"]))
        net.loss_curve_ = []  # not kept: partial_fit only appends to it
        net.best_loss_ = float(np.asarray(arrays["best_loss"]))
        net._no_improvement_count = int(np.asarray(arrays["no_improvement"]))
        net.validation_scores_ = None
        net.best_validation_score_ = None
        opt = AdamOptimizer(net.coefs_ + net.intercepts_, s.learning_rate, _BETA1, _BETA2, _EPS)
        opt.t = int(np.asarray(arrays["adam_t"]))
        opt.ms = [np.array(arrays[f"adam_m_{i}"], dtype=float) for i in range(2 * n)]
        opt.vs = [np.array(arrays[f"adam_v_{i}"], dtype=float) for i in range(2 * n)]
        for i, p in enumerate(net.coefs_ + net.intercepts_):
            if opt.ms[i].shape != p.shape or opt.vs[i].shape != p.shape:
                raise ValueError(f"Adam's moments {i} have shapes {opt.ms[i].shape}, "
                                 f"{opt.vs[i].shape} for parameters of {p.shape}")
        net._optimizer = opt
        self.net = net
        lo, hi = pressure_box(cfg)
        self._p_mid, self._p_half = 0.5 * (hi + lo), 0.5 * (hi - lo)
        c1, c2 = cfg.camera1, cfg.camera2
        self._u_half = 0.5 * np.array([c1.width_px, c1.height_px, c2.width_px, c2.height_px],
                                      dtype=float)

    @classmethod
    def initial(cls, cfg: Config, rng: np.random.Generator,
                seen_px: np.ndarray | None = None) -> "MLPController":
        """Weights drawn as scikit-learn draws them, from a seed the session's rng draws;
        an empty memory; Adam at its start."""
        s: MLPSettings = cfg.controller.settings
        seed = int(rng.integers(2**31 - 1))
        coefs, intercepts = _glorot(_layer_units(s), s.activation, np.random.default_rng(seed))
        arrays = {"mem_u": np.zeros((0, 4)), "mem_P": np.zeros((0, 3)),
                  "next_slot": 0, "seed": seed, "updates": 0, "adam_t": 0, "fit_t": 0,
                  "fit_iterations": 0, "best_loss": np.inf, "no_improvement": 0}
        for i, p in enumerate(coefs + intercepts):
            arrays[f"adam_m_{i}"] = np.zeros_like(p)
            arrays[f"adam_v_{i}"] = np.zeros_like(p)
        for i, (w, b) in enumerate(zip(coefs, intercepts)):
            arrays[f"coef_{i}"], arrays[f"intercept_{i}"] = w, b
        return cls(cfg, arrays)

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> "MLPController":
        s: MLPSettings = cfg.controller.settings
        n = s.layers + 1
        layers = tuple(f"{k}_{i}" for k in ("coef", "intercept") for i in range(n))
        moments = tuple(f"{k}_{i}" for k in ("adam_m", "adam_v") for i in range(2 * n))
        require_arrays(arrays, _KEYS + layers + moments, "mlp",
                       finite=("mem_u", "mem_P") + layers + moments)
        try:
            return cls(cfg, arrays)
        except (ValueError, TypeError) as exc:
            raise ControllerError(f"mlp snapshot does not fit the configuration: {exc}") from None

    def predict(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P (3,) psi, dP/du (3, 4) psi/px): the network and its own derivative at ``u``
        px (the forward pass of MLPRegressor.predict, with the chain rule beside it)."""
        x = (np.asarray(u, dtype=float) - self._u_half) / self._u_half
        a = x
        d = np.eye(4)  # d a / d x
        last = len(self.net.coefs_) - 1
        for i, (W, b) in enumerate(zip(self.net.coefs_, self.net.intercepts_)):
            z = a @ W + b
            if i == last:
                a, d = z, W.T @ d  # identity output
            else:
                a, slope = _act(self.activation, z)
                d = slope[:, None] * (W.T @ d)
        P = self._p_mid + self._p_half * a
        J = self._p_half[:, None] * d / self._u_half[None, :]
        return P, J

    def learn(self, u: np.ndarray, P: np.ndarray) -> bool:
        """Store the pair (u px seen, P psi sent) and take ``updates`` Adam steps on
        batches of the memory; False (nothing learnt) when either is not finite."""
        u = np.asarray(u, dtype=float)
        P = np.asarray(P, dtype=float)
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(P))):
            return False
        self.mem_u[self.next_slot] = u
        self.mem_P[self.next_slot] = P
        self.next_slot = (self.next_slot + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        for _ in range(self.steps_per_pair):
            idx = self._batch()
            X = (self.mem_u[idx] - self._u_half) / self._u_half
            Y = (self.mem_P[idx] - self._p_mid) / self._p_half
            self.net.partial_fit(X, Y)
            self.updates += 1
        return True

    def _batch(self) -> np.ndarray:
        """The memory slots of one batch: the newest ceil(replay / 2) pairs, the rest
        drawn with replacement from the whole memory (seeded by seed and updates)."""
        n = min(self.replay, self.size)
        newest = min((self.replay + 1) // 2, self.size)
        recent = (self.next_slot - 1 - np.arange(newest)) % self.capacity
        g = np.random.default_rng([self.seed, self.updates])
        drawn = g.integers(0, self.size, n - newest)
        return np.concatenate([recent, drawn]).astype(np.int64)

    def coarse(self, u: np.ndarray) -> MLPReach:
        return MLPReach(self, u)

    def finish(self, reach: MLPReach, t: int, learn: bool) -> float:
        return 0.0  # every pair was learnt from as it was observed

    def learning_rate(self, t: int) -> float:
        return 1.0

    def map_state(self) -> None:
        return None

    def to_arrays(self) -> dict[str, np.ndarray]:
        net, opt = self.net, self.net._optimizer
        out = {"mem_u": self.mem_u[: self.size].copy(), "mem_P": self.mem_P[: self.size].copy(),
               "next_slot": np.array(self.next_slot, dtype=np.int64),
               "seed": np.array(self.seed, dtype=np.int64),
               "updates": np.array(self.updates, dtype=np.int64),
               "adam_t": np.array(opt.t, dtype=np.int64),
               "fit_t": np.array(net.t_, dtype=np.int64),
               "fit_iterations": np.array(net.n_iter_, dtype=np.int64),
               "best_loss": np.array(net.best_loss_, dtype=float),
               "no_improvement": np.array(net._no_improvement_count, dtype=np.int64)}
        for i, (w, b) in enumerate(zip(net.coefs_, net.intercepts_)):
            out[f"coef_{i}"], out[f"intercept_{i}"] = w.copy(), b.copy()
        for i, (m, v) in enumerate(zip(opt.ms, opt.vs)):
            out[f"adam_m_{i}"], out[f"adam_v_{i}"] = m.copy(), v.copy()
        return out

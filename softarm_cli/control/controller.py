"""The position controller interface: what the position session asks of any controller
(:class:`Controller`, :class:`Reach`), what a controller kind is (:class:`ControllerKind`:
the class a name in the registry stands for), and the helpers the built-in kinds share.

A reach for a target u (px) goes through a controller in four calls:

- :meth:`Controller.coarse`: the coarse move, pressures P (psi) for u, as a
  :class:`Reach` that remembers what the fine moves and learning of this target need;
- :meth:`Reach.correction`: the fine move dP (psi) from the last observed position v
  (px), through the controller's Jacobian (psi/px) near u;
- :meth:`Reach.started`: what the coarse move did: the pressures sent (psi, after
  clipping) and the position observed there (px);
- :meth:`Reach.moved`: after every fine or extra move, the change it made (dP psi,
  v before and after, px); the controller learns from it when learning is on;
- :meth:`Controller.finish`: the reach is over (tolerance met or capped); learning
  from the coarse move (eq. 10 and 3 for the maps) when learning is on.

Nothing ever sees the target's own pressures (the paper's rule): the coarse move's
observation is learnt from relative to what the controller itself commanded.

Pure: numpy only, no I/O, no clock; nothing blocks. The state is saved as named
arrays (:meth:`Controller.to_arrays`) and rebuilt by the kind's ``from_arrays`` with
the recorded config, which names the kind. The kinds are found by name in
``softarm_cli/controllers.py`` (outside this pure layer: it reads entry points);
`softarm check controller NAME` checks this contract on one.
"""

from __future__ import annotations

from typing import ClassVar, Protocol

import numpy as np

from softarm_cli.config.schema import Config
from softarm_cli.errors import ControllerError


# the grasp refusal of a position-only kind (``ControllerKind.grasp_refusal``)
NO_ORIENTATION_NETWORK = ("it has no orientation network; `softarm grasp train` learns with "
                          "the paper's maps (controller.kind = \"neural-map\")")


class Reach(Protocol):
    """One target's reach, made by :meth:`Controller.coarse` (mutable, used once)."""

    u: np.ndarray  # (4,) the target, px
    pressures_psi: np.ndarray  # (3,) the coarse move the controller asks for, psi

    def correction(self, v: np.ndarray) -> np.ndarray:
        """The fine move dP (3,) psi that should bring the lights from ``v`` (px) to u."""

    def started(self, sent_psi: np.ndarray, v: np.ndarray, learn: bool) -> None:
        """The coarse move sent ``sent_psi`` (3,) psi (after clipping) and the lights were
        seen at ``v`` (4,) px; learns from it when ``learn`` (never relative to the
        target's pressures, which the arm held before it)."""

    def moved(self, dP: np.ndarray, v_before: np.ndarray, v_after: np.ndarray,
              learn: bool) -> bool:
        """A fine or extra move changed the pressures by ``dP`` (3,) psi (as sent) and the
        lights from ``v_before`` to ``v_after`` (4,) px; learns from it when ``learn``.
        True when something was updated."""


class Controller(Protocol):
    """A position controller: target lights u (px) -> pressures of joints 1-3 (psi)."""

    kind: str  # its name in the registry (softarm_cli/controllers.py)
    # How a move reaches its pressures (directly or from below) is not the
    # controller's: it is the move's, [approach] in the config, for every kind.

    def coarse(self, u: np.ndarray) -> Reach:
        """The coarse move for target ``u`` (4,) px."""

    def finish(self, reach: Reach, t: int, learn: bool) -> float:
        """The reach is over (at learning step ``t``); learn from its coarse move when
        ``learn``. Returns the mean |dw| px of the map's neurons (0 without a map)."""

    def learning_rate(self, t: int) -> float:
        """The time factor of the controller's learning at step ``t`` (1 = full)."""

    def map_state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(w (N, 4) px, edges (E, 2)) of a neural map for views, None without a map."""

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The complete state as named arrays (copies), for a snapshot."""


class ControllerKind(Protocol):
    """A controller kind: what a name in the ``softarm.controllers`` registry stands for
    (usually the controller class itself). Its settings are its own frozen dataclass
    ``Settings`` (fields made with ``softarm_cli.config.field_spec``), read from the
    table ``[controller.settings]`` and handed to it as ``cfg.controller.settings``."""

    Settings: ClassVar[type]
    # "" when `softarm grasp train` can learn with this kind; else the one-line reason
    grasp_refusal: ClassVar[str]

    @classmethod
    def initial(cls, cfg: Config, rng: np.random.Generator,
                seen_px: np.ndarray | None = None) -> Controller:
        """A fresh controller drawn from ``rng`` (the session's: the same seed must give
        the same controller); ``seen_px`` ((K, 4) px): target positions observed by
        babbling when :meth:`babble_targets` asked for K > 0."""

    @classmethod
    def from_arrays(cls, cfg: Config, arrays: dict[str, np.ndarray]) -> Controller:
        """The controller saved by ``to_arrays``; ControllerError when the arrays do not
        fit (missing, malformed, another size, another kind's)."""

    @classmethod
    def babble_targets(cls, cfg: Config) -> int:
        """How many target positions to observe before learning starts (0: none)."""


def pressure_box(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The target pressure range of joints 1-3 (psi): where the controllers start."""
    return (np.asarray(cfg.targets.pressure_min_psi, dtype=float),
            np.asarray(cfg.targets.pressure_max_psi, dtype=float))


def visual_box(cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """The central half of each camera image (px), the paper's start for w."""
    w, h = cfg.camera1.width_px, cfg.camera1.height_px
    w2, h2 = cfg.camera2.width_px, cfg.camera2.height_px
    return (np.array([0.25 * w, 0.25 * h, 0.25 * w2, 0.25 * h2]),
            np.array([0.75 * w, 0.75 * h, 0.75 * w2, 0.75 * h2]))


def random_jacobian(cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """One (3, 4) psi/px Jacobian drawn as NeuralMap.uniform draws each neuron's:
    entry (i, j) jacobian_init_scale * span(P_i) / span(u_j) times a factor uniform in
    [0.5, 1.5] with a random sign. The start of the kinds that learn one Jacobian."""
    plo, phi = pressure_box(cfg)
    vlo, vhi = visual_box(cfg)
    ratio = (phi - plo)[:, None] / (vhi - vlo)[None, :]
    magnitude = rng.uniform(0.5, 1.5, size=ratio.shape)
    sign = np.where(rng.random(size=ratio.shape) < 0.5, -1.0, 1.0)
    return cfg.network.jacobian_init_scale * ratio * magnitude * sign


def broyden_update(J: np.ndarray, x: np.ndarray, y: np.ndarray, rate: float,
                   dv: np.ndarray, min_dv: float) -> bool:
    """Broyden's rule, in place, on a Jacobian J that maps a move x to its change y:
    J += rate (y - J x) x^T / |x|^2, so that afterwards J x = y when rate = 1. Skipped
    (False) when the image moved less than ``min_dv`` (|dv| px: below it the lights'
    noise is the move), x is 0, or anything is not finite. The inverse image Jacobian
    (psi/px) takes x = dv, y = dP (:func:`secant_update`); the forward one (px/psi, the
    broyden kind) x = dP, y = dv."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    dv = np.asarray(dv, dtype=float)
    with np.errstate(all="ignore"):
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(dv))):
            return False
        n2 = float(x @ x)
        if not n2 > 0.0 or float(np.sqrt(dv @ dv)) < min_dv:
            return False
        new = J + rate * np.outer(y - J @ x, x) / n2
    if not np.all(np.isfinite(new)):
        return False
    J[:] = new
    return True


def secant_update(J: np.ndarray, dP: np.ndarray, dv: np.ndarray, rate: float,
                  min_dv: float) -> bool:
    """Broyden's rule on an inverse image Jacobian J (M, D) psi/px, in place:
    J += rate (dP - J dv) dv^T / |dv|^2 (:func:`broyden_update` with x = dv)."""
    return broyden_update(J, dv, dP, rate, dv, min_dv)


def limit_step(dP: np.ndarray, max_step_psi: float) -> np.ndarray:
    """``dP`` (psi) scaled down, direction kept, so that no joint changes by more than
    ``max_step_psi``: the trust region of the kinds without a map."""
    dP = np.asarray(dP, dtype=float)
    biggest = float(np.max(np.abs(dP))) if dP.size else 0.0
    if not np.isfinite(biggest):
        return np.zeros_like(dP)
    return dP * (max_step_psi / biggest) if biggest > max_step_psi else dP


def within_box(cfg: Config, p_from: np.ndarray, dP: np.ndarray) -> np.ndarray:
    """``dP`` (psi) shortened so that ``p_from + dP`` stays in the target pressure range
    (targets.pressure_*): the part of pressure space the kinds without a map search. Not
    a safety limit (that is arm/limits.py): outside it the lights are often lost."""
    lo, hi = pressure_box(cfg)
    p_from = np.asarray(p_from, dtype=float)
    return np.clip(p_from + np.asarray(dP, dtype=float), lo, hi) - p_from


def require_arrays(arrays: dict[str, np.ndarray], keys: tuple[str, ...], kind: str,
                   finite: tuple[str, ...]) -> None:
    """Refuse (ControllerError, one line) a ``kind`` snapshot that lacks one of ``keys``
    or holds a non-finite value in one of ``finite``."""
    missing = [k for k in keys if k not in arrays]
    if missing:
        raise ControllerError(f"{kind} snapshot lacks {', '.join(missing)}; expected "
                              f"{', '.join(keys)} (was it recorded by another "
                              "controller.kind?)")
    for k in finite:
        if not np.all(np.isfinite(np.asarray(arrays[k], dtype=float))):
            raise ControllerError(f"{kind} snapshot: {k} holds non-finite values")

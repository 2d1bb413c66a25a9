"""Schedules and small rules of the learning loop (paper section III-B/C, IV-C).

Pure functions of the learning step t (an int, counted from 0) and the config: the
tolerance of eq. (13), the learning rates of eq. (4), the error norms, and the rule of
section III-C for fine moves that get stuck. No I/O, no clock; nothing here blocks.
"""

from __future__ import annotations

import math

import numpy as np

from softarm_cli.config.schema import FineMoveConfig, ToleranceConfig

#: T of the orientation network's learning rate e^{-t/T} (paper IV-C, which calls it gamma
#: too; here, as in the config, ``gamma`` is only eq. 4's): grasp.rate_time_scale's default.
ORIENTATION_RATE_TIME_SCALE = 100.0


def tolerance_px(t: int, cfg: ToleranceConfig) -> float:
    """Eq. (13): the allowed max-norm error at learning step ``t``, px.

    tol(t) = floor + amplitude * exp(-t^2 / time_scale): 151.51 px at t = 0 with the
    paper's numbers, about 3.2 px at t = 150 and 1.51 px for t > 250.
    """
    return cfg.floor_px + cfg.amplitude_px * math.exp(-float(t) ** 2 / cfg.time_scale)


def learning_rate(t: int, gamma: float) -> float:
    """The time factor of eq. (4) for position learning: e^{-sqrt(t)/gamma} (1 at t = 0)."""
    return math.exp(-math.sqrt(max(float(t), 0.0)) / gamma)


def orientation_learning_rate(t: int, time_scale: float = ORIENTATION_RATE_TIME_SCALE) -> float:
    """The time factor the paper uses for the orientation network (IV-C): e^{-t/T}, T =
    ``time_scale``."""
    return math.exp(-max(float(t), 0.0) / time_scale)


def error_max_px(u: np.ndarray, v: np.ndarray) -> float:
    """max_i |u_i - v_i|, px: the norm the tolerance of eq. (13) is measured in."""
    return float(np.max(np.abs(np.asarray(u, float) - np.asarray(v, float))))


def error_euclid_px(u: np.ndarray, v: np.ndarray) -> float:
    """Euclidean |u - v| over the four image coordinates, px (reported beside the max-norm)."""
    return float(np.linalg.norm(np.asarray(u, float) - np.asarray(v, float)))


def move_kind(index: int, cfg: FineMoveConfig) -> str:
    """Kind of the ``index``-th move after the coarse move of a target (1-based).

    Section III-C: when ``cfg.extra_after`` fine moves in a row have not met the
    tolerance, the next move is an "extra" move along the last fine move (see
    :func:`extra_move`), then fine moves continue. With extra_after = 5 the moves are
    fine 1-5, extra 6, fine 7-11, extra 12, ... The caller stops at ``cfg.max_moves``.
    """
    if index < 1:
        raise ValueError(f"move index {index}: fine and extra moves count from 1")
    return "extra" if index % (cfg.extra_after + 1) == 0 else "fine"


def extra_move(last_dP: np.ndarray, scale: float) -> np.ndarray:
    """The extra move of section III-C: ``scale`` times the last fine move's dP, psi.

    The arm gets this small push along the direction it was already being moved in,
    so that a fine move that had become very small (a Jacobian that is too small
    along the remaining error) produces a measurable dv again. Learn from it like
    from a fine move: ``learn_jacobian(ranking, extra, v_after - v_before)``.
    """
    return float(scale) * np.asarray(last_dP, dtype=float)

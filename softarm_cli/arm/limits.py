"""The allowed pressure of a tube: one rule for the simulator, the serial arm, sessions and config.

Each joint is an agonist/antagonist pair: tube 1 gets ``p``, tube 2 gets ``total - p``
(psi). Both must lie in 0 .. ``arm.pressure_max_psi``, so tube 1's allowed range is
``max(0, total - max) .. min(total, max)``. Pure numpy, no I/O.
``check_pressures`` is how a backend refuses a command outside that range (ArmError);
``pressure_counts`` is how every backend quantises a command to the servo drive's steps.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from softarm_cli.errors import ArmError


def pressure_limits(arm_cfg) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) tube-1 pressure per joint, psi, for an ``ArmConfig``."""
    total = np.asarray(arm_cfg.total_pressure_psi, dtype=float)
    pmax = float(arm_cfg.pressure_max_psi)
    return np.maximum(0.0, total - pmax), np.minimum(total, pmax)


def clamp_pressures(arm_cfg, pressures_psi: Sequence[float]) -> np.ndarray:
    """``pressures_psi`` (one per joint, psi) clipped into the allowed range of each joint."""
    lo, hi = pressure_limits(arm_cfg)
    p = np.asarray(pressures_psi, dtype=float)
    return np.clip(p, lo[:p.size], hi[:p.size])


def pressure_counts(arm_cfg, pressures_psi: Sequence[float]) -> np.ndarray:
    """Tube-1 command counts (ints, one per joint) for ``pressures_psi`` (psi): the nearest
    of the ``2**arm.pressure_bits - 1`` steps over 0 .. ``arm.pressure_max_psi``, kept inside
    the allowed range (a limit that is not a whole number of steps is rounded inwards).
    ``counts * pressure_max_psi / (2**bits - 1)`` is what the arm is sent, psi."""
    lsb = float(arm_cfg.pressure_max_psi) / (2 ** int(arm_cfg.pressure_bits) - 1)
    p = np.asarray(pressures_psi, dtype=float)
    lo, hi = pressure_limits(arm_cfg)
    return np.clip(np.rint(p / lsb), np.ceil(lo[:p.size] / lsb - 1e-9),
                   np.floor(hi[:p.size] / lsb + 1e-9)).astype(int)


def check_pressures(arm_cfg, pressures_psi, n_joints: int = 5) -> np.ndarray:
    """``pressures_psi`` as an array when it is ``n_joints`` finite numbers (psi) inside the
    allowed range of each joint; otherwise ArmError with one line naming the first bad one."""
    try:
        p = np.asarray(pressures_psi, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ArmError(f"pressure command must be {n_joints} numbers (psi), "
                       f"got {pressures_psi!r}") from None
    if p.shape != (n_joints,):
        raise ArmError(f"pressure command needs {n_joints} values (psi), got {p.size}")
    lo, hi = pressure_limits(arm_cfg)
    bad = ~np.isfinite(p) | (p < lo - 1e-9) | (p > hi + 1e-9)
    if bad.any():
        j = int(np.argmax(bad))
        raise ArmError(f"joint {j + 1} pressure {float(p[j])!r} psi is out of range; allowed "
                       f"{lo[j]:g} .. {hi[j]:g} psi")
    return p

"""The allowed pressure of a tube: one rule for the simulator, the serial arm, sessions and config.

Each joint is an agonist/antagonist pair: tube 1 gets ``p``, tube 2 gets ``total - p``
(psi). Both must lie in 0 .. ``arm.pressure_max_psi``, so tube 1's allowed range is
``max(0, total - max) .. min(total, max)``. Pure numpy, no I/O.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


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

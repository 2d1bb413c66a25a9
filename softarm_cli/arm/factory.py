"""Build the arm a configuration names. The only place that picks a backend."""

from __future__ import annotations

from softarm_cli.arm.protocol import Arm
from softarm_cli.config import Config
from softarm_cli.errors import ArmError


def make_arm(cfg: Config, seed: int = 0) -> Arm:
    """The simulated SoftArm (``arm.backend = "sim"``) or a real one on its serial
    port(s) (``"serial"``: connects, blocks ~1 s)."""
    if cfg.arm.backend == "sim":
        from softarm_cli.arm.sim import SimArm

        return SimArm(cfg, seed=seed)
    if cfg.arm.backend == "serial":
        from softarm_cli.arm.serial.arm import SerialArm

        return SerialArm(cfg, seed=seed)
    raise ArmError(f"arm.backend = {cfg.arm.backend!r} is not available; allowed: sim, serial")

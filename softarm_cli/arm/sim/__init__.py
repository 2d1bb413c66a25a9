"""The simulated SoftArm: MuJoCo rigid bodies driven by a rubbertuator model.

``SimArm(cfg, seed)`` implements the ``Arm`` protocol (softarm_cli/arm/protocol.py).
``model`` builds the MJCF from the config, ``tubes`` is the pure-numpy actuator model
(eq. 1-2, hysteresis, creep, heating), ``arm`` ties them to MuJoCo and the cameras.
"""

from softarm_cli.arm.sim.arm import SimArm

__all__ = ["SimArm"]

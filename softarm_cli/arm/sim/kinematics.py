"""Forward kinematics of the SoftArm's links from the configuration (the MJCF of model.py).

``Kinematics(cfg)(angles_deg)`` places the two lights and the chain (mount, joints 2-4,
roll body) in the world frame, mm, for given joint angles, deg. It runs no physics
(``mj_kinematics`` only; ~20 us). The serial arm uses it to turn its encoder angles into
positions; ``arm/factory.py`` hands it over, so that backend does not import this one.
"""

from __future__ import annotations

import mujoco
import numpy as np

from softarm_cli.arm.sim.model import LIGHT_GEOMS, build_mjcf
from softarm_cli.config import Config

CHAIN_BODIES = ("mount", "upper_arm", "lower_arm", "wrist", "roll")


class Kinematics:
    """Joint angles (deg) -> (lights (2, 3) mm, chain (5, 3) mm), world frame."""

    def __init__(self, cfg: Config) -> None:
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(cfg))
        self.data = mujoco.MjData(self.model)
        self._geoms = [self.model.geom(n).id for n in LIGHT_GEOMS]
        self._bodies = [self.model.body(n).id for n in CHAIN_BODIES]

    def __call__(self, angles_deg) -> tuple[np.ndarray, np.ndarray]:
        self.data.qpos[:5] = np.radians(np.asarray(angles_deg, dtype=float))
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.geom_xpos[self._geoms] * 1e3, self.data.xpos[self._bodies] * 1e3

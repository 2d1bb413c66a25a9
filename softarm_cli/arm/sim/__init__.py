"""The simulated SoftArm: MuJoCo rigid bodies driven by a rubbertuator model.

``SimArm(cfg, seed)`` implements the ``Arm`` protocol (softarm_cli/arm/protocol.py).
``model`` builds the MJCF from the config, ``tubes`` is the pure-numpy actuator model
(eq. 1-2, hysteresis, creep, heating), ``arm`` ties them to MuJoCo and the cameras.

Rendering backend: MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, so this
package sets it before anything here imports mujoco: ``egl`` (offscreen, no display
needed) on Linux when it is unset; a value already set (``osmesa``, ``glx``, ...) is
kept, and other systems keep MuJoCo's own default. Importing mujoco before this
package leaves the choice to whatever was set then.

Mesa's software rasteriser (llvmpipe, what EGL gives without a GPU) starts rasteriser
threads of its own, one per CPU, and hands every frame to them; the arm already renders
each camera on its own thread, so on Linux this package sets ``LP_NUM_THREADS=0`` when
it is unset: each camera's thread rasterises its frame itself (the same pixels; ~3 % less
CPU per run, the same wall time; ``softarm bench train``). Other drivers ignore it.
"""

import os
import sys

if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("LP_NUM_THREADS", "0")

from softarm_cli.arm.sim.arm import SimArm  # noqa: E402 - after the backend is chosen

__all__ = ["SimArm"]

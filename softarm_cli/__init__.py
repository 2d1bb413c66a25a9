"""softarm: learned visuo-motor control of a pneumatic (rubbertuator) robot arm.

After Hesselroth, Sarkar, van der Smagt and Schulten, "Neural Network Control of a
Pneumatic Robot Arm" (IEEE Trans. SMC, 1994). Importing the package sets
``MUJOCO_GL=egl`` when it is unset, so MuJoCo renders offscreen on machines without
a display.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

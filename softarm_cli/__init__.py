"""softarm: learned visuo-motor control of a pneumatic (rubbertuator) robot arm.

After Hesselroth, Sarkar, van der Smagt and Schulten, "Neural Network Control of a
Pneumatic Robot Arm" (IEEE Trans. SMC, 1994). Importing the package changes nothing in
the process; the simulator (``softarm_cli.arm.sim``) chooses MuJoCo's rendering backend.
"""

__version__ = "0.1.0"

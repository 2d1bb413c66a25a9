"""vision of softarm: finding the gripper lights in the camera frames (OpenCV).

See :mod:`softarm_cli.vision.lights` for the method and the pixel convention.
"""

from softarm_cli.vision.lights import (FrameDetection, Sighting, detect_lights, draw_detections,
                                       locate)

__all__ = ["FrameDetection", "Sighting", "detect_lights", "draw_detections", "locate"]

"""Camera geometry: the one definition of a camera's frame and of its pinhole projection.

The simulator (camera placement in the MJCF, ground-truth pixels), the Rerun view (the
cameras in the 3D scene) and anything else that needs to know where a camera looks use
these two functions. Pure numpy: no I/O, no clock; nothing blocks.

World frame: z up; any length unit (the config's mm), the same for every argument.
A camera at ``position`` looking at ``look_at`` has

- ``forward``: the unit line of sight, position -> look_at;
- ``right``:   forward x world-up, normalised (the image's +x);
- ``up``:      right x forward (the image's -y: image rows count downwards).

Image coordinates (shared with vision and ``GroundTruth.lights_px``): px, x to the
right, y down, origin at the top-left corner of the top-left pixel, so the centre of
pixel column i (row j) is at x = i + 0.5 (y = j + 0.5); the principal point is the
image centre and the focal length (height / 2) / tan(fovy / 2) px.

A camera whose position equals its look-at point, or whose line of sight is (within
:data:`MIN_SIN_TO_UP`) parallel to world-up, has no frame: :func:`camera_axes` raises
ValueError. Config validation refuses such cameras before anything is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WORLD_UP = (0.0, 0.0, 1.0)
#: smallest sine of the angle between the line of sight and world-up (about 0.06 deg)
MIN_SIN_TO_UP = 1e-3


@dataclass(frozen=True)
class CameraAxes:
    """A camera's axes in the world frame, unit (3,) vectors: right, up and forward."""

    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray

    def gl_matrix(self) -> np.ndarray:
        """(3, 3) with columns right, up, -forward: the OpenGL/MuJoCo camera frame (the
        camera looks along its -z axis)."""
        return np.stack([self.right, self.up, -self.forward], axis=1)

    def rdf_matrix(self) -> np.ndarray:
        """(3, 3) with columns right, down, forward: the image-aligned frame (x right,
        y down, z along the line of sight), Rerun's ``ViewCoordinates.RDF``."""
        return np.stack([self.right, -self.up, self.forward], axis=1)

    @classmethod
    def from_gl_matrix(cls, rotation) -> "CameraAxes":
        """The axes of a (3, 3) OpenGL/MuJoCo camera rotation (columns x, y, z in the world)."""
        m = np.asarray(rotation, dtype=float).reshape(3, 3)
        return cls(right=m[:, 0].copy(), up=m[:, 1].copy(), forward=-m[:, 2])


def camera_axes(position, look_at) -> CameraAxes:
    """The frame of a camera at ``position`` looking at ``look_at`` (3 values each, same unit).

    Raises ValueError when the two points coincide or the line of sight is parallel
    to world-up (see the module docstring)."""
    pos = np.asarray(position, dtype=float)
    fwd = np.asarray(look_at, dtype=float) - pos
    n = np.linalg.norm(fwd)
    if not n > 0.0:
        raise ValueError(f"camera at {pos.tolist()} looks at its own position: "
                         "position and look_at must differ")
    fwd /= n
    right = np.cross(fwd, np.asarray(WORLD_UP))
    s = np.linalg.norm(right)
    if not s >= MIN_SIN_TO_UP:
        raise ValueError(f"camera at {pos.tolist()} looks straight up or down: its line of "
                         "sight must not be parallel to the vertical (z) axis")
    right /= s
    return CameraAxes(right=right, up=np.cross(right, fwd), forward=fwd)


def project_pinhole(points, position, axes: CameraAxes, fovy_deg: float, width_px: int,
                    height_px: int) -> np.ndarray:
    """Pinhole projection of world ``points`` ((N, 3), the unit of ``position``) into a
    ``width_px`` x ``height_px`` camera with vertical field of view ``fovy_deg``.

    Returns (N, 2) image coordinates in px (the convention of the module docstring);
    points at or behind the camera's plane get NaN."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    pc = (pts - np.asarray(position, dtype=float)) @ axes.gl_matrix()
    depth = -pc[:, 2]
    f = 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = 0.5 * width_px + f * pc[:, 0] / depth
        y = 0.5 * height_px - f * pc[:, 1] / depth
    behind = ~(depth > 0)
    x[behind] = np.nan
    y[behind] = np.nan
    return np.stack([x, y], axis=1)


def pixel_ray(pixel_xy, axes: CameraAxes, fovy_deg: float, width_px: int,
              height_px: int) -> np.ndarray:
    """The inverse of :func:`project_pinhole` for one image point: the unit (3,) world
    direction from the camera's position through pixel ``pixel_xy`` (x, y in px)."""
    f = 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2)
    x, y = float(pixel_xy[0]), float(pixel_xy[1])
    d = (axes.forward + axes.right * (x - 0.5 * width_px) / f
         - axes.up * (y - 0.5 * height_px) / f)
    return d / np.linalg.norm(d)

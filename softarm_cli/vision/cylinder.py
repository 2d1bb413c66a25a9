"""Finding the grasp demo's cylinder in the camera frames, and where it is in the world.

One frame (:func:`detect_cylinder`): the cylinder is a mid-grey object, brighter than
the dark room, the pedestal and the arm, darker than the lights. Pixels with
``min_grey <= I < vision.threshold`` (the lights' level: a light and its blurred
halo never count) are grouped into 8-connected regions after a 3x3 opening (CCD
noise makes single bright pixels, never a 3x3 patch); the largest region of at least
``min_area_px`` is the silhouette. Its centre is the centroid of the region, its axis
the principal axis of the region's second moments (``cv2.moments``), with the
sign chosen pointing up the image (dy <= 0) so that the axis of the upright cylinder
has one direction in both cameras. The cylinder's silhouette edges face away from the
headlight and are dark, so the region is narrower than the cylinder, but
symmetrically so: neither the centre nor the axis moves.

Both frames (:func:`locate_cylinder`): the world position is where the two cameras'
rays through the silhouette centres come closest (the midpoint of their shortest
segment, and its length as the stereo residual); the world axis is the line common
to the two planes that each camera's centre and image axis span (the cross product
of the planes' normals). Cameras are the config's, through the same pinhole model as
the lights (``softarm_cli.geometry``); nothing here reads the simulator.

What hides the cylinder: the arm's links are darker than ``min_grey``, so a link in
front of the cylinder cuts its silhouette and moves its centroid (a lamp in front is
excluded and cuts it too). The demo therefore looks for the cylinder from the parked
posture, before the arm reaches over it; a silhouette cut by the frame's edge or
smaller than ``min_area_px`` is "missing", and one much rounder than a cylinder seen
from the side (elongation below ``min_elongation``) is "occluded". Either ends the
trial with "cylinder not found".

Pixel convention as ``vision.lights`` (pixel (i, j) has its centre at (i + .5, j + .5)).
Pure: no I/O, no clock. Nothing here blocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from softarm_cli.config import CameraConfig
from softarm_cli.geometry import camera_axes, pixel_ray

_OPEN = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class CylinderSighting:
    """The cylinder in one camera frame."""

    camera: int  # 1 or 2
    status: str  # "ok", "missing" (nothing large enough), "edge" (cut by the frame), "occluded"
    centre_px: tuple[float, float] | None  # centroid of the silhouette
    axis: tuple[float, float] | None  # unit image direction of the principal axis, dy <= 0
    length_px: float  # extent along the axis (0 when missing)
    width_px: float  # extent across it
    area_px: float
    outline_px: tuple[tuple[float, float], ...]  # convex hull of the silhouette, for display


@dataclass(frozen=True)
class CylinderFix:
    """The cylinder found in both cameras and placed in the world (mm, unit axis)."""

    sightings: tuple[CylinderSighting, ...]
    ok: bool
    reason: str  # "" when ok, else which camera failed and why
    centre_mm: tuple[float, float, float] | None
    axis: tuple[float, float, float] | None  # upwards
    residual_mm: float  # shortest distance between the two centre rays


def detect_cylinder(image: np.ndarray, camera: int, min_grey: int, max_grey: int,
                    min_area_px: int, min_elongation: float) -> CylinderSighting:
    """The cylinder's silhouette in one monochrome uint8 frame (see the module docstring)."""
    mask = ((image >= min_grey) & (image < max_grey)).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _OPEN)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    none = CylinderSighting(camera, "missing", None, None, 0.0, 0.0, 0.0, ())
    if n <= 1:
        return none
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    area = float(stats[k, cv2.CC_STAT_AREA])
    if area < min_area_px:
        return none
    x0, y0, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                                cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    region = (labels[y0:y0 + h, x0:x0 + w] == k).astype(np.uint8)
    mo = cv2.moments(region, binaryImage=True)
    cx, cy = mo["m10"] / mo["m00"] + x0 + 0.5, mo["m01"] / mo["m00"] + y0 + 0.5
    mu20, mu02, mu11 = mo["mu20"] / mo["m00"], mo["mu02"] / mo["m00"], mo["mu11"] / mo["m00"]
    theta = 0.5 * math.atan2(2 * mu11, mu20 - mu02)
    ax = np.array([math.cos(theta), math.sin(theta)])
    if ax[1] > 0 or (ax[1] == 0 and ax[0] < 0):
        ax = -ax
    spread = math.sqrt(max((mu20 - mu02) ** 2 + 4 * mu11 ** 2, 0.0))
    lam1, lam2 = 0.5 * (mu20 + mu02 + spread), 0.5 * (mu20 + mu02 - spread)
    # a uniform bar of length l has variance l^2 / 12 along it
    length, width = math.sqrt(12 * lam1), math.sqrt(12 * max(lam2, 0.0))
    pts, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    hull = cv2.convexHull(np.vstack(pts)).reshape(-1, 2) + np.array([x0, y0]) + 0.5
    outline = tuple((float(px), float(py)) for px, py in hull)
    status = "ok"
    hh, ww = image.shape
    if x0 == 0 or y0 == 0 or x0 + w >= ww or y0 + h >= hh:
        status = "edge"
    elif width <= 0 or length / width < min_elongation:
        status = "occluded"
    return CylinderSighting(camera, status, (cx, cy), (float(ax[0]), float(ax[1])), length,
                            width, area, outline)


def locate_cylinder(images, cameras: tuple[CameraConfig, ...], min_grey: int, max_grey: int,
                    min_area_px: int, min_elongation: float) -> CylinderFix:
    """Detect the cylinder in both frames and triangulate its centre (mm) and axis."""
    sightings = tuple(detect_cylinder(img, i + 1, min_grey, max_grey, min_area_px,
                                      min_elongation) for i, img in enumerate(images))
    bad = [f"camera {s.camera}: {s.status}" for s in sightings if s.status != "ok"]
    if bad:
        return CylinderFix(sightings, False, "; ".join(bad), None, None, math.nan)
    origins, rays, normals = [], [], []
    for s, cam in zip(sightings, cameras):
        axes = camera_axes(cam.position_mm, cam.look_at_mm)
        args = (axes, cam.fovy_deg, cam.width_px, cam.height_px)
        c = np.asarray(s.centre_px)
        d0 = pixel_ray(c, *args)
        d1 = pixel_ray(c + 20.0 * np.asarray(s.axis), *args)
        origins.append(np.asarray(cam.position_mm, dtype=float))
        rays.append(d0)
        normals.append(np.cross(d0, d1))
    centre, residual = closest_point(origins[0], rays[0], origins[1], rays[1])
    axis = np.cross(normals[0], normals[1])
    n = np.linalg.norm(axis)
    if not n > 1e-9:
        return CylinderFix(sightings, False, "the two cameras' axis planes coincide", None, None,
                           residual)
    axis /= n
    if axis[2] < 0:
        axis = -axis
    return CylinderFix(sightings, True, "", tuple(float(v) for v in centre),
                       tuple(float(v) for v in axis), residual)


def closest_point(p1, d1, p2, d2) -> tuple[np.ndarray, float]:
    """Midpoint of the shortest segment between two rays (origins p, unit directions d; mm),
    and its length (mm): the stereo fix of a point seen by both cameras."""
    w = p1 - p2
    b = float(d1 @ d2)
    denom = 1.0 - b * b
    if denom < 1e-12:
        t1, t2 = 0.0, float(d2 @ w)
    else:
        t1 = (b * float(d2 @ w) - float(d1 @ w)) / denom
        t2 = (float(d2 @ w) - b * float(d1 @ w)) / denom
    q1, q2 = p1 + t1 * d1, p2 + t2 * d2
    return 0.5 * (q1 + q2), float(np.linalg.norm(q1 - q2))


def triangulate(points_px, cameras) -> tuple[np.ndarray, float]:
    """The world point (mm) nearest both cameras' rays through ``points_px`` (one (x, y)
    px per camera, through the config's cameras), and the rays' shortest distance (mm)."""
    origins, rays = [], []
    for p, cam in zip(points_px, cameras):
        axes = camera_axes(cam.position_mm, cam.look_at_mm)
        rays.append(pixel_ray(np.asarray(p, dtype=float), axes, cam.fovy_deg, cam.width_px,
                              cam.height_px))
        origins.append(np.asarray(cam.position_mm, dtype=float))
    return closest_point(origins[0], rays[0], origins[1], rays[1])

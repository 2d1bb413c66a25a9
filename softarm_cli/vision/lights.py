"""Finding the two gripper lights in the camera frames (paper section II-A.6).

The lights are the brightest regions of a monochrome ``uint8`` frame. One frame gives
a :class:`FrameDetection`; both frames of an observation
give a :class:`Sighting` with the visual input u = (x1, y1, x2, y2), the midpoint of
the two lights in camera 1 and camera 2, and the orientation, the normalised 4-vector
between the lights. A failed detection (a light occluded, out of frame, merged with
the other one, or a stray bright region) gives ``u = None`` and ``ok = False`` with a
reason, never a NaN.

Pixel convention (shared with the simulator's ground truth, ``GroundTruth.lights_px``):
continuous image coordinates in px, x to the right, y down, origin at the top-left
corner of the top-left pixel, so the centre of the pixel in column i and row j is at
(i + 0.5, j + 0.5).

How one frame is read (:func:`detect_lights`):

1. Pixels at or above the fixed grey level ``vision.threshold`` are bright. The
   threshold is absolute, not relative to the frame's maximum: a relative threshold
   would call the brightest patch of background a light when a light is occluded,
   whereas an absolute one reports the light missing.
2. Bright pixels are grouped into 8-connected regions (``cv2.connectedComponentsWithStats``,
   on a crop around the bright pixels, which is what keeps a frame well under 2 ms).
   A region is a candidate light when ``min_area_px <= area <= max_area_px`` and it
   does not touch the frame's edge (a light cut by the edge has a biased centroid, so
   it counts as missing).
3. Each candidate's centroid is sub-pixel: the intensity-weighted mean over a window
   of ``window_margin_px`` around the region, with weight ``max(I - f, 0)``. The floor
   is f = b + max(k*s, e*(peak - b)), where b is the median and s the robust spread
   (1.4826 MAD) of the window's border ring (the local background and its noise),
   k = ``noise_floor_sigma``, e = ``edge_floor_fraction`` and peak the region's
   brightest pixel. This uses the anti-aliased edge pixels, which carry the sub-pixel
   position that the binary centroid throws away, while the floor ``e`` keeps dim
   structure that touches a light (the light bar, the gripper) out of the weights;
   on the simulator's frames e = 0.1 halves the median error of e = 0. Pixels of the
   window nearer to another bright region than to this one are left out, so that a
   close neighbour's halo does not pull the centroid.
4. Status:
   - exactly two candidates -> ``"ok"``, unless the fainter one's summed weight is
     below ``min_brightness_ratio`` of the brighter one's: the two lights are at
     nearly the same distance from a camera, so a much fainter one is partly hidden
     (behind the other light, the light bar or the gripper) and its centroid is biased
     by up to a radius -> ``"missing"``, both reported in ``lights_px``;
   - one candidate that is elongated (ratio of the principal axes of its intensity
     moments >= ``merged_elongation``) -> ``"merged"``: the two lights overlap in
     this view. Area is not used for this: a light's area changes about fourfold
     across the workspace (1.4-2.4 m from a camera);
   - one compact candidate, or none -> ``"missing"`` (off frame, cut by the frame's
     edge, hidden, or lying almost exactly behind the other light);
   - more than two -> ``"extra"``: the pair is ambiguous, so the frame is a failed
     detection; the two brightest candidates (largest summed weight) are still
     reported in ``lights_px`` for display and diagnosis, but :func:`locate` never
     turns an ``"extra"`` frame into a visual input, because a wrong pair would
     teach the network a wrong position.

The renderer's anti-aliasing matters: with MSAA (MuJoCo ``<quality offsamples>`` >= 4)
the median error against the simulator's projection is ~0.07 px; without it the edge
pixels are all-or-nothing and the error is the binary centroid's, ~0.15 px.

Light identity is not known from one frame: the two lights look alike. They are
ordered deterministically by x, then y (light 1 is the left one), in each camera on
its own. The orientation's sign follows from that ordering (light 2 minus light 1 in
each camera, so dx1 >= 0 and dx2 >= 0); when the lights are nearly vertical in one
image the sign of that camera's (dx, dy) can flip between frames.

Pure: no I/O, no clock. Nothing here blocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from softarm_cli.arm.protocol import Frames
from softarm_cli.config import VisionConfig
from softarm_cli.errors import SoftarmError

STATUSES = ("ok", "missing", "merged", "extra")


@dataclass(frozen=True)
class FrameDetection:
    """The lights found in one camera frame (vision's own result; a session records it
    as the event vocabulary's ``LightDetection``)."""

    camera: int  # 1 or 2
    status: str  # one of STATUSES
    lights_px: tuple[tuple[float, float], ...]  # centroids reported (0, 1 or 2), sub-pixel, px
    areas_px: tuple[float, ...]  # bright-pixel count of each reported region


@dataclass(frozen=True)
class Sighting:
    """What vision made of both frames of one observation.

    ``u`` is (x1, y1, x2, y2) in px, the midpoint of the two lights in camera 1 and
    camera 2; ``orientation`` is the unit 4-vector (dx1, dy1, dx2, dy2)/norm of light 2
    minus light 1 (lights ordered by x, then y, in each camera). Both are None unless
    ``ok``; ``reason`` then names the camera(s) that failed and why ("" when ok).
    """

    detections: tuple[FrameDetection, ...]  # (camera 1, camera 2)
    u: tuple[float, float, float, float] | None
    orientation: tuple[float, float, float, float] | None
    ok: bool
    reason: str


@dataclass(frozen=True)
class _Candidate:
    x: float
    y: float
    area: float  # bright pixels (at or above the threshold)
    weight: float  # summed intensity above the centroid floor (grey levels x px)
    elongation: float  # ratio of the principal axes of the intensity moments (>= 1)


def _check_image(image: np.ndarray, camera: int) -> np.ndarray:
    if not isinstance(image, np.ndarray) or image.ndim != 2 or image.dtype != np.uint8:
        got = (f"{image.dtype} array of shape {image.shape}" if isinstance(image, np.ndarray)
               else type(image).__name__)
        raise SoftarmError(f"camera {camera}: expected a monochrome uint8 image (H, W), got {got}")
    if image.shape[0] < 3 or image.shape[1] < 3:
        raise SoftarmError(f"camera {camera}: image of shape {image.shape} is too small "
                           "(at least 3x3 px)")
    return np.ascontiguousarray(image)


def _median(a: np.ndarray) -> float:
    # np.median costs ~35 us of overhead; the ring has a few dozen values
    s = np.sort(a)
    n = s.size
    return float(s[n // 2]) if n % 2 else 0.5 * float(s[n // 2 - 1] + s[n // 2])


def _centroid(image: np.ndarray, labels: np.ndarray, own: int, box: tuple[int, int, int, int],
              margin: int, k_noise: float, edge_fraction: float) -> tuple[float, float, float, float]:
    """Intensity-weighted centroid of region ``own`` over its window (full-frame px).

    ``labels`` and ``box`` (x0, y0, x1, y1; x1, y1 exclusive) are in full-frame
    coordinates. Returns (x, y, summed weight, elongation).
    """
    h, w = image.shape
    x0, y0, x1, y1 = box
    wx0, wy0 = max(x0 - margin, 0), max(y0 - margin, 0)
    wx1, wy1 = min(x1 + margin, w), min(y1 + margin, h)
    win = image[wy0:wy1, wx0:wx1].astype(np.float32)
    # Neighbours are looked for in a window twice as wide: a neighbour just outside
    # the window can still have its anti-aliased halo (below the threshold) inside it.
    nx0, ny0 = max(x0 - 2 * margin, 0), max(y0 - 2 * margin, 0)
    nx1, ny1 = min(x1 + 2 * margin, w), min(y1 + 2 * margin, h)
    lab = labels[ny0:ny1, nx0:nx1]
    keep = None
    others = (lab != 0) & (lab != own)
    if others.any():
        # Split the window between this region and its neighbours by distance, so a
        # neighbour's halo is not counted here.
        mine = (lab == own).astype(np.uint8)
        d_own = cv2.distanceTransform(1 - mine, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        d_oth = cv2.distanceTransform(1 - others.astype(np.uint8), cv2.DIST_L2,
                                      cv2.DIST_MASK_PRECISE)
        keep = (d_own <= d_oth)[wy0 - ny0:wy1 - ny0, wx0 - nx0:wx1 - nx0]
        if keep.all():
            keep = None
    ring = np.concatenate((win[0, :], win[-1, :], win[1:-1, 0], win[1:-1, -1]))
    if keep is not None:
        ring_keep = np.concatenate((keep[0, :], keep[-1, :], keep[1:-1, 0], keep[1:-1, -1]))
        if ring_keep.any():
            ring = ring[ring_keep]
    bg = _median(ring)
    spread = 1.4826 * _median(np.abs(ring - bg))
    peak = float(win[labels[wy0:wy1, wx0:wx1] == own].max())
    floor = bg + max(k_noise * spread, edge_fraction * (peak - bg))
    wt = win - floor
    np.maximum(wt, 0.0, out=wt)
    if keep is not None:
        wt[~keep] = 0.0
    total = float(wt.sum())
    if not total > 0.0:  # cannot happen for a region above threshold; guard against NaN
        mask = labels[wy0:wy1, wx0:wx1] == own
        wt = mask.astype(np.float32)
        total = float(wt.sum())
    # pixel (i, j) has its centre at (i + 0.5, j + 0.5)
    xs = np.arange(wx0, wx1, dtype=np.float64) + 0.5
    ys = np.arange(wy0, wy1, dtype=np.float64) + 0.5
    col = wt.sum(axis=0, dtype=np.float64)
    row = wt.sum(axis=1, dtype=np.float64)
    cx = float(col @ xs) / total
    cy = float(row @ ys) / total
    dx = xs - cx
    dy = ys - cy
    sxx = float(col @ (dx * dx)) / total
    syy = float(row @ (dy * dy)) / total
    sxy = float(dy @ (wt.astype(np.float64) @ dx)) / total
    tr, det = sxx + syy, sxx * syy - sxy * sxy
    disc = math.sqrt(max(tr * tr / 4.0 - det, 0.0))
    lmax, lmin = tr / 2.0 + disc, tr / 2.0 - disc
    elong = math.sqrt(lmax / lmin) if lmin > 1e-12 else math.inf
    return cx, cy, total, elong


def _candidates(image: np.ndarray, cfg: VisionConfig) -> list[_Candidate]:
    h, w = image.shape
    _, bright = cv2.threshold(image, cfg.threshold - 1, 255, cv2.THRESH_BINARY)
    pts = cv2.findNonZero(bright)
    if pts is None:
        return []
    # Label only a crop around the bright pixels: labelling the whole frame costs
    # ~0.5 ms, the crop a few microseconds.
    m = cfg.window_margin_px + 1
    bx, by, bw, bh = cv2.boundingRect(pts)
    cx0, cy0 = max(bx - m, 0), max(by - m, 0)
    cx1, cy1 = min(bx + bw + m, w), min(by + bh + m, h)
    n, lab_crop, stats, _ = cv2.connectedComponentsWithStats(
        bright[cy0:cy1, cx0:cx1], connectivity=8, ltype=cv2.CV_32S)
    img_crop = image[cy0:cy1, cx0:cx1]
    out = []
    for k in range(1, n):
        left, top, bw_k, bh_k, area = (int(v) for v in stats[k])
        if not (cfg.min_area_px <= area <= cfg.max_area_px):
            continue
        # touching the frame's edge: part of the light may be outside, centroid biased
        if (left + cx0 == 0 or top + cy0 == 0 or left + cx0 + bw_k == w
                or top + cy0 + bh_k == h):
            continue
        x, y, weight, elong = _centroid(img_crop, lab_crop, k, (left, top, left + bw_k, top + bh_k),
                                        cfg.window_margin_px, cfg.noise_floor_sigma,
                                        cfg.edge_floor_fraction)
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        # the crop's coordinates -> the frame's
        out.append(_Candidate(x + cx0, y + cy0, float(area), weight, elong))
    return out


def _ordered(cands: list[_Candidate]) -> list[_Candidate]:
    """By x, then y: the two lights look alike, so identity is not known from one frame."""
    return sorted(cands, key=lambda c: (c.x, c.y))


def detect_lights(image: np.ndarray, cfg: VisionConfig, camera: int) -> FrameDetection:
    """The gripper lights in one monochrome uint8 frame of camera ``camera`` (1 or 2).

    Centroids are sub-pixel, in px, in the convention of this module's docstring;
    ``areas_px`` are the bright-pixel counts of the regions reported. Status is "ok"
    (two lights), "missing", "merged" or "extra" (see the module docstring). Pure,
    does not block (~0.15 ms for a 565x350 frame). Raises SoftarmError for an image
    that is not a 2-D uint8 array.
    """
    img = _check_image(image, camera)
    cands = _candidates(img, cfg)
    if len(cands) == 2:
        faint, bright = sorted(c.weight for c in cands)
        # Both lights are at nearly the same distance, so they look equally bright unless
        # one is partly hidden (by the gripper or the other light); its centroid is then
        # biased by up to a radius, which must not reach the network as a position.
        hidden = faint < cfg.min_brightness_ratio * bright
        status, keep = ("missing" if hidden else "ok"), _ordered(cands)
    elif len(cands) > 2:
        brightest = sorted(cands, key=lambda c: -c.weight)[:2]
        status, keep = "extra", _ordered(brightest)
    elif len(cands) == 1:
        c = cands[0]
        # Elongation, not area: a light's area varies about fourfold across the
        # workspace (1.4-2.4 m from a camera), so area cannot tell one light from two.
        merged = c.elongation >= cfg.merged_elongation
        status, keep = ("merged" if merged else "missing"), cands
    else:
        status, keep = "missing", []
    return FrameDetection(
        camera=camera,
        status=status,
        lights_px=tuple((float(c.x), float(c.y)) for c in keep),
        areas_px=tuple(float(c.area) for c in keep),
    )


def _why(d: FrameDetection) -> str:
    n = len(d.lights_px)
    if d.status == "missing" and n == 2:
        return f"camera {d.camera}: missing (one light partly hidden: much fainter than the other)"
    if d.status == "missing":
        return f"camera {d.camera}: missing ({n} light{'s' if n != 1 else ''} found)"
    if d.status == "merged":
        return f"camera {d.camera}: merged (the two lights overlap in one region)"
    if d.status == "extra":
        return f"camera {d.camera}: extra (more than two bright regions)"
    return f"camera {d.camera}: {d.status}"


def locate(frames: Frames, cfg: VisionConfig) -> Sighting:
    """Detect the lights in both frames and form u and the orientation.

    ``frames.images`` must hold exactly two images (camera 1, camera 2). u and the
    orientation are None (and ``ok`` False) unless both cameras report "ok"; they are
    never NaN. Pure, does not block. Raises SoftarmError for a wrong number of images
    or an image that is not a 2-D uint8 array.
    """
    if len(frames.images) != 2:
        raise SoftarmError(f"vision: expected 2 camera frames, got {len(frames.images)}")
    dets = tuple(detect_lights(img, cfg, cam) for cam, img in enumerate(frames.images, start=1))
    failed = [d for d in dets if d.status != "ok"]
    if failed:
        return Sighting(dets, None, None, False, "; ".join(_why(d) for d in failed))
    (a1, b1), (a2, b2) = dets[0].lights_px, dets[1].lights_px
    u = ((a1[0] + b1[0]) / 2.0, (a1[1] + b1[1]) / 2.0, (a2[0] + b2[0]) / 2.0, (a2[1] + b2[1]) / 2.0)
    diff = (b1[0] - a1[0], b1[1] - a1[1], b2[0] - a2[0], b2[1] - a2[1])
    norm = math.sqrt(sum(v * v for v in diff))
    if not (norm > 1e-9 and all(math.isfinite(v) for v in u + diff)):
        return Sighting(dets, None, None, False, "lights coincide in both cameras")
    orient = tuple(v / norm for v in diff)
    return Sighting(dets, u, orient, True, "")  # type: ignore[arg-type]


_COLOURS = {  # BGR
    "ok": (0, 220, 0),
    "missing": (0, 0, 255),
    "merged": (0, 140, 255),
    "extra": (255, 0, 255),
}
_SHIFT = 4  # fixed-point bits for sub-pixel drawing
_ONE = 1 << _SHIFT


def _pt(x: float, y: float) -> tuple[int, int]:
    # OpenCV draws integer coordinates at pixel centres; ours put the centre at i + 0.5
    return int(round((x - 0.5) * _ONE)), int(round((y - 0.5) * _ONE))


def draw_detections(image: np.ndarray, detection: FrameDetection,
                    target_px: tuple[float, float] | None = None) -> np.ndarray:
    """A BGR (H, W, 3) uint8 copy of ``image`` with the detected lights marked.

    Each light gets a circle (green when the detection is "ok", else the status's
    colour), their midpoint a small cross when there are two, ``target_px`` (x, y in
    px) a yellow cross, and the top-left corner the camera and status. For PNG output
    (``softarm arm pose``). Pure, does not block.
    """
    img = np.asarray(image)
    if img.dtype == np.uint8 and img.ndim == 2:
        out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3:
        out = img.copy()
    else:
        raise SoftarmError(f"camera {detection.camera}: expected a uint8 (H, W) or (H, W, 3) "
                           f"image, got {img.dtype} array of shape {img.shape}")
    colour = _COLOURS.get(detection.status, (0, 0, 255))
    for x, y in detection.lights_px:
        cv2.circle(out, _pt(x, y), 6 * _ONE, colour, 1, cv2.LINE_AA, _SHIFT)
    if len(detection.lights_px) == 2:
        (xa, ya), (xb, yb) = detection.lights_px
        mx, my = _pt((xa + xb) / 2.0, (ya + yb) / 2.0)
        r = 3 * _ONE
        cv2.line(out, (mx - r, my), (mx + r, my), colour, 1, cv2.LINE_AA, _SHIFT)
        cv2.line(out, (mx, my - r), (mx, my + r), colour, 1, cv2.LINE_AA, _SHIFT)
    if target_px is not None:
        tx, ty = _pt(float(target_px[0]), float(target_px[1]))
        r = 8 * _ONE
        yellow = (0, 255, 255)
        cv2.line(out, (tx - r, ty), (tx + r, ty), yellow, 1, cv2.LINE_AA, _SHIFT)
        cv2.line(out, (tx, ty - r), (tx, ty + r), yellow, 1, cv2.LINE_AA, _SHIFT)
    label = f"camera {detection.camera}: {detection.status}"
    cv2.putText(out, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
    return out

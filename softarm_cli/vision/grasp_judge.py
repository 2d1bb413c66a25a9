"""Whether a grasp trial succeeded, judged from the camera frames alone (no ground truth).

A real rig has no simulator to ask where the cylinder is: only the two cameras can tell
whether the gripper lifted it. :func:`judge_grasp` takes the frames of three moments of
a `softarm grasp demo` trial: the parked arm's look at the placed cylinder ("placed",
with its :class:`~softarm_cli.vision.cylinder.CylinderFix`), the arm back at the
pre-grasp point with the gripper closed ("lifted", with the lights' midpoint u) and the
same after ``workcell.hold_s`` ("held", with u again). A trial succeeds when the
cylinder is seen in BOTH cameras in every frame and:

1. **it rose with the gripper** by at least ``workcell.success_lift_mm``. In each
   camera, the silhouette's bottom end (the mean of its pixels within
   ``BOTTOM_BAND_PX`` of its lowest one along the image direction of world up) moved,
   placed to held; the placed centre moved by as much in each camera and triangulated
   through both cameras' models (``rise_mm``) must lie that much higher, and at most
   ``SHIFT_MAX_LENGTHS`` of the cylinder's length aside (``shift_mm``), where it stood.
   The bottom end, not the centroid: the closed fingers cut a held cylinder's silhouette
   in two and the wrist hides its top, which moves the centroid by 10 px and more
   (~30 mm), while the cylinder's lower part hangs below the fingers, in view.
   Triangulated, not per camera: in the demo the grasp pushes the cylinder ~20 mm
   aside and tilts it ~7 deg, which moves its bottom end towards one camera or the
   other; seen along the image of world up alone (``rise_px``, reported beside the
   demanded lift's px ``rise_needed_px`` from :func:`lift_px`, ~11-13 px for 50 mm)
   a 77 mm lift read as 50 mm in one camera. The shift bound rejects a triangulation of
   two bottom ends that are not one point moved (a lying cylinder's: 117 mm aside;
   lifted upright ones: 19-30 mm). The same test lifted vs placed tells "not lifted"
   (it never went up) from "grasp slipped" (it went up, then left the fingers);
2. **it stayed between the fingers for the hold**: its centroid relative to the lights'
   midpoint (rigid on the gripper) moved by at most ``workcell.judge_slip_mm`` over the
   hold, lifted vs held, in each camera, that bound converted to px at the held
   cylinder's depth (:func:`px_at_depth`; ~3 px for 10 mm). The fingers cut the
   silhouette the same way in both frames as long as the cylinder sits still in them,
   so the centroid is fair here (on the simulator it reads the true slip within ~15 %);
3. **the table is clear where it stood**: in the held frames, the part of the placed
   silhouette that a cylinder raised by the demanded lift has left (its pixels less
   than ``VACATED_FRACTION`` of the demanded px above its bottom end, grown by a pixel:
   "the vacated part") holds less than ``TABLE_CLEAR_FRACTION`` cylinder-grey pixels.
   A piece lying wholly there (``ON_TABLE_FRACTION`` of it) is left on the table and
   never counts as the lifted cylinder, so something grey left behind fails this test
   rather than the rise.

Silhouettes: pixels with ``workcell.detect_min_grey <= I < vision.threshold`` after a
3x3 opening (the rule of ``vision/cylinder.py``: the lamps and their halos never count),
in 8-connected pieces of at least ``MIN_PIECE_PX``. The cylinder is the union of the
pieces whose centroid lies in a window: where it stood (the placed fix's centre, radius
its length in px) or, in the lifted and held frames, by the fingers (around the lights'
midpoint, radius ``grasp_depth_mm + cylinder_length_mm + cylinder_diameter_mm`` at the
lights' depth: beyond every point of a held cylinder for a lights' offset up to ~100 mm
behind the palm). The union, not the largest piece: the fingers cut a held silhouette
into two pieces of about the same size, and the largest would change from frame to
frame. No elongation test (a cut silhouette may look round). Fewer than
``detect_min_area_px`` pixels, or a piece cut by the frame's edge, is not seen.

Causes, the first that applies (``JUDGE_CAUSES``): "cylinder not seen" (no placed fix);
"not lifted" (seen in both lifted frames, not risen as demanded); "lights lost" (no u at
the lift or after the hold: nothing to measure the slip against); "cylinder not seen"
(in a lifted frame, neither by the fingers nor where it stood: e.g. knocked off its
stand and out of view); "grasp slipped" (gone from a held frame, or slipped beyond the
bound); "not lifted" (held, not risen as demanded); "table not clear".

How it can be fooled. It sees grey silhouettes, not the cylinder. (a) Another grey
object by the fingers that rises with them, or in the hand while the cylinder was taken
away, passes for the cylinder; one left where the cylinder stood, or anywhere below the
gripper within the window, fails the trial (the union's bottom end stays low). Anything
of cylinder grey on the arm would join the silhouette: the simulated arm is darker than
``detect_min_grey``, a real one must be too (or be masked). (b) The bottom end stands
for the whole cylinder: one that tilts far in the grasp, or hangs by its end, moves its
bottom end differently from its centre; a link in front of the lower end in a held
frame makes it look higher (a false rise). (c) Knocked over, the cylinder falls off its
small stand and out of view ("cylinder not seen"); lying where it stood it is "not
lifted". One the fingers pick up lying is judged by a bottom end that does not move as
an upright cylinder's: on the simulator one lifted 34 mm lying triangulated to 78 mm up
but 117 mm aside ("not lifted" thanks to the shift bound only); one lifted lying by the
full lift would be "not lifted" too, a false failure. One picked up leaning passes like
an upright one, while the simulator's ground truth, which wants both pads touching, may
call one lifted and held by one pad and the palm a failure. (d) Dropped
during the hold, it is gone from the held frames or far from the lights ("grasp
slipped"); one that slides and is caught again is judged by its slip against
``judge_slip_mm`` (on the simulator: 25 mm true slip read as 29 mm). A drop after the
held frames were taken, or a creep below the bound (a few px), passes. (e) A grasp
beside it, on air, leaves it standing: no rise, table not clear. (f) The camera model
is the config's: a camera moved after calibration triangulates wrongly and converts mm
to px wrongly, and the lift and the slip bound with it.

Pixel convention as ``vision.lights``. Pure: no I/O, no clock. Nothing here blocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from softarm_cli.config import CameraConfig
from softarm_cli.geometry import camera_axes, project_pinhole
from softarm_cli.vision.cylinder import CylinderFix, triangulate

JUDGE_CAUSES = ("cylinder not seen", "not lifted", "lights lost", "grasp slipped",
                "table not clear")
# a risen centre this far aside (x the cylinder's length) is not the standing cylinder lifted
# (measured: 19-30 mm for lifted ones in the demo, 117 mm for a lying cylinder's bottom end)
SHIFT_MAX_LENGTHS = 0.5
BOTTOM_BAND_PX = 2.0  # the bottom end: mean of the pixels within this of the lowest one
MIN_PIECE_PX = 6  # a piece of a cut silhouette counts from this many px (after the opening)
VACATED_FRACTION = 0.5  # a cylinder lifted as demanded has left this much of that lift's px
TABLE_CLEAR_FRACTION = 0.1  # the vacated part of the placed silhouette may hold this much grey
ON_TABLE_FRACTION = 0.9  # a piece with this much of it in the vacated part is left on the table
_OPEN = np.ones((3, 3), np.uint8)
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class GraspJudgement:
    """The cameras' verdict on one grasp trial (px per camera: (camera 1, camera 2))."""

    success: bool
    cause: str  # "" when success, else one of JUDGE_CAUSES
    rise_mm: float  # triangulated centre rise, held vs placed, mm (NaN when not seen)
    rise_px: tuple[float, float]  # bottom end's rise, held vs placed, along image up (shown)
    rise_needed_px: tuple[float, float]  # success_lift_mm straight up, px, at the placed centre
    slip_px: tuple[float, float]  # centroid relative to the lights' midpoint, over the hold
    slip_bound_px: tuple[float, float]  # workcell.judge_slip_mm in px at the cylinder's depth
    slip_mm: float  # the larger camera's slip, mm at the cylinder's depth (NaN when unknown)
    table_clear: tuple[bool, bool]  # per camera, in the held frames
    shift_mm: float = math.nan  # horizontal move of the triangulated centre, held vs placed
    lifted_rise_mm: float = math.nan  # as rise_mm, lifted vs placed
    lifted_shift_mm: float = math.nan  # as shift_mm, lifted vs placed


@dataclass(frozen=True)
class _Silhouette:
    centre_px: np.ndarray  # (2,) centroid of the union of the pieces
    bottom_px: np.ndarray  # (2,) the bottom end (module docstring)
    mask: np.ndarray  # bool (H, W): the union


# ----------------------------------------------------------------------------- camera model
def _focal_px(cam: CameraConfig) -> float:
    return 0.5 * cam.height_px / math.tan(math.radians(cam.fovy_deg) / 2)


def px_at_depth(cam: CameraConfig, point_mm, length_mm: float) -> float:
    """``length_mm`` seen face-on at ``point_mm``'s depth in ``cam``, px: f * length / depth,
    depth along the line of sight (mm; the point must be in front of the camera)."""
    axes = camera_axes(cam.position_mm, cam.look_at_mm)
    depth = float((np.asarray(point_mm, float) - np.asarray(cam.position_mm, float)) @ axes.forward)
    return _focal_px(cam) * length_mm / depth


def lift_px(cam: CameraConfig, centre_mm, lift_mm: float) -> tuple[np.ndarray, float]:
    """The image of a lift by ``lift_mm`` straight up from ``centre_mm`` in ``cam``: the unit
    image direction of world up there (2,) and the lift's length, px (both points projected
    through the pinhole model)."""
    c = np.asarray(centre_mm, dtype=float)
    a, b = project_pinhole(np.array([c, c + lift_mm * _UP]), cam.position_mm,
                           camera_axes(cam.position_mm, cam.look_at_mm), cam.fovy_deg,
                           cam.width_px, cam.height_px)
    d = b - a
    n = float(np.linalg.norm(d))
    return d / n, n


# ----------------------------------------------------------------------------- silhouettes
def _grey(image: np.ndarray, min_grey: int, max_grey: int) -> np.ndarray:
    mask = ((image >= min_grey) & (image < max_grey)).astype(np.uint8)
    return cv2.morphologyEx(mask, cv2.MORPH_OPEN, _OPEN)


def _silhouette(image: np.ndarray, min_grey: int, max_grey: int, min_area_px: int, up,
                windows, table: np.ndarray | None = None) -> _Silhouette | None:
    """The union of grey pieces whose centroid is within one of ``windows`` ((centre px,
    radius px) pairs), less those lying (``ON_TABLE_FRACTION`` of their pixels) in the
    bool mask ``table``; None when it is smaller than ``min_area_px`` or a piece of it
    touches the frame's edge."""
    grey = _grey(image, min_grey, max_grey)
    n, labels, stats, cents = cv2.connectedComponentsWithStats(grey, connectivity=8)
    keep = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= MIN_PIECE_PX
            and any(np.linalg.norm(cents[k] + 0.5 - np.asarray(c, dtype=float)) <= r
                    for c, r in windows)]
    if table is not None:
        on = np.bincount(labels[table], minlength=n)
        keep = [k for k in keep if on[k] < ON_TABLE_FRACTION * stats[k, cv2.CC_STAT_AREA]]
    if not keep:
        return None
    hh, ww = image.shape
    for k in keep:
        x0, y0, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                                    cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
        if x0 == 0 or y0 == 0 or x0 + w >= ww or y0 + h >= hh:
            return None  # cut by the frame: neither its centroid nor its bottom is known
    mask = np.isin(labels, keep)
    ys, xs = np.nonzero(mask)
    if len(xs) < min_area_px:
        return None
    pts = np.stack([xs + 0.5, ys + 0.5], axis=1)
    s = pts @ np.asarray(up, dtype=float)  # height along image up, px
    low = s <= s.min() + BOTTOM_BAND_PX
    return _Silhouette(pts.mean(axis=0), pts[low].mean(axis=0), mask)


def _vacated(placed: _Silhouette, up, rise_px: float) -> np.ndarray:
    """The placed silhouette's pixels less than ``rise_px`` above its bottom end, grown by
    one pixel (bool mask): what a cylinder raised by ``rise_px`` has left."""
    h, w = placed.mask.shape
    yy, xx = np.mgrid[:h, :w]
    s = (xx + 0.5) * up[0] + (yy + 0.5) * up[1]
    band = (placed.mask & (s < float(placed.bottom_px @ up) + rise_px)).astype(np.uint8)
    return cv2.dilate(band, _OPEN).astype(bool)


# ----------------------------------------------------------------------------- the judgement
def judge_grasp(placed_images, placed_fix: CylinderFix, lifted_images, lifted_lights_u,
                held_images, held_lights_u, cameras, workcell_cfg, threshold: int
                ) -> GraspJudgement:
    """Judge one grasp trial from its frames (see the module docstring).

    ``*_images``: (camera 1, camera 2) monochrome uint8 (H, W) frames; ``placed_fix``: the
    cylinder found in the placed frames (``locate_cylinder``); ``*_lights_u``: the lights'
    midpoint (x1, y1, x2, y2) px in the lifted and held frames, None when the lights were
    lost; ``cameras``: (camera1, camera2) CameraConfig; ``workcell_cfg``: the
    WorkcellConfig; ``threshold``: ``vision.threshold`` (the lights' grey level)."""
    w = workcell_cfg
    cams = tuple(cameras)
    nan2 = (math.nan, math.nan)
    out = dict(rise_mm=math.nan, rise_px=nan2, rise_needed_px=nan2, slip_px=nan2,
               slip_bound_px=nan2, slip_mm=math.nan, table_clear=(False, False),
               shift_mm=math.nan, lifted_rise_mm=math.nan, lifted_shift_mm=math.nan)

    def verdict(cause: str) -> GraspJudgement:
        return GraspJudgement(success=cause == "", cause=cause, **out)

    if not placed_fix.ok:
        return verdict("cylinder not seen")
    c0 = np.asarray(placed_fix.centre_mm, dtype=float)
    lifts = [lift_px(cam, c0, w.success_lift_mm) for cam in cams]
    ups = [u for u, _ in lifts]
    out["rise_needed_px"] = tuple(n for _, n in lifts)
    args = (w.detect_min_grey, threshold, w.detect_min_area_px)
    stood = [(s.centre_px, s.length_px) for s in placed_fix.sightings]  # where it stood
    placed = [_silhouette(img, *args, up, [win]) for img, up, win in zip(placed_images, ups, stood)]
    if any(p is None for p in placed):
        return verdict("cylinder not seen")

    vacated = [_vacated(p, up, VACATED_FRACTION * need)
               for p, up, (_, need) in zip(placed, ups, lifts)]

    def find(images, lights_u) -> list[_Silhouette | None]:
        """The cylinder by the fingers (around the lights' midpoint) or where it stood (but
        not what lies wholly in the part of its place that it must have left)."""
        windows = [[win] for win in stood]
        if lights_u is not None:
            u = np.asarray(lights_u, dtype=float).reshape(2, 2)
            at, _ = triangulate(u, cams)
            reach = w.grasp_depth_mm + w.cylinder_length_mm + w.cylinder_diameter_mm
            for i, cam in enumerate(cams):
                windows[i].append((u[i], px_at_depth(cam, at, reach)))
        return [_silhouette(img, *args, up, win, vac)
                for img, up, win, vac in zip(images, ups, windows, vacated)]

    def moved(sils) -> tuple[float, float, np.ndarray]:
        """The placed centre moved in each camera as the bottom end did, triangulated: its
        rise and its horizontal shift (mm), and where it is (mm)."""
        est = [np.asarray(s.centre_px) + h.bottom_px - p.bottom_px
               for s, h, p in zip(placed_fix.sightings, sils, placed)]
        c, _ = triangulate(est, cams)
        return float(c[2] - c0[2]), float(np.hypot(*(c[:2] - c0[:2]))), c

    def low(rise_mm: float, shift_mm: float) -> bool:
        return rise_mm < w.success_lift_mm or shift_mm > SHIFT_MAX_LENGTHS * w.cylinder_length_mm

    lifted, held = find(lifted_images, lifted_lights_u), find(held_images, held_lights_u)
    # the table where it stood, in the held frames: the part a lifted cylinder has left
    clear = []
    for img, region in zip(held_images, vacated):
        grey = _grey(img, w.detect_min_grey, threshold).astype(bool)
        clear.append(bool(np.count_nonzero(grey & region)
                          < TABLE_CLEAR_FRACTION * max(np.count_nonzero(region), 1)))
    out["table_clear"] = tuple(clear)
    c1 = c0
    if all(h is not None for h in held):
        out["rise_px"] = tuple(float((h.bottom_px - p.bottom_px) @ up)
                               for h, p, up in zip(held, placed, ups))
        out["rise_mm"], out["shift_mm"], c1 = moved(held)
    if all(s is not None for s in lifted):
        out["lifted_rise_mm"], out["lifted_shift_mm"], _ = moved(lifted)
        if low(out["lifted_rise_mm"], out["lifted_shift_mm"]):
            return verdict("not lifted")  # seen, but never went up with the gripper
    if lifted_lights_u is None or held_lights_u is None:
        return verdict("lights lost")
    if any(s is None for s in lifted):
        return verdict("cylinder not seen")  # neither by the fingers nor where it stood
    if any(h is None for h in held):
        return verdict("grasp slipped")  # it went up and is nowhere to be seen now
    ul = np.asarray(lifted_lights_u, dtype=float).reshape(2, 2)
    uh = np.asarray(held_lights_u, dtype=float).reshape(2, 2)
    slips = [float(np.linalg.norm((h.centre_px - uh[i]) - (s.centre_px - ul[i])))
             for i, (s, h) in enumerate(zip(lifted, held))]
    scale = [px_at_depth(cam, c1, 1.0) for cam in cams]  # px per mm at the cylinder
    out["slip_px"] = tuple(slips)
    out["slip_bound_px"] = tuple(w.judge_slip_mm * k for k in scale)
    out["slip_mm"] = max(sl / k for sl, k in zip(slips, scale))
    if any(sl > b for sl, b in zip(slips, out["slip_bound_px"])):
        return verdict("grasp slipped")
    if low(out["rise_mm"], out["shift_mm"]):
        return verdict("not lifted")
    if not all(clear):
        return verdict("table not clear")
    return verdict("")

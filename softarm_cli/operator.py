"""A person as the grasp demo's workcell on a real rig (`softarm grasp demo --arm serial`).

On a real rig nobody knows where the cylinder stands: a person puts it down, trial by
trial, and takes it out of the gripper after the hold. :class:`OperatorWorkcell`
implements the ``Workcell`` protocol (arm/protocol.py) by asking them, on the terminal:

- ``place``: a picture of what both cameras see now (one character per 10 x 20 px:
  ``#`` the cylinder's grey, ``*`` a lamp, ``.`` inside the learned workspace, ``+``
  its edge), and the request to stand the cylinder upright on its stand with its middle
  inside the marked region in both cameras, to step back, and to press Enter. The
  region is where the learned networks can grasp: for every neuron of the position
  map (a place the lights went during training, triangulated from its two cameras'
  weights) the cylinder's middle when the lights are at the pre-grasp point above it
  (the demo's plan, sessions/demo.py, run backwards). When the cameras could not use
  the last placement, the reason comes first;
- ``remove``: after the hold, to take hold of the cylinder in the closed gripper and
  press Enter; the gripper opens after Enter, so it never falls from height;
- ``disturb("knock")``: to knock the cylinder over (for checking the cameras' judgement).

Every prompt goes to stderr and is answered on stdin: Enter goes on, ``q`` (or the end of
input) stops the demo after the trials already made (``Stopped``: recorded, exit 0), as
does Ctrl-C followed by Enter. Nothing here judges a grasp: the cameras do
(vision/grasp_judge.py). ``truth``: a workcell that knows the cylinder's pose (the
emulator's control channel) checks the cameras; None on a real rig.

Blocks on the person.
"""

from __future__ import annotations

import math
from typing import Callable

import cv2
import numpy as np

from softarm_cli.arm.protocol import Arm, CylinderPose, Placement, Workcell
from softarm_cli.config import Config
from softarm_cli.geometry import camera_axes, project_pinhole
from softarm_cli.sessions.experiment import Stopped
from softarm_cli.vision.cylinder import triangulate

CELL_PX = (10, 20)  # one character of the picture: this many px wide and high
Ask = Callable[[str], str]  # shows a prompt, returns the line the person typed


def workspace_px(cfg: Config, neurons_px: np.ndarray) -> list[np.ndarray]:
    """Per camera, the convex hull (px, (K, 2)) of where the cylinder's middle may stand
    for the learned networks to grasp it (module docstring); empty arrays when no
    neuron gives one."""
    from softarm_cli.sessions.demo import approach_direction

    w = cfg.workcell
    up = np.array([0.0, 0.0, 1.0])
    lever = cfg.lights.offset_mm + w.grasp_depth_mm
    centres = []
    for u in np.asarray(neurons_px, dtype=float):
        lights, _ = triangulate((u[:2], u[2:]), (cfg.camera1, cfg.camera2))
        grasp = lights - w.descent_mm * up
        g = approach_direction(grasp, cfg)
        if g is None:
            continue
        centres.append(grasp + lever * g - (0.5 * w.cylinder_length_mm - w.grasp_below_top_mm) * up)
    hulls = []
    for cam in (cfg.camera1, cfg.camera2):
        if len(centres) < 3:
            hulls.append(np.zeros((0, 2)))
            continue
        px = project_pinhole(np.asarray(centres), cam.position_mm,
                             camera_axes(cam.position_mm, cam.look_at_mm), cam.fovy_deg,
                             cam.width_px, cam.height_px)
        hulls.append(cv2.convexHull(px.astype(np.float32)).reshape(-1, 2))
    return hulls


def picture(images, hulls, cfg: Config) -> str:
    """Both camera frames side by side as text (module docstring's characters)."""
    w = cfg.workcell
    cw, ch = CELL_PX
    blocks = []
    for k, img in enumerate(images):
        h, wd = img.shape
        rows, cols = h // ch, wd // cw
        grey = (img >= w.detect_min_grey) & (img < cfg.vision.threshold)
        bright = img >= cfg.vision.threshold
        hull = hulls[k] if k < len(hulls) else np.zeros((0, 2))
        lines = [f"camera {k + 1}".ljust(cols)]
        for r in range(rows):
            line = []
            for c in range(cols):
                cell = (slice(r * ch, (r + 1) * ch), slice(c * cw, (c + 1) * cw))
                centre = (float((c + 0.5) * cw), float((r + 0.5) * ch))
                inside = (len(hull) >= 3 and cv2.pointPolygonTest(
                    hull.astype(np.float32), centre, True))
                if bright[cell].any():
                    line.append("*")
                elif grey[cell].mean() > 0.25:
                    line.append("#")
                elif len(hull) >= 3 and abs(inside) <= 0.5 * ch:
                    line.append("+")
                elif len(hull) >= 3 and inside > 0:
                    line.append(".")
                else:
                    line.append(" ")
            lines.append("".join(line))
        blocks.append(lines)
    width = max(len(b[0]) for b in blocks)
    out = []
    for row in zip(*blocks):
        out.append(" | ".join(part.ljust(width) for part in row).rstrip())
    return "\n".join(out)


class OperatorWorkcell:
    """The ``Workcell`` of a person at the rig (module docstring). ``ask`` shows a prompt
    and returns the answer; ``stop()`` is the run's stop flag (Ctrl-C); ``neurons_px``
    the position map's weights (N, 4) px, for the learned workspace."""

    def __init__(self, arm: Arm, cfg: Config, ask: Ask, neurons_px,
                 truth: Workcell | None = None, stop: Callable[[], bool] = lambda: False) -> None:
        self.arm, self.cfg, self._ask = arm, cfg, ask
        self.truth, self.stop = truth, stop
        self.hulls = workspace_px(cfg, neurons_px)
        self.trial = 0

    def _prompt(self, text: str) -> None:
        answer = self._ask(text)
        if answer is None or answer.strip().lower() in ("q", "quit") or self.stop():
            raise Stopped()

    def place(self, seed: int, reachable: bool = True, again: str = "") -> Placement:
        frames = self.arm.capture()
        head = (f"the cameras could not use that placement: {again}. Move the cylinder."
                if again else "Put the cylinder down for the next trial.")
        where = ("upright on its stand, its middle inside the region marked . and + in BOTH "
                 "cameras (where the learned networks can grasp it)" if reachable else
                 "upright, OUT of the arm's reach but in view of both cameras (the failure "
                 "path)")
        self._prompt(f"{picture(frames.images, self.hulls, self.cfg)}\n{head} Stand it "
                     f"{where}; # is what the cameras see of it now. Step back from the arm, "
                     "then press Enter (q and Enter stops the demo).")
        pose = self.cylinder_pose()
        if pose is None:
            return Placement(None, None, math.nan, reachable)
        tilt = math.degrees(math.acos(min(1.0, abs(pose.axis[2]))))
        return Placement(pose.centre_mm, pose.axis, tilt, reachable)

    def remove(self) -> None:
        self._prompt("The gripper holds the cylinder up. Take hold of it, then press Enter: "
                     "the gripper opens after Enter (it never drops it from height), and you "
                     "take it away.")

    def disturb(self, mishap: str) -> None:
        if mishap != "knock":
            raise ValueError(f"no mishap {mishap!r}; allowed: knock")
        self._prompt("Knock the cylinder over where it stands (checking the cameras' "
                     "judgement of a failed grasp), step back, then press Enter.")

    def cylinder_pose(self) -> CylinderPose | None:
        return None if self.truth is None else self.truth.cylinder_pose()

    def pads_touching(self) -> tuple[bool, bool] | None:
        return None if self.truth is None else self.truth.pads_touching()

    def close(self) -> None:
        if self.truth is not None:
            self.truth.close()

"""The session's side of the arm: command, settle, look, and say so in events.

An :class:`Observer` is what every session (train, evaluate, pose, grasp) drives the
arm through. It commands pressures (``send``, ``send_joints``), waits for the arm to
settle, captures both cameras and has vision find the lights (``look``), and emits
each of these as events stamped with the step and move counters it keeps (``move``
is the index of the next observation). Vision's result is recorded as the event
vocabulary's ``LightDetection``; vision itself knows nothing of events. Nothing here
knows which backend it drives. Every call blocks on the arm.

Lost lights are counted here, once for every session: an observation whose lights
were not both seen in both cameras is put down to one cause (:func:`loss_cause`) under
its purpose ("target", "coarse", "fine", ...), and a session takes the counts into its
step summary (:meth:`Observer.take_lost`).
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Sequence

import numpy as np

from softarm_cli.arm.limits import clamp_pressures, pressure_limits
from softarm_cli.arm.protocol import Arm, Frames, GroundTruth
from softarm_cli.config import Config, pressure_step_psi
from softarm_cli.record.events import (
    Event,
    EventSink,
    GroundTruthEvent,
    LightDetection,
    Note,
    Observation,
    PressureCommandEvent,
)
from softarm_cli.sessions.timing import NO_TIMING, StageTimer
from softarm_cli.vision.lights import FrameDetection, Sighting, locate

# Why the lights of an observation were not both seen in both cameras.
LOSS_CAUSES = ("out_of_frame", "hidden_or_faint", "merged", "extra")


def loss_cause(sighting: Sighting, truth: GroundTruth | None,
               image_sizes_px: Sequence[tuple[int, int]]) -> str | None:
    """Why ``sighting`` lacks a light (None: both were seen in both cameras), one of
    LOSS_CAUSES. The first camera that failed decides: "out_of_frame" when the ground
    truth puts one of its lights outside that camera's image ((width, height) px) or
    so near its edge that the light's disc touches it (vision drops a light cut by the
    edge; the disc's radius is taken from the largest light seen in either camera),
    else vision's status: "missing" (in the frame yet hidden by the arm, or too faint or
    too small to be found) -> "hidden_or_faint", "merged", "extra". Without ground truth
    (a real arm) a light off the frame cannot be told from a hidden one and counts as
    "hidden_or_faint". Pure."""
    if sighting.ok:
        return None
    areas = [a for d in sighting.detections for a in d.areas_px]
    edge = math.sqrt(max(areas) / math.pi) + 1.0 if areas else 1.0  # px
    for det in sighting.detections:
        if det.status == "ok":
            continue
        if truth is not None and len(truth.lights_px) >= 2 * det.camera:
            w, h = image_sizes_px[det.camera - 1]
            px = truth.lights_px[2 * (det.camera - 1):2 * det.camera]
            if not all(edge <= x <= w - edge and edge <= y <= h - edge for x, y in px):
                return "out_of_frame"
        return "hidden_or_faint" if det.status == "missing" else det.status
    return "hidden_or_faint"  # both "ok", yet the lights coincide: one hides the other


def _light_detection(d: FrameDetection) -> LightDetection:
    """The recorded form (record/events.py) of one camera's detection (vision/lights.py)."""
    return LightDetection(camera=d.camera, status=d.status, lights_px=d.lights_px,
                          areas_px=d.areas_px)


class Observer:
    """Commands and observations of one session; owns the step and move counters.

    ``commanded`` is the last command sent (5 joints, psi); ``last_truth`` the ground
    truth at the last observation (None on an arm without one). ``timer`` is told
    the stages (arm, vision, events) of every call."""

    def __init__(self, arm: Arm, cfg: Config, sink: EventSink,
                 timer: StageTimer = NO_TIMING) -> None:
        self.arm = arm
        self.cfg = cfg
        self.sink = sink
        self.timer = timer
        self.step = 0
        self.move = 0
        self.commanded = tuple(float(p) for p in cfg.arm.home_pressure_psi)
        self.last_truth: GroundTruth | None = None
        self.last_frames: Frames | None = None  # both frames of the last observation
        self.lost: Counter[tuple[str, str]] = Counter()  # (purpose, cause) -> observations
        self._sizes = ((cfg.camera1.width_px, cfg.camera1.height_px),
                       (cfg.camera2.width_px, cfg.camera2.height_px))

    def take_lost(self) -> Counter[tuple[str, str]]:
        """The lost-light counts since the last call, (purpose, cause) -> observations;
        resets them."""
        lost, self.lost = self.lost, Counter()
        return lost

    def emit(self, event: Event) -> None:
        """Hand one event to the sink (blocks while the sink writes)."""
        with self.timer("events"):
            self.sink.emit(event)

    def note(self, text: str, level: str = "warning") -> None:
        self.emit(Note(self.step, self.move, self.arm.now(), level, text))

    def send(self, pressures_psi: Sequence[float]) -> tuple[float, ...]:
        """Command all five joints (psi, clipped to each tube's allowed range); returns
        what was sent."""
        with self.timer("arm"):
            cmd = self.arm.command(clamp_pressures(self.cfg.arm, pressures_psi))
        self.commanded = tuple(cmd.pressures_psi)
        self.emit(PressureCommandEvent(self.step, self.move, cmd.t_s,
                                       tuple(cmd.pressures_psi), tuple(cmd.counts)))
        return self.commanded

    def commanded_joints(self, joints: Sequence[int]) -> np.ndarray:
        """The last commanded pressures of ``joints`` (0-based indices), psi."""
        return np.asarray([self.commanded[j] for j in joints])

    def send_joints(self, joints: Sequence[int], pressures_psi: Sequence[float]) -> np.ndarray:
        """Command ``joints`` (0-based) to ``pressures_psi``; the other joints keep what
        they had. Returns what was sent to ``joints``, psi."""
        full = list(self.commanded)
        for j, p in zip(joints, pressures_psi, strict=True):
            full[j] = float(p)
        sent = self.send(full)
        return np.asarray([sent[j] for j in joints])

    def approach(self, joints: Sequence[int], pressures_psi: Sequence[float], below_psi: float,
                 hold_s: float, every_joint: bool) -> np.ndarray:
        """Command ``joints`` to ``pressures_psi`` from below (blocks for ``hold_s`` of arm
        time): first ``below_psi`` under the new pressure for every joint (``every_joint``)
        or for the joints whose pressure falls, held ``hold_s``, then the new pressures.
        Both commands are recorded. With ``below_psi`` 0 this is :meth:`send_joints`.
        Returns what the second command sent to ``joints``, psi."""
        # the dip is below what the arm will be sent: a request past a tube's limit is
        # clipped there first (arm/limits.py), else the dip would end short of below_psi
        lo, hi = pressure_limits(self.cfg.arm)
        idx = list(joints)
        new = np.clip(np.asarray(pressures_psi, dtype=float), lo[idx], hi[idx])
        if below_psi > 0.0:
            old = self.commanded_joints(joints)
            # falls once quantised to the command step, as the arm rounds it (arm.pressure_bits)
            lsb = pressure_step_psi(self.cfg)
            dip = every_joint | (np.rint(new / lsb) < np.rint(old / lsb))
            if np.any(dip):
                self.send_joints(joints, np.where(dip, new - below_psi, new))
                self.rest(hold_s)
        return self.send_joints(joints, new)

    def settle(self) -> None:
        """Block until the arm has settled (no observation)."""
        with self.timer("arm"):
            self.arm.settle()

    def rest(self, seconds: float) -> None:
        """Hold the present pressures for ``seconds`` of the arm's clock (blocks)."""
        with self.timer("arm"):
            self.arm.rest(seconds)

    def look(self, purpose: str) -> Sighting:
        """Block until settled, capture both cameras, find the lights; emit the Observation
        (and the ground truth, when the arm has one) and return vision's Sighting."""
        with self.timer("arm"):
            settle = self.arm.settle()
            frames = self.arm.capture()
        self.last_frames = frames
        with self.timer("vision"):
            sighting = locate(frames, self.cfg.vision)
        self.emit(Observation(
            step=self.step, move=self.move, t_s=frames.t_s, purpose=purpose,
            frames=tuple(frames.images),
            detections=tuple(map(_light_detection, sighting.detections)),
            u=sighting.u, orientation=sighting.orientation,
            settled=settle.settled, settle_s=settle.duration_s))
        with self.timer("arm"):
            truth = self.arm.ground_truth()
        self.last_truth = truth
        if truth is not None:
            self.emit(GroundTruthEvent(
                self.step, self.move, truth.t_s, tuple(truth.joint_angles_deg),
                tuple(truth.tube_temperature_c), tuple(tuple(p) for p in truth.lights_mm),
                tuple(truth.gripper_mm), tuple(tuple(p) for p in truth.joint_positions_mm),
                truth.source, tuple(truth.measured_pressures_psi)))
        if not settle.settled:
            self.note(f"{purpose}: the arm had not settled after {settle.duration_s:.1f} s "
                      f"(fastest joint {settle.residual_speed_deg_s:.2f} deg/s); observed anyway")
        if not sighting.ok:
            self.lost[purpose, loss_cause(sighting, truth, self._sizes)] += 1
            self.note(f"{purpose}: lights not found ({sighting.reason})")
        self.move += 1
        return sighting

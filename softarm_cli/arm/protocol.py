"""The one ``Arm`` protocol every backend implements and every session depends on.

Pressures are tube-1 pressures in psi, one per joint (joint 1 = shoulder .. joint 5 =
wrist roll); the other tube of each joint gets ``total - p``. Times are seconds on the
arm's own clock (simulated time for the simulator, wall time for hardware). Images
are monochrome ``uint8`` arrays of shape (height, width), one per camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class PressureCommand:
    """What was actually sent: pressures after quantisation to the drive's resolution."""

    t_s: float
    pressures_psi: tuple[float, ...]  # tube-1 pressure per joint, quantised
    counts: tuple[int, ...]  # the integer command per joint (0 .. 2**bits - 1)


@dataclass(frozen=True)
class SettleResult:
    """Outcome of waiting for the arm to come to rest."""

    settled: bool  # False: the timeout ran out first
    duration_s: float  # time waited, arm clock
    residual_speed_deg_s: float  # fastest joint at the end


@dataclass(frozen=True)
class Frames:
    """Both camera frames taken at one instant."""

    t_s: float
    images: tuple[np.ndarray, ...]  # (camera 1, camera 2), uint8 (H, W)


@dataclass(frozen=True)
class GroundTruth:
    """The arm's own state (the simulator's, or what a real arm's sensors report: see
    ``source``). Never shown to the controller; recorded for analysis."""

    t_s: float
    joint_angles_deg: tuple[float, ...]  # 5 joints
    tube_temperature_c: tuple[float, ...]  # 5 joints (both tubes of a joint share one)
    lights_mm: tuple[tuple[float, float, float], ...]  # world position of the two lights
    lights_px: tuple[tuple[float, float], ...]  # projection: cam1 light1, cam1 light2, cam2 l1, cam2 l2
    gripper_mm: tuple[float, float, float]  # midpoint of the two lights, world frame
    joint_positions_mm: tuple[tuple[float, float, float], ...] = ()  # mount, joints 2-4, roll
    # "simulator": the simulator's own state; "encoders": a real arm's encoders and
    # measured tube pressures, with lights, gripper and chain from forward kinematics
    source: str = "simulator"
    measured_pressures_psi: tuple[float, ...] = ()  # tube 1 per joint as measured, psi


@runtime_checkable
class Arm(Protocol):
    """A SoftArm, simulated or real. Calls block on the arm's clock, never on wall time
    for the simulator."""

    n_joints: int  # 5
    pressure_max_psi: float

    def command(self, pressures_psi: Sequence[float]) -> PressureCommand:
        """Set the tube-1 pressure of every joint (psi); returns at once with what was sent.

        Raises ArmError for a wrong number of joints or a value outside 0..total."""
        ...

    def set_gripper(self, closed: bool) -> None:
        """Open or close the gripper's two fingers."""
        ...

    def settle(self) -> SettleResult:
        """Block until every joint is at rest (settle criterion) or the timeout runs out."""
        ...

    def capture(self) -> Frames:
        """Take one frame from each camera (blocks for the exposure/render)."""
        ...

    def rest(self, duration_s: float) -> None:
        """Hold the present pressures for ``duration_s`` seconds (the rubber creeps and cools)."""
        ...

    def now(self) -> float:
        """The arm's clock, s."""
        ...

    def ground_truth(self) -> GroundTruth | None:
        """Joint angles, temperatures and light positions where the backend knows them."""
        ...

    @property
    def last_command(self) -> PressureCommand | None:
        """The last pressure command sent (None before the first)."""
        ...

    def safe_stop(self) -> None:
        """Leave the arm in its safe state (home pressures; the gripper as it is: an open
        one confirmed open, a closed one kept closed, since it may hold an object that
        must not fall from height; docs/real-arm.md). Never raises."""
        ...

    def close(self) -> None:
        """Safe-stop and release the device or simulator."""
        ...


@dataclass(frozen=True)
class Placement:
    """Where a workcell put the object for a trial (ground truth, recorded only). A
    person on a real rig tells nothing: ``centre_mm`` and ``axis`` are then None and only
    the cameras know where it stands."""

    centre_mm: tuple[float, float, float] | None  # world frame
    axis: tuple[float, float, float] | None  # unit vector along the cylinder's axis, upwards
    tilt_deg: float  # lean of the axis from the vertical, sideways to the arm's reach (NaN: unknown)
    reachable: bool  # False: put deliberately out of the arm's reach


@dataclass(frozen=True)
class CylinderPose:
    """The object's pose as the workcell knows it (the simulator's state): recorded for
    analysis and for checking the cameras' judgement of a grasp, never shown to the
    controller and never used to judge."""

    t_s: float
    centre_mm: tuple[float, float, float]
    axis: tuple[float, float, float]  # unit


MISHAPS = ("knock",)  # what Workcell.disturb can do to the object


@runtime_checkable
class Workcell(Protocol):
    """The scene around the arm for the grasp demo: an object to grasp, put down and
    taken away by someone (the simulator, the emulator's control channel, or a person
    at the prompts). Its ground truth, where it has one, only checks the cameras'
    judgement. Implementations: ``arm/sim/workcell.py`` (in the simulator),
    ``arm/serial/workcell.py`` (the emulator's control channel), ``operator.py`` (a
    person). All calls block until the object rests or the person confirms."""

    def place(self, seed: int, reachable: bool = True, again: str = "") -> Placement:
        """Put the object somewhere new (``seed`` chooses where, where the workcell
        chooses); blocks until it rests. ``again``: why the last placement of this trial
        could not be used (a person is told; a simulator just draws anew)."""
        ...

    def remove(self) -> None:
        """Take the object out of the closed gripper after the hold (before the gripper
        opens, so nothing is dropped from height), or off its stand; blocks until done."""
        ...

    def disturb(self, mishap: str) -> None:
        """A deliberate mishap for checking the cameras' judgement (``MISHAPS``:
        "knock" knocks the standing object over); blocks until it rests."""
        ...

    def cylinder_pose(self) -> CylinderPose | None:
        """The object's pose now (ground truth); None where nobody knows it."""
        ...

    def pads_touching(self) -> tuple[bool, bool] | None:
        """Whether each finger pad touches the object now; None where nobody knows."""
        ...

    def close(self) -> None:
        """Release whatever the workcell holds (a probe arm, a device)."""
        ...

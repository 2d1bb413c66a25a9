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
        """Leave the arm in its safe state (home pressures, gripper open). Never raises."""
        ...

    def close(self) -> None:
        """Safe-stop and release the device or simulator."""
        ...


@dataclass(frozen=True)
class Placement:
    """Where a workcell put the object for a trial (ground truth, recorded only)."""

    centre_mm: tuple[float, float, float]  # world frame
    axis: tuple[float, float, float]  # unit vector along the cylinder's axis, upwards
    tilt_deg: float  # lean of the axis from the vertical, sideways to the arm's reach
    reachable: bool  # False: put deliberately out of the arm's reach


@dataclass(frozen=True)
class CylinderPose:
    """The object's pose as the workcell knows it (the simulator's state): recorded for
    analysis and for judging a grasp, never shown to the controller."""

    t_s: float
    centre_mm: tuple[float, float, float]
    axis: tuple[float, float, float]  # unit


@runtime_checkable
class Workcell(Protocol):
    """The scene around the arm for the grasp demo: an object to grasp and the means to
    judge a grasp. The simulator's implementation is ``arm/sim/workcell.py``; a real
    arm has none yet (``arm/factory.make_workcell`` says so)."""

    def place(self, seed: int, reachable: bool = True) -> Placement:
        """Put the object somewhere new (``seed`` chooses where); blocks until it rests."""
        ...

    def cylinder_pose(self) -> CylinderPose:
        """The object's pose now (ground truth)."""
        ...

    def pads_touching(self) -> tuple[bool, bool]:
        """Whether each finger pad touches the object now."""
        ...

    def close(self) -> None:
        """Release whatever the workcell holds (a probe arm, a device)."""
        ...

"""The one event vocabulary. Sessions emit these; the MCAP recorder and the Rerun view
are sinks of them; replay reads them back into the same types.

Every event carries ``step`` (learning step, from 0), ``move`` (index of the
observation in the run, from 0, increasing over the whole run) and ``t_s`` (the
arm's clock, s). Pixels are image pixels of the 565x350 cameras; u is (x1, y1, x2,
y2), the lights' midpoint in camera 1 and camera 2.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Target:
    """A new target: the arm was sent to random pressures and its lights observed there."""

    step: int
    move: int
    t_s: float
    pressures_psi: tuple[float, ...]  # the target's pressures (joints 1-3; 1-5 for a grasp target); never used for learning
    u: tuple[float, ...]  # 4 px
    orientation: tuple[float, ...]  # unit 4-vector between the lights


@dataclass(frozen=True)
class Move:
    """One move towards the target and what was observed after it."""

    step: int
    move: int
    t_s: float
    kind: str  # "coarse", "fine" or "extra"
    index: int  # 0 for the coarse move, 1.. for fine and extra moves of this target
    pressures_psi: tuple[float, ...]  # commanded (joints 1-3; 1-5 for a grasp move)
    dp_psi: tuple[float, ...]  # change from the previous command (the same joints)
    u: tuple[float, ...]  # observed position v after the move, 4 px
    error_px: float  # max-norm |u_target - v|, px
    error_euclid_px: float  # Euclidean |u_target - v|, px
    tolerance_px: float  # tol(t) of eq. (13)
    reached: bool  # error_px <= tolerance_px (and the orientation's, for a grasp move)
    # grasp moves only (None for position moves): the orientation after the move
    orientation: tuple[float, ...] | None = None  # unit 4-vector between the lights
    orientation_error_px: float | None = None  # see sessions/grasp.orientation_error_px
    orientation_tolerance_px: float | None = None


@dataclass(frozen=True)
class PressureCommandEvent:
    """A pressure command sent to the arm (all five joints, after quantisation)."""

    step: int
    move: int
    t_s: float
    pressures_psi: tuple[float, ...]
    counts: tuple[int, ...]


@dataclass(frozen=True)
class LightDetection:
    """The lights found in one camera frame."""

    camera: int  # 1 or 2
    status: str  # "ok", "missing", "merged", "extra"
    lights_px: tuple[tuple[float, float], ...]  # centroids found (0, 1 or 2), sub-pixel
    areas_px: tuple[float, ...]


@dataclass(frozen=True)
class Observation:
    """Both camera frames after the arm settled, and what vision made of them."""

    step: int
    move: int
    t_s: float
    purpose: str  # "target", "coarse", "fine", "extra", "pose", ...
    frames: tuple[np.ndarray, ...] = field(repr=False)  # uint8 (H, W) per camera
    detections: tuple[LightDetection, ...]
    u: tuple[float, ...] | None  # None when a detection failed
    orientation: tuple[float, ...] | None
    settled: bool
    settle_s: float


@dataclass(frozen=True)
class GroundTruthEvent:
    """The arm's state at an observation (the simulator's, or a real arm's encoders and
    measured pressures: ``source``). Never seen by the controller."""

    step: int
    move: int
    t_s: float
    joint_angles_deg: tuple[float, ...]
    tube_temperature_c: tuple[float, ...]
    lights_mm: tuple[tuple[float, float, float], ...]
    gripper_mm: tuple[float, float, float]
    joint_positions_mm: tuple[tuple[float, float, float], ...] = ()  # mount .. wrist roll
    source: str = "simulator"  # or "encoders": a real arm's sensors (see arm/protocol.py)
    measured_pressures_psi: tuple[float, ...] = ()  # tube 1 per joint, real arms only


@dataclass(frozen=True)
class StepSummary:
    """The outcome of one learning step and its learning statistics."""

    step: int
    move: int
    t_s: float
    tolerance_px: float
    coarse_error_px: float
    final_error_px: float  # max-norm
    final_error_euclid_px: float
    final_error_mm: float | None  # from ground truth when the backend has it
    fine_moves: int  # fine and extra moves of this target
    extra_moves: int
    capped: bool  # stopped at the cap without reaching the tolerance
    learning_rate: float  # e^{-sqrt(t)/gamma}
    jacobian_updates: int
    mean_dw_px: float  # mean |delta w| over the updated neurons
    wall_s: float  # wall-clock time this step took
    # Lost lights while this step was run (None: recorded before they were counted).
    # Targets drawn and thrown away because their lights were not both seen, by cause
    # (sessions.observe.LOSS_CAUSES):
    targets_lost_out_of_frame: int | None = None
    targets_lost_hidden_or_faint: int | None = None
    targets_lost_merged: int | None = None
    targets_lost_extra: int | None = None
    # Reaches given up because the lights were lost after a move (a new target was
    # drawn for the same step), and the fine and extra moves those reaches made:
    coarse_lost: int | None = None
    fine_lost: int | None = None
    abandoned_fine_moves: int | None = None
    # Grasp steps only (None for position steps): the orientation of section IV.
    orientation_tolerance_px: float | None = None
    orientation_coarse_error_px: float | None = None
    orientation_error_px: float | None = None  # after the last move
    orientation_error_deg: float | None = None  # from ground truth (None without it)
    orientation_learning_rate: float | None = None  # e^{-t/T}, T = grasp.rate_time_scale


@dataclass(frozen=True)
class NetworkSnapshot:
    """The network's full state (and the session's random state) at a step."""

    step: int
    move: int
    t_s: float
    arrays: dict = field(repr=False)  # name -> numpy array (w, P, A, edges, ...)
    final: bool = False


@dataclass(frozen=True)
class NeuralMapEvent:
    """The neural map's positions and topology after a learning step (for views and reports)."""

    step: int
    move: int
    t_s: float
    w_px: np.ndarray = field(repr=False)  # (N, 4) float, neuron positions in visual space
    edges: np.ndarray = field(repr=False)  # (E, 2) int, competitive Hebbian edges


@dataclass(frozen=True)
class Note:
    """Something a person should know: a settle timeout, a failed detection, a cap."""

    step: int
    move: int
    t_s: float
    level: str  # "info", "warning"
    text: str


# ------------------------------------------------------------------ the grasp demo
@dataclass(frozen=True)
class CylinderDetection:
    """The demo's cylinder as vision found it in both frames (``vision/cylinder.py``),
    and where the two cameras put it in the world. ``step`` is the trial."""

    step: int
    move: int
    t_s: float
    ok: bool
    reason: str  # "" when ok, else which camera failed and why
    status: tuple[str, ...]  # per camera: "ok", "missing", "edge", "occluded"
    centres_px: tuple[tuple[float, float], ...]  # per camera, silhouette centroid (NaN: none)
    axes: tuple[tuple[float, float], ...]  # per camera, unit image direction of the axis
    outline1_px: tuple[tuple[float, float], ...]  # camera 1 silhouette's convex hull
    outline2_px: tuple[tuple[float, float], ...]  # camera 2 silhouette's convex hull
    centre_mm: tuple[float, float, float] | None  # triangulated, world frame
    axis: tuple[float, float, float] | None  # unit, upwards
    residual_mm: float  # shortest distance between the two cameras' centre rays


@dataclass(frozen=True)
class CylinderTruth:
    """GROUND TRUTH of the demo's cylinder (the simulator's state): never seen by the
    controller. ``label`` says when: "placed", "closed", "lifted", "held"."""

    step: int
    move: int
    t_s: float
    label: str
    centre_mm: tuple[float, float, float]
    axis: tuple[float, float, float]
    diameter_mm: float
    length_mm: float
    pads_touching: tuple[bool, bool]


@dataclass(frozen=True)
class GripperCommand:
    """The gripper's valves switched: closed (clamp) or open."""

    step: int
    move: int
    t_s: float
    closed: bool


@dataclass(frozen=True)
class GraspTrial:
    """The outcome of one trial of `softarm grasp demo`. ``step`` is the trial.

    ``success``, ``cause``, ``lift_mm`` and ``slip_mm`` are the cameras' judgement
    (``judged_by``; vision/grasp_judge.py); the ``truth_*`` fields are the workcell's
    ground truth beside it, where it has one (the simulator, the emulator's channel),
    which only checks the cameras. Recordings made before the cameras judged have
    ``judged_by = "truth"`` and the truth in ``success`` .. ``slip_mm``."""

    step: int
    move: int
    t_s: float
    seed: int  # the placement's seed
    reachable: bool  # the workcell placed the cylinder inside the arm's reach
    success: bool
    cause: str  # "" on success, else the first thing that failed (sessions/demo.py CAUSES)
    lift_mm: float  # cylinder centre above its start after the hold (NaN: not measured)
    slip_mm: float  # cylinder's displacement relative to the gripper over the hold
    pads_touching: tuple[bool, bool]  # after the hold (ground truth; False, False: unknown)
    position_error_px: float  # of the last reach made (NaN: none)
    orientation_error_px: float
    moves: int  # coarse, fine and extra moves of the trial's reaches
    detection_error_mm: float  # |triangulated centre - ground truth| (NaN: not found or no truth)
    wall_s: float
    judged_by: str = "truth"  # "cameras": success .. slip_mm from the frames alone
    mishap: str = ""  # a deliberate mishap of the trial (sessions/demo.py MISHAPS), "" none
    redraws: int = 0  # placements drawn again before this one (the plan could not use them)
    redraw_causes: str = ""  # why, e.g. "target unreachable x2"
    rise_px: tuple[float, float] = (math.nan, math.nan)  # per camera, placed -> held
    rise_needed_px: tuple[float, float] = (math.nan, math.nan)  # success_lift_mm in px
    slip_px: tuple[float, float] = (math.nan, math.nan)  # per camera, over the hold
    slip_bound_px: tuple[float, float] = (math.nan, math.nan)  # judge_slip_mm in px
    table_clear: tuple[bool, bool] = (False, False)  # per camera, after the hold
    truth_success: bool | None = None  # the ground truth's judgement (None: no truth)
    truth_cause: str = ""
    truth_lift_mm: float = math.nan
    truth_slip_mm: float = math.nan

    @property
    def redrawn_by_cause(self) -> dict[str, int]:
        """``redraw_causes`` read back: cause -> how many placements it redrew."""
        out: dict[str, int] = {}
        for part in filter(None, self.redraw_causes.split(", ")):
            cause, _, n = part.rpartition(" x")
            out[cause] = out.get(cause, 0) + int(n)
        return out


# ------------------------------------------------------------------ characterisation
@dataclass(frozen=True)
class Measurement:
    """One value of a plant characterisation (`softarm characterize`: Figs. 4-6, the
    workspace, the approach's repeatability), as the measurement gave it: under
    ``label`` (a key of its result, e.g. "angle_up_deg", "extent_mm.x") the
    ``index``-th entry of a list, or the value itself; ``form`` says which ("scalar",
    "list": one number an entry, "rows": one row of numbers an entry). Units are in the
    label's name (psi, deg, s, mm, px). ``step`` is the measurement's."""

    step: int
    move: int
    t_s: float
    kind: str  # "hysteresis", "relaxation", "drift", "workspace", "repeatability"
    label: str
    index: int
    form: str
    values: tuple[float, ...]


Event = (Target | Move | PressureCommandEvent | Observation | GroundTruthEvent | StepSummary
         | NeuralMapEvent | NetworkSnapshot | Note | CylinderDetection | CylinderTruth
         | GripperCommand | GraspTrial | Measurement)


class EventSink(Protocol):
    """Anything that takes events: the MCAP recorder, the Rerun view, a list in a test."""

    def emit(self, event: Event) -> None: ...

    def close(self) -> None: ...


class ListSink:
    """Keeps every event in memory (tests, small scripts)."""

    def __init__(self) -> None:
        self.events: list = []

    def emit(self, event: Event) -> None:
        self.events.append(event)

    def close(self) -> None:
        pass


class FanOut:
    """Sends every event to several sinks in order; closes all of them even if one fails."""

    def __init__(self, *sinks: EventSink) -> None:
        self.sinks = [s for s in sinks if s is not None]

    def emit(self, event: Event) -> None:
        for s in self.sinks:
            s.emit(event)

    def close(self) -> None:
        errors = []
        for s in self.sinks:
            try:
                s.close()
            except Exception as exc:  # noqa: BLE001 - closing the others matters more
                errors.append(exc)
        if errors:
            raise errors[0]

"""`softarm grasp demo`: find a cylinder with the cameras, reach it with the learned
networks, grasp it, lift it and hold it.

One trial (:meth:`DemoSession.trial`):

1. park: the home pressures, gripper open; the workcell places the cylinder
   (``Workcell.place``: the simulator, the emulator's control channel, or a person at
   the prompts; its ground truth, where it has one, is recorded as a CylinderTruth and
   only checks the cameras);
2. look from the parked posture, before the arm reaches over the cylinder (the arm's
   links would hide part of it), and find it in both frames
   (``vision/cylinder.py``): centre and axis, triangulated through the config's
   cameras. A placement the cameras cannot find, or the plan (3) cannot use, is drawn
   again (the workcell is asked again, with the reason), at most
   ``workcell.max_redraws`` times; the trial then fails with the last reason, and
   reports how many were redrawn and why;
3. plan, in the world frame, from that detection only (:func:`plan_grasp`): the
   approach direction g, the gripper's axis at the grasp, from the arm's nominal
   geometry (Table I link lengths, the mount, the wrist's pitch at the grasp reaches'
   P4 + P5, ``workcell.wrist_pitch_deg``); the lights' line, perpendicular to both g and
   the cylinder's axis (paper IV: roll about bb' until the fingers close across the
   axis); the lights' midpoint at the grasp (the point ``grasp_below_top_mm`` under the
   cylinder's top, minus the lights' lever along g) and at the pre-grasp point
   ``descent_mm`` above it. Each is projected into both cameras (the same pinhole
   model as the lights) as a goal u (px) and orientation o (unit 4-vector). A point the
   arm's links cannot reach, or a goal far outside the learned map (no neuron within
   ``OUTSIDE_MAP_PX``), is "target unreachable";
4. swing out to a point ``ASIDE_DEG`` aside of the pre-grasp point (about the vertical
   through the mount) and a little higher, with the learned networks: coarse then fine
   moves (``sessions/grasp.reach``, the evaluation position tolerance, the demo's
   orientation tolerance ``workcell.orientation_tolerance_px``, no learning). From the
   parked posture the fingers rise from below and inside, where the cylinder stands, and
   the coarse move lands ~8 px (~25 mm) off; aside of it neither hits it. Then fine moves
   only (the learnt Jacobians; relative moves, no coarse jump), through waypoints at
   most ``PATH_STEP_MM`` apart: round to the pre-grasp point and down onto the grasp
   point (the fingers come down on both sides of the cylinder; the gripper reaches out
   nearly horizontally, so it cannot come in along its own axis, where the links would
   have to fold beyond their range). A reach that ends outside either tolerance is
   "tolerance not met"; one that loses the lights, "lights lost";
5. close the clamp (GripperCommand), wait ``CLOSE_S``; fine moves back up to the
   pre-grasp point with the cylinder held (the lift, ``descent_mm``); hold
   ``workcell.hold_s`` (full physics) and look again; judge from the cameras alone
   (``vision/grasp_judge.py``): in both frames the silhouette rose at least
   ``success_lift_mm``, stayed between the fingers over the hold (slip within
   ``judge_slip_mm``) and left its stand clear. Where the workcell knows the
   cylinder's pose, its own judgement (both pads touching, the cylinder at least
   ``success_lift_mm`` above its start, slid at most ``judge_slip_mm`` relative to the
   gripper over the hold) is recorded beside it (``truth_*``), never used;
6. the workcell takes the cylinder out of the closed gripper (``Workcell.remove``: a
   person's hands, so it never falls from height), the gripper opens and the arm parks.

Mishaps (``MISHAPS``, for checking the cameras' judgement against the truth): "knock"
has the workcell knock the cylinder over once it was found; "drop" opens the gripper
half-way through the hold; "beside" plans the grasp a cylinder's width and a finger's
aside of where it stands, so the fingers close on air.

The session gets the arm through an ``Observer`` and the scene through the
``Workcell`` protocol; it never imports a backend. Everything blocks on the arm.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from softarm_cli.arm.protocol import Arm, CylinderPose, Workcell
from softarm_cli.config import Config
from softarm_cli.geometry import camera_axes, project_pinhole
from softarm_cli.record.events import (CylinderDetection, CylinderTruth, EventSink,
                                       GraspTrial, GripperCommand)
from softarm_cli.control.network import tolerance_px
from softarm_cli.control.schedules import error_max_px
from softarm_cli.sessions.fine import fine_loop
from softarm_cli.sessions.grasp import (GraspFineTarget, GraspGoal, GraspNetworks, ReachResult,
                                        orientation_error_px, pitch_sum_psi, reach,
                                        roll_pressure_range)
from softarm_cli.sessions.position import EVALUATION_TOLERANCE_STEP
from softarm_cli.sessions.experiment import Setup
from softarm_cli.vision.lights import Sighting
from softarm_cli.sessions.observe import Observer
from softarm_cli.vision.cylinder import CylinderFix, locate_cylinder
from softarm_cli.vision.grasp_judge import GraspJudgement, judge_grasp

# why a trial failed: before the grasp, and the cameras' judgement of it (vision/grasp_judge.py)
CAUSES = ("cylinder not found", "target unreachable", "lights lost", "tolerance not met",
          "cylinder not seen", "not lifted", "grasp slipped", "table not clear")
TRUTH_CAUSES = ("grasp slipped", "not lifted")  # the ground truth's, recorded beside
MISHAPS = ("knock", "drop", "beside")  # deliberate, for checking the judgement
BESIDE_MM = 16.0  # "beside": the grasp planned a cylinder's width and this much aside
OUTSIDE_MAP_PX = 40.0  # a goal farther than this from every neuron is outside the map
CLOSE_S = 0.5  # s the clamp takes to close and squeeze (the fingers move in ~0.1 s)
ASIDE_DEG = 25.0  # the first move of a trial goes this far aside of the pre-grasp point
ASIDE_UP_MM = 20.0  # and this much higher
PATH_STEP_MM = 25.0  # the descent and the lift: waypoints at most this far apart
WAYPOINT_TOLERANCE_PX = 3.0  # position tolerance at a waypoint (the last one: tol of eq. 13)


# ----------------------------------------------------------------------------- placing
def placement_pressures(cfg: Config, rng: np.random.Generator) -> np.ndarray:
    """Pressures (psi, 5 joints) of a posture well inside the learned workspace, for a
    workcell to put the cylinder at: joints 1-3 from the targets' range less
    ``workcell.place_margin`` of it at either end, joint 4 from the grasp targets' roll
    range and joint 5 compensating it (a pure roll, as the orientation network learnt)."""
    t, m = cfg.targets, cfg.workcell.place_margin
    lo, hi = np.asarray(t.pressure_min_psi), np.asarray(t.pressure_max_psi)
    p = rng.uniform(lo + m * (hi - lo), hi - m * (hi - lo))
    rlo, rhi = roll_pressure_range(cfg)
    p4 = float(rng.uniform(rlo[0], rhi[0]))
    return np.r_[p, p4, pitch_sum_psi(cfg) - p4]


# ----------------------------------------------------------------------------- planning
@dataclass(frozen=True)
class GraspPlan:
    """World-frame plan of one grasp (mm), and its goals in the images."""

    approach: np.ndarray  # g, unit: the gripper's axis at the grasp, out of the palm
    lights_line: np.ndarray  # unit, perpendicular to g and to the cylinder's axis
    lights_mm: dict  # "pregrasp", "grasp", "lift" -> lights' midpoint (3,)
    goals: dict  # the same keys -> GraspGoal


def _planar_ik(r: float, z: float, cfg: Config) -> float | None:
    """Cumulative pitch (rad, from straight down) of the wrist link whose lights' midpoint
    is at (r, z) mm in the arm's vertical plane, relative to joint 2's pivot; None when
    the links cannot reach it within their ranges. Elbow bent forward (joint 3 > 0), as
    in the workspace. The wrist's own pitch is fixed (``workcell.wrist_pitch_deg``), so
    the unknown is one angle: phi = q2 + q3 + q4 where the upper and lower arm reach the
    wrist joint at the lever's distance back from the lights along phi. A root of
    that one equation, found on a 1 deg grid and refined by bisection."""
    pl, w = cfg.plant, cfg.workcell
    l2, l3 = pl.upper_arm_length_mm, pl.lower_arm_length_mm
    lever = pl.wrist_length_mm - cfg.lights.offset_mm
    q4 = math.radians(w.wrist_pitch_deg)
    lim2, lim3 = (math.radians(pl.joint_range_deg[j]) for j in (1, 2))

    def residual(phi: float) -> float | None:
        jr, jz = r - lever * math.sin(phi), z + lever * math.cos(phi)
        c3 = (jr * jr + jz * jz - l2 * l2 - l3 * l3) / (2 * l2 * l3)
        if not -1.0 <= c3 <= 1.0:
            return None
        q3 = math.acos(c3)
        q2 = math.atan2(jr, -jz) - math.atan2(l3 * math.sin(q3), l2 + l3 * math.cos(q3))
        if abs(q2) > lim2 or q3 > lim3:
            return None
        return q2 + q3 + q4 - phi

    grid = [math.radians(d) for d in range(0, 151)]
    values = [residual(p) for p in grid]
    for (p0, f0), (p1, f1) in zip(zip(grid, values), zip(grid[1:], values[1:])):
        if f0 is None or f1 is None or (f0 > 0) == (f1 > 0):
            continue
        for _ in range(40):
            mid = 0.5 * (p0 + p1)
            fm = residual(mid)
            if fm is None:
                break
            if (fm > 0) == (f0 > 0):
                p0, f0 = mid, fm
            else:
                p1 = mid
        return 0.5 * (p0 + p1)
    return None


def approach_direction(lights_mm, cfg: Config) -> np.ndarray | None:
    """The gripper's axis (unit, world) when its lights' midpoint is at ``lights_mm``,
    from the arm's nominal geometry; None out of the links' reach."""
    p = np.asarray(lights_mm, dtype=float)
    pl = cfg.plant
    z2 = pl.mount_height_mm - pl.shoulder_length_mm
    az = math.atan2(p[1], p[0])
    phi = _planar_ik(math.hypot(p[0], p[1]), p[2] - z2, cfg)
    if phi is None:
        return None
    return np.array([math.sin(phi) * math.cos(az), math.sin(phi) * math.sin(az), -math.cos(phi)])


def goal_from_world(lights_mm, line, cfg: Config) -> GraspGoal:
    """The image goal of a lights' midpoint and line (world): u (px), o (unit 4-vector,
    lights ordered by x in each camera, as vision gives it) and their separation (px)."""
    half = 0.5 * cfg.lights.separation_mm * np.asarray(line, dtype=float)
    pts = np.array([np.asarray(lights_mm) - half, np.asarray(lights_mm) + half])
    u, d = [], []
    for cam in (cfg.camera1, cfg.camera2):
        px = project_pinhole(pts, cam.position_mm, camera_axes(cam.position_mm, cam.look_at_mm),
                             cam.fovy_deg, cam.width_px, cam.height_px)
        a, b = sorted(map(tuple, px))
        u += [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2]
        d += [b[0] - a[0], b[1] - a[1]]
    d = np.asarray(d)
    sep = float(np.linalg.norm(d))
    return GraspGoal(np.asarray(u), d / sep, sep)


def _approach_at_grasp(centre, lever: float, cfg: Config) -> np.ndarray | None:
    """g such that g is the approach direction with the lights at centre - lever * g: a
    fixed point, iterated from a few first guesses (pointing out and 0-70 deg down)."""
    az = math.atan2(centre[1], centre[0])
    for down in (45.0, 20.0, 70.0, 0.0):
        t = math.radians(down)
        g = np.array([math.cos(t) * math.cos(az), math.cos(t) * math.sin(az), -math.sin(t)])
        for _ in range(30):
            new = approach_direction(centre - lever * g, cfg)
            if new is None:
                break
            if np.linalg.norm(new - g) < 1e-7:
                return new
            g = new
    return None


def plan_grasp(centre_mm, axis, cfg: Config) -> GraspPlan | None:
    """The plan for a cylinder at ``centre_mm`` with unit ``axis`` (from vision); None when
    a point of it is out of the links' reach (see the module docstring)."""
    w = cfg.workcell
    a = np.asarray(axis, dtype=float)
    # where the fingers close: grasp_below_top_mm under the top, on the axis
    c = np.asarray(centre_mm, dtype=float) + (0.5 * w.cylinder_length_mm
                                              - w.grasp_below_top_mm) * a
    lever = cfg.lights.offset_mm + w.grasp_depth_mm
    g = _approach_at_grasp(c, lever, cfg)
    if g is None:
        return None
    line = np.cross(g, a)
    n = float(np.linalg.norm(line))
    if n < 1e-6:
        return None
    line /= n
    grasp = c - lever * g
    above = grasp + np.array([0.0, 0.0, w.descent_mm])
    if approach_direction(above, cfg) is None:
        return None
    # the lift goes back up to the pre-grasp point: a posture known to be in reach
    points = {"pregrasp": above, "grasp": grasp, "lift": above}
    goals = {k: goal_from_world(p, line, cfg) for k, p in points.items()}
    return GraspPlan(g, line, points, goals)


# ----------------------------------------------------------------------------- the session
@dataclass(frozen=True)
class GraspTrialResult:
    """What one grasp trial did (the GraspTrial event holds the same): the cameras'
    judgement, and the ground truth's beside it (None: no truth)."""

    trial: int
    success: bool
    cause: str
    lift_mm: float
    slip_mm: float
    event: GraspTrial = field(repr=False)

    @property
    def truth_success(self) -> bool | None:
        return self.event.truth_success

    @property
    def redraws(self) -> int:
        return self.event.redraws


def redraw_seed(seed: int, k: int) -> int:
    """The placement seed of a trial's ``k``-th redraw (k = 0: the trial's own)."""
    if k == 0:
        return seed
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0] >> 1)


@dataclass
class _Found:
    """A placement the plan can use: its ground truth (None: nobody knows), the cameras'
    fix, the plan, the first move's goal aside of it, and the placed frames."""

    start: CylinderPose | None
    fix: CylinderFix
    plan: GraspPlan | None
    aside: tuple | None
    frames: tuple
    cause: str  # "" usable, else why not ("cylinder not found", "target unreachable")
    why: str = ""  # the longer reason, for the person placing it


@dataclass
class DemoSession:
    """`softarm grasp demo` on ``arm`` with ``workcell`` and trained ``nets`` (blocks).
    ``mishap(trial)`` gives the trial's deliberate mishap ("" none; ``MISHAPS``)."""

    arm: Arm
    workcell: Workcell
    nets: GraspNetworks
    cfg: Config
    sink: EventSink
    stop: Callable[[], bool] = lambda: False
    wall: Callable[[], float] = time.perf_counter
    mishap: Callable[[int], str] = lambda trial: ""
    observer: Observer = field(init=False)

    def __post_init__(self) -> None:
        self.observer = Observer(self.arm, self.cfg, self.sink)
        # the demo's orientation tolerance (the reach's evaluation one is the [grasp] floor)
        g = dataclasses.replace(self.cfg.grasp,
                                tolerance_floor_px=self.cfg.workcell.orientation_tolerance_px)
        self._reach_cfg = dataclasses.replace(self.cfg, grasp=g)

    def _truth(self, trial: int, label: str) -> CylinderPose | None:
        """The workcell's ground truth now, recorded (None, nothing recorded: it has none)."""
        pose = self.workcell.cylinder_pose()
        if pose is None:
            return None
        w = self.cfg.workcell
        pads = self.workcell.pads_touching() or (False, False)
        self.observer.emit(CylinderTruth(trial, self.observer.move, pose.t_s, label,
                                         pose.centre_mm, pose.axis, w.cylinder_diameter_mm,
                                         w.cylinder_length_mm, tuple(pads)))
        return pose

    def _gripper(self, trial: int, closed: bool) -> None:
        self.arm.set_gripper(closed)
        self.observer.emit(GripperCommand(trial, self.observer.move, self.arm.now(), closed))

    def _detect(self, trial: int) -> CylinderFix:
        w = self.cfg.workcell
        self.observer.look("cylinder")
        frames = self.observer.last_frames
        fix = locate_cylinder(frames.images, (self.cfg.camera1, self.cfg.camera2),
                              w.detect_min_grey, self.cfg.vision.threshold,
                              w.detect_min_area_px, w.detect_min_elongation)
        nan2 = (math.nan, math.nan)
        s1, s2 = fix.sightings
        self.observer.emit(CylinderDetection(
            trial, self.observer.move - 1, frames.t_s, fix.ok, fix.reason,
            tuple(s.status for s in fix.sightings),
            tuple(s.centre_px or nan2 for s in fix.sightings),
            tuple(s.axis or nan2 for s in fix.sightings), s1.outline_px, s2.outline_px,
            fix.centre_mm, fix.axis, fix.residual_mm))
        return fix

    def _aside(self, plan: GraspPlan) -> tuple[np.ndarray, np.ndarray] | None:
        """The pre-grasp point turned ASIDE_DEG about the vertical through the mount (towards
        the middle of the workspace first), and ASIDE_UP_MM higher: where the first, coarse
        move of a trial goes, and the lights' line turned with it. None when neither side
        is inside the learned map."""
        p = plan.lights_mm["pregrasp"]
        first = -1.0 if math.atan2(p[1], p[0]) > 0 else 1.0
        for sign in (first, -first):
            a = math.radians(sign * ASIDE_DEG)
            rot = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                            [0.0, 0.0, 1.0]])
            q = rot @ p + np.array([0.0, 0.0, ASIDE_UP_MM])
            line = rot @ plan.lights_line
            if (approach_direction(q, self.cfg) is not None
                    and not self._outside_map(goal_from_world(q, line, self.cfg))):
                return q, line
        return None

    def _outside_map(self, goal: GraspGoal) -> bool:
        w = np.asarray(self.nets.position.w)
        return float(np.min(np.linalg.norm(w - goal.u, axis=1))) > OUTSIDE_MAP_PX

    def park(self, trial: int) -> None:
        """Home pressures, gripper open, settled (blocks)."""
        self._gripper(trial, False)
        self.observer.send(self.cfg.arm.home_pressure_psi)
        self.observer.settle()

    def _plan(self, fix: CylinderFix, beside: bool) -> tuple[GraspPlan | None, tuple | None, str]:
        """The plan for the cylinder the cameras found (``beside``: shifted aside, the
        "beside" mishap), the first move's goal aside of it, and why not ("" usable)."""
        plan = plan_grasp(fix.centre_mm, fix.axis, self.cfg)
        if plan is not None and beside:
            shift = (self.cfg.workcell.cylinder_diameter_mm + BESIDE_MM) * plan.lights_line
            plan = plan_grasp(np.add(fix.centre_mm, shift), fix.axis, self.cfg)
        if plan is None:
            return None, None, "a point of the grasp is beyond the links' reach"
        if any(self._outside_map(g) for g in plan.goals.values()):
            return None, None, (f"a point of the grasp is more than {OUTSIDE_MAP_PX:g} px from "
                                "every neuron of the learned map")
        aside = self._aside(plan)
        if aside is None:
            return None, None, "neither side of the pre-grasp point is inside the learned map"
        return plan, aside, ""

    def _place(self, trial: int, seed: int, reachable: bool, beside: bool
               ) -> tuple[_Found, list[str]]:
        """Place, look, plan; drawn again (at most workcell.max_redraws times, only for a
        reachable placement) while the cameras cannot find it or the plan cannot use it.
        The last placement and the causes of the redraws."""
        causes: list[str] = []
        again = ""
        for k in range(1 + (self.cfg.workcell.max_redraws if reachable else 0)):
            if k:
                self.park(trial)
            self.workcell.place(redraw_seed(seed, k), reachable, again)
            start = self._truth(trial, "placed")
            fix = self._detect(trial)
            frames = tuple(self.observer.last_frames.images)
            if not fix.ok:
                found = _Found(start, fix, None, None, frames, "cylinder not found",
                               f"the cameras did not find the cylinder ({fix.reason})")
            else:
                plan, aside, why = self._plan(fix, beside)
                found = _Found(start, fix, plan, aside, frames,
                               "" if plan is not None else "target unreachable", why)
            if not found.cause:
                return found, causes
            causes.append(found.cause)
            again = found.why
            self.observer.note(f"trial {trial}: placement {k} not used: {found.why}")
        return found, causes[:-1]

    def trial(self, trial: int, seed: int, reachable: bool = True) -> GraspTrialResult:
        """One trial (module docstring); emits its events and a GraspTrial (blocks)."""
        obs, w = self.observer, self.cfg.workcell
        obs.step = trial
        wall0 = self.wall()
        mishap = self.mishap(trial)
        self.park(trial)
        found, redrawn = self._place(trial, seed, reachable, mishap == "beside")
        start, fix = found.start, found.fix
        state = {"cause": found.cause, "moves": 0, "pos": math.nan, "ori": math.nan,
                 "judged": None, "truth": (None, "", math.nan, math.nan), "pads": (False, False)}
        det_err = (float(np.linalg.norm(np.subtract(fix.centre_mm, start.centre_mm)))
                   if fix.ok and start is not None else math.nan)
        if found.cause:
            obs.note(f"trial {trial}: {found.cause} ({found.why})")
        else:
            closed = self._grasp(trial, found, mishap, state)
            if closed:
                self.workcell.remove()  # out of the closed gripper before it opens
                self._truth(trial, "removed")
        self.park(trial)
        j: GraspJudgement | None = state["judged"]
        nan2 = (math.nan, math.nan)
        if j is not None and not state["cause"]:
            state["cause"] = j.cause
        ok = state["cause"] == ""
        t_ok, t_cause, t_lift, t_slip = state["truth"]
        if t_ok is None and start is not None:
            t_ok, t_cause = False, state["cause"]  # the truth never saw a grasp: not lifted
        counted = {c: redrawn.count(c) for c in dict.fromkeys(redrawn)}
        event = GraspTrial(
            trial, obs.move, self.arm.now(), seed, reachable, ok, state["cause"],
            j.rise_mm if j else math.nan, j.slip_mm if j else math.nan, tuple(state["pads"]),
            state["pos"], state["ori"], state["moves"], det_err, self.wall() - wall0,
            judged_by="cameras", mishap=mishap, redraws=len(redrawn),
            redraw_causes=", ".join(f"{c} x{n}" for c, n in counted.items()),
            rise_px=j.rise_px if j else nan2, rise_needed_px=j.rise_needed_px if j else nan2,
            slip_px=j.slip_px if j else nan2, slip_bound_px=j.slip_bound_px if j else nan2,
            table_clear=j.table_clear if j else (False, False), truth_success=t_ok,
            truth_cause=t_cause, truth_lift_mm=t_lift, truth_slip_mm=t_slip)
        obs.emit(event)
        return GraspTrialResult(trial, ok, state["cause"], event.lift_mm, event.slip_mm, event)

    def _grasp(self, trial: int, found: _Found, mishap: str, state: dict) -> bool:
        """Reach, close, lift, hold and judge a placement the plan can use; the cause of a
        failure before the judgement in ``state``, the judgement and the truth's beside it.
        True when the gripper was closed (it may hold the cylinder)."""
        obs, w, plan = self.observer, self.cfg.workcell, found.plan
        if mishap == "knock":
            self.workcell.disturb("knock")
            self._truth(trial, "knocked")
        # swing out beside the cylinder, not through it: from the parked posture the
        # fingers rise from below and inside, where the cylinder stands
        seen = self._reach(goal_from_world(*found.aside, self.cfg), state)
        if seen is None:
            return False
        seen = self._fine_path(found.aside, (plan.lights_mm["pregrasp"], plan.lights_line), seen,
                               state)
        self._truth(trial, "pregrasp")
        if seen is None:
            return False
        seen = self._fine_path((plan.lights_mm["pregrasp"], plan.lights_line),
                               (plan.lights_mm["grasp"], plan.lights_line), seen, state)
        if seen is None:
            return False
        self._gripper(trial, True)
        obs.rest(CLOSE_S)
        self._truth(trial, "closed")
        lifted_seen = self._fine_path((plan.lights_mm["grasp"], plan.lights_line),
                                      (plan.lights_mm["lift"], plan.lights_line), seen, state,
                                      judge=False)
        state["cause"] = ""  # the lift is judged by the cameras, not by its tolerance
        lifted_frames = tuple(obs.last_frames.images)
        lifted = self._truth(trial, "lifted")
        truth0 = self.arm.ground_truth()
        before = (np.subtract(lifted.centre_mm, truth0.gripper_mm)
                  if lifted is not None and truth0 is not None else None)
        if mishap == "drop":
            obs.rest(0.5 * w.hold_s)
            self._gripper(trial, False)
            obs.rest(0.5 * w.hold_s)
        else:
            obs.rest(w.hold_s)
        held_seen = obs.look("judge")
        held_frames = tuple(obs.last_frames.images)
        held = self._truth(trial, "held")
        state["judged"] = judge_grasp(
            found.frames, found.fix, lifted_frames,
            None if lifted_seen is None else lifted_seen.u, held_frames,
            held_seen.u if held_seen.ok else None, (self.cfg.camera1, self.cfg.camera2), w,
            self.cfg.vision.threshold)
        pads = self.workcell.pads_touching()
        if held is not None and found.start is not None:
            state["pads"] = pads or (False, False)
            truth = self.arm.ground_truth()
            slip = math.nan
            if before is not None and truth is not None:
                slip = float(np.linalg.norm(np.subtract(held.centre_mm, truth.gripper_mm)
                                            - before))
            lift = float(held.centre_mm[2] - found.start.centre_mm[2])
            # the truth's own rule: held by both pads, up by the demanded lift, and (as the
            # cameras demand) not slid in the fingers beyond the slip bound over the hold
            cause = ("grasp slipped" if not all(state["pads"]) or slip > w.judge_slip_mm
                     else "not lifted" if lift < w.success_lift_mm else "")
            state["truth"] = (cause == "", cause, lift, slip)
        return True

    def _reach(self, goal: GraspGoal, state: dict) -> Sighting | None:
        """A reach with a coarse move (``sessions/grasp.reach``); the last sighting, or None
        with the cause in ``state``."""
        r: ReachResult = reach(self.observer, self.nets, self._reach_cfg, goal, step=None,
                               learn=False)
        state["moves"] += 1 + r.moves
        state["pos"], state["ori"] = r.position_error_px, r.orientation_error_px
        if r.lost:
            state["cause"] = "lights lost"
            return None
        if not r.reached:
            state["cause"] = "tolerance not met"
            return None
        return r.seen

    def _fine_path(self, start, end, seen: Sighting, state: dict,
                   judge: bool = True) -> Sighting | None:
        """From ``start`` to ``end`` ((the lights' midpoint, mm, and their line), world) by
        fine moves only,
        through waypoints at most ``PATH_STEP_MM`` apart: relative moves with the learnt
        Jacobians, never the coarse move's jump (its error of ~8 px, ~25 mm, would put the
        fingers into the cylinder). The last sighting, or None with the cause in
        ``state`` (``judge``: also when the end is not reached within the tolerances)."""
        (p0, l0), (p1, l1) = ((np.asarray(p, float), np.asarray(ln, float)) for p, ln in (start, end))
        n = max(1, math.ceil(np.linalg.norm(p1 - p0) / PATH_STEP_MM))
        tol_u = tolerance_px(EVALUATION_TOLERANCE_STEP, self.cfg.tolerance)
        tol_o = self.cfg.workcell.orientation_tolerance_px
        for k in range(1, n + 1):
            line = l0 + (l1 - l0) * k / n
            goal = goal_from_world(p0 + (p1 - p0) * k / n, line / np.linalg.norm(line), self.cfg)
            last = k == n
            target = GraspFineTarget(
                self.nets, goal.u, goal.orientation, self.nets.position.ranking(goal.u),
                self.nets.orientation.ranking(goal.orientation),
                tol_u if last else WAYPOINT_TOLERANCE_PX, tol_o, goal.separation_px, False)
            out = fine_loop(self.observer, self.cfg.fine, target, seen, lambda: None)
            state["moves"] += out.moves
            state["pos"] = error_max_px(goal.u, out.seen.u)
            state["ori"] = orientation_error_px(goal.orientation, out.seen.orientation,
                                                goal.separation_px)
            if out.lost:
                state["cause"] = "lights lost"
                return None
            seen = out.seen
            if judge and last and out.capped:
                state["cause"] = "tolerance not met"
                return None
        return seen


def mishap_cycle(names) -> Callable[[int], str]:
    """Trial t's mishap from a list taken in turn ("none" or "": none), e.g.
    ("none", "knock", "drop", "beside"). Raises ValueError naming the allowed ones."""
    names = tuple("" if n in ("", "none") else n for n in names)
    bad = [n for n in names if n and n not in MISHAPS]
    if bad:
        raise ValueError(f"no mishap {bad[0]!r}; allowed: none, {', '.join(MISHAPS)}")
    if not names:
        return lambda trial: ""
    return lambda trial: names[trial % len(names)]


class DemoExperiment:
    """`softarm grasp demo` (the ``grasp-demo`` experiment): trial t places the cylinder
    with seed ``setup.seed * 1000 + t`` (``options["reachable"]`` False: out of the
    arm's reach, the failure path) and grasps it with the recorded networks
    (``setup.restore``); a trial is never void. ``options["mishaps"]``: a list of
    mishaps taken in turn (``mishap_cycle``). Needs the workcell."""

    section = "workcell"
    prefix = "demo"
    workcell = True
    snapshots = False
    place = staticmethod(placement_pressures)  # where the workcell may put the cylinder

    def __init__(self, setup: Setup) -> None:
        nets = GraspNetworks.from_arrays(setup.cfg, setup.restore)
        self.seed = setup.seed
        self.reachable = bool(setup.options.get("reachable", True))
        mishaps = mishap_cycle(setup.options.get("mishaps", ()))
        self.session = DemoSession(setup.arm, setup.workcell, nets, setup.cfg, setup.sink,
                                   stop=setup.stop, mishap=mishaps)

    def start(self) -> bool:
        return True

    def step(self, t: int) -> GraspTrialResult:
        return self.session.trial(t, self.seed * 1000 + t, self.reachable)

    def snapshot(self, t_next: int, final: bool) -> None:
        pass

    def note(self, text: str) -> None:
        self.session.observer.note(text)

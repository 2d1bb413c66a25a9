"""The grasp demo's workcell in the simulator: a cylinder on a pedestal, finger pads, contacts.

Two parts:

- MJCF fragments that ``model.build_mjcf(cfg, workcell=True)`` puts into the arm's
  model (only then; the position experiment keeps contacts disabled);
- :class:`SimWorkcell`, the ``Workcell`` protocol (``arm/protocol.py``) for the
  simulated arm: it places the cylinder (the operator's job: at random where the arm
  reaches, or at given coordinates), takes it away, knocks it over, and reports its
  ground-truth pose and which finger pads touch it. Sessions never see this class,
  only the protocol; ``softarm emulate --workcell`` runs one in its plant thread behind
  the control channel (docs/workcell-channel.md).

Scene (world frame, metres in MuJoCo, mm in the API): the cylinder (``workcell.*``:
diameter, length, mass) stands on a small tilted plate on top of a dark column. Both
are mocap bodies (static in the physics, moved only by :meth:`SimWorkcell.place`), the
cylinder is a free body. Until placed, and once removed, it stands on the floor at its
parking spot ``PARK_XY_M``, far outside both cameras' view. Its axis leans
``max_tilt_deg`` at most from the vertical, sideways to the arm's reach (across the
arm's vertical plane), so the gripper, which reaches out nearly horizontally in this
workspace, matches it by a pure roll about bb' (paper IV: the cylinder's axis normal
to the plane of aa' and bb'). The lean is the roll of a random trained posture, so it
is one the orientation network knows.

Why a standing cylinder and not one lying on a table, grasped from above: in the
paper-scale workspace the gripper's axis is 45-87 deg from the vertical (it points
out and down, never straight down: joint 4 stays near its home pitch), so a lying
cylinder could only be matched by rolling for one yaw. A standing one, leaning
sideways, is matched by a roll for every lean.

Contact (grasp-serial-notes.md; MuJoCo's "Preventing slip"): elliptic friction
cones with ``impratio`` raised, noslip iterations, box pads on the fingers' inner
faces, condim 4 on the cylinder (torsional friction), solref's time constant at
least twice the time step (config validation checks it), and a pneumatic clamp: a
stiff position servo whose force saturates at ``clamp_force_n`` per finger, so a
closed clamp squeezes with that force whatever the object's width. Contact pairs:
cylinder-pad, cylinder-palm, cylinder-plate, cylinder-floor, nothing else (contype/conaffinity bits:
the gripper's geoms are type 2, the plate affinity 1, the cylinder both).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import mujoco
import numpy as np

from softarm_cli.arm.protocol import MISHAPS, CylinderPose, Placement
from softarm_cli.config import Config
from softarm_cli.errors import ArmError

CYLINDER = "cylinder"
PADS = ("pad1", "pad2")
PLATE = "plate"
COLUMN = "column"
PALM_CONTACT = ' contype="2" conaffinity="0"'
# a dropped or knocked cylinder lands on the floor and rolls to a stop there: condim 6
# gives its contact rolling friction (2 mm: a lab floor, not ice), without which a lying
# cylinder would roll on for ever
FLOOR_CONTACT = ' contype="0" conaffinity="1" condim="6" friction="1 0.01 0.002"'
OUT_OF_REACH_M = 0.5  # an unreachable placement: this much further out (and 0.3 m up: in view)
PARK_XY_M = (3.0, 3.0)  # where the cylinder and its pedestal wait, out of every camera's view
TIP_MARGIN_DEG = 5.0  # place_at: a lean this far short of where the cylinder tips over
PLACE_AT_MAX_RANGE_MM = 2000.0  # place_at: this far from the arm's base at most, and this high
# the knock flicks the cylinder up off its plate and outwards, fast enough that it is past
# the plate's edge when it comes back down to it: slower (0.3 m/s out, or 0.6 up) and its
# lower end clips the plate, it tumbles and now and then lands upright (67 placements:
# seeds 0-39 and 27 place_at, 0 ended standing at these speeds, 7-11 at the slower ones)
KNOCK_UP_M_S = 1.0
KNOCK_OUT_M_S = 1.0
REST_SPEED_M_S = 0.005  # come to rest: slower than this (any point within its radius) ...
REST_HOLD_S = 0.3  # ... for this long (arm time)
REST_TIMEOUT_S = 5.0  # arm time a knocked cylinder may take to come to rest
_PLATE_HALF = (0.045, 0.045, 0.008)  # m: the plate the cylinder stands on
_COLUMN_HALF = (0.03, 0.03, 1.0)  # m: reaches below the floor whatever the plate's height
_PAD_HALF = (0.012, 0.003, 0.03)  # m: width, thickness, height of a finger pad


def _contact(cfg: Config) -> str:
    w = cfg.workcell
    return (f'friction="{w.friction:.6g} {w.torsional_friction:.6g} 0.0001" '
            f'solref="{w.solref_time_s:.6g} 1" solimp="0.95 0.99 0.001"')


def option_attributes(cfg: Config) -> str:
    """Attributes of <option> for the grasp: elliptic cones, impratio, noslip."""
    w = cfg.workcell
    return (f' cone="elliptic" impratio="{w.impratio:.6g}" '
            f'noslip_iterations="{w.noslip_iterations}"')


def asset_mjcf(cfg: Config) -> str:
    w = cfg.workcell
    g, p = w.cylinder_grey, w.pedestal_grey
    return (f'\n    <material name="cylinder" rgba="{g:.4g} {g:.4g} {g:.4g} 1" specular="0" '
            f'shininess="0" reflectance="0"/>'
            f'\n    <material name="pedestal" rgba="{p:.4g} {p:.4g} {p:.4g} 1" specular="0" '
            f'shininess="0" reflectance="0"/>')


def world_mjcf(cfg: Config) -> str:
    """The column, the plate and the free cylinder, parked far from the arm until placed."""
    w = cfg.workcell
    r, h = 0.5e-3 * w.cylinder_diameter_mm, 0.5e-3 * w.cylinder_length_mm
    ph, ch = _PLATE_HALF, _COLUMN_HALF
    px, py = PARK_XY_M
    return f"""
    <body name="{COLUMN}" mocap="true" pos="{px} {py} {-ch[2]:.6g}">
      <geom name="{COLUMN}" type="box" size="{ch[0]} {ch[1]} {ch[2]}" material="pedestal"/>
    </body>
    <body name="{PLATE}" mocap="true" pos="{px} {py} {-ph[2]:.6g}">
      <geom name="{PLATE}" type="box" size="{ph[0]} {ph[1]} {ph[2]}" material="pedestal"
            contype="0" conaffinity="1" condim="4" {_contact(cfg)}/>
    </body>
    <body name="{CYLINDER}" pos="{px} {py} {h:.6g}">
      <freejoint name="{CYLINDER}"/>
      <geom name="{CYLINDER}" type="cylinder" size="{r:.6g} {h:.6g}" mass="{w.cylinder_mass_kg:.6g}"
            material="cylinder" contype="1" conaffinity="3" condim="4" {_contact(cfg)}/>
    </body>"""


def pad_mjcf(cfg: Config, finger: int, finger_l: float) -> str:
    """A box pad on finger ``finger``'s inner face (its lower part), flush with the face."""
    # finger 1 moves along +y, finger 2 along -y: the inner face of each looks at the other
    side = -1.0 if finger == 0 else 1.0
    y = side * (0.006 - _PAD_HALF[1])
    z = -(finger_l - _PAD_HALF[2] - 0.005)
    return (f'\n                    <geom name="{PADS[finger]}" type="box" pos="0 {y:.6g} {z:.6g}" '
            f'size="{_PAD_HALF[0]} {_PAD_HALF[1]} {_PAD_HALF[2]}" mass="0" material="joint" '
            f'contype="2" conaffinity="0" condim="4" {_contact(cfg)}/>')


def clamp_mjcf(cfg: Config, actuators, joints, finger_hi: float) -> str:
    """The pneumatic clamp: stiff position servos whose force saturates at the clamp force."""
    f = cfg.workcell.clamp_force_n
    return "\n    ".join(
        f'<position name="{a}" joint="{j}" kp="3000" ctrlrange="0 {finger_hi:.6g}" '
        f'forcelimited="true" forcerange="{-f:.6g} {f:.6g}"/>' for a, j in zip(actuators, joints))


def _gripper_frame(arm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A SimArm's gripper base (m), axis (unit, out of the palm) and finger travel (unit)."""
    mujoco.mj_forward(arm.model, arm.data)
    gid = arm.model.body("gripper").id
    rot = arm.data.xmat[gid].reshape(3, 3)
    return arm.data.xpos[gid].copy(), -rot[:, 2].copy(), rot[:, 1].copy()


def _quat_z_to(axis: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) that turns +z onto ``axis``."""
    a = axis / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, a)
    c = float(z @ a)
    if np.linalg.norm(v) < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + c, *v])
    return q / np.linalg.norm(q)


class SimWorkcell:
    """The ``Workcell`` of a ``SimArm`` built with ``workcell=True``. Every call runs in
    the thread that owns the arm (MuJoCo's data is not shared between threads).

    ``place`` puts the cylinder where a probe arm (a second, private ``SimArm`` without
    contacts, same config) holds its gripper at random pressures from
    ``draw_pressures`` (the session's rule for postures inside the learned workspace,
    handed over by the runner: the simulator does not know the networks' ranges): a
    place the arm can reach. ``reachable=False`` puts it
    OUT_OF_REACH_M further out along the arm's reach and 300 mm higher instead, beyond
    the links' reach yet in both cameras' view (for the failure path). Ground truth is
    the simulator's state and only ever recorded, never shown to the controller.
    ``draw_pressures`` None: only :meth:`place_at` places (``place`` is refused)."""

    def __init__(self, arm, cfg: Config,
                 draw_pressures: Callable[[np.random.Generator], Sequence[float]] | None
                 ) -> None:
        if CYLINDER not in [arm.model.body(i).name for i in range(arm.model.nbody)]:
            raise ArmError("this simulated arm has no workcell; build it with workcell=True")
        self.arm, self.cfg = arm, cfg
        self._draw = draw_pressures
        m = arm.model
        self._body = m.body(CYLINDER).id
        jnt = m.joint(CYLINDER).id
        self._qadr, self._dadr = m.jnt_qposadr[jnt], m.jnt_dofadr[jnt]
        self._geom = m.geom(CYLINDER).id
        self._pads = [m.geom(n).id for n in PADS]
        self._plate = m.body_mocapid[m.body(PLATE).id]
        self._column = m.body_mocapid[m.body(COLUMN).id]
        self._mount = m.body("mount").id
        self._probe = None

    def _probe_pose(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gripper base (m), axis (unit, out of the palm) and finger travel direction (unit)
        of the probe arm settled at random pressures (``draw_pressures``: postures the
        networks were trained for), redrawn until the fingers' travel leans at most
        ``workcell.max_tilt_deg`` from the horizontal."""
        probe_seed = int(rng.integers(1 << 31))  # drawn always: a seed gives one placement
        if self._probe is None:
            # a second arm of the workcell arm's own class (a SimArm), made from it rather
            # than imported: arm.py builds its scene from this module (through model.py)
            self._probe = type(self.arm)(self.cfg, seed=probe_seed)
            # one posture of the workspace first: straight from home, the tubes' hysteresis
            # leaves the arm lower than it stands at the same pressures later on
            self._probe.command(self._draw(np.random.default_rng(probe_seed)))
            self._probe.settle()
        w = self.cfg.workcell
        for _ in range(100):
            self._probe.command(self._draw(rng))
            self._probe.settle()
            base, axis, travel = _gripper_frame(self._probe)
            if abs(math.degrees(math.asin(travel[2]))) <= w.max_tilt_deg:
                return base, axis, travel
        raise ArmError("no probe posture leans the fingers' travel within workcell.max_tilt_deg "
                       "in 100 draws; widen it or the grasp roll pressure range")

    def place(self, seed: int, reachable: bool = True, again: str = "") -> Placement:
        """Put the cylinder on its pedestal for a new trial (the operator's move; blocks for
        a probe settle, ~0.1 s a draw). Returns where it was put, ground truth.

        The cylinder stands where the probe's fingers would close on it
        ``grasp_below_top_mm`` below its top, ``grasp_depth_mm`` out from the palm, had
        they descended ``descent_mm`` from the probe's posture (which is thus the
        pre-grasp point, known to be reachable); its axis perpendicular to their travel
        and as upright as that allows (it leans as the probe's roll)."""
        if self._draw is None:
            raise ArmError("this workcell has no placement rule (the postures the networks "
                           "were trained for), so it cannot place at random; place_at "
                           "(given coordinates) works")
        rng = np.random.default_rng(seed)
        return self._put(*self._probe_pose(rng), reachable, self.cfg.workcell.descent_mm)

    def place_at(self, centre_mm: Sequence[float], tilt_deg: float = 0.0) -> Placement:
        """Stand the cylinder on its pedestal with its centre at ``centre_mm`` (world
        frame, mm), its axis leaning ``tilt_deg`` from the vertical sideways to the
        arm's reach, as :meth:`place` leans it and with the sign ``place`` reports
        (positive: the top to the right, seen from the arm's base looking out). Returns
        at once: the scene is set, the physics lets it down onto the plate (0.2 mm).

        ArmError, saying what is allowed, for coordinates that are not three finite
        numbers, a centre more than PLACE_AT_MAX_RANGE_MM from the base horizontally or
        above the floor, a
        lean beyond :meth:`max_tilt_deg`, or a centre so low the pedestal would end
        below the floor."""
        try:
            c = np.asarray(centre_mm, dtype=float).reshape(3)
            tilt = float(tilt_deg)
        except (TypeError, ValueError):
            raise ArmError(f"place_at({centre_mm!r}, {tilt_deg!r}): the centre is three "
                           "numbers x, y, z (mm) and the tilt one number (deg)") from None
        if not (np.isfinite(c).all() and math.isfinite(tilt)):
            raise ArmError(f"centre {tuple(c.tolist())} mm, tilt {tilt} deg: "
                           "finite numbers only")
        if abs(tilt) > self.max_tilt_deg():
            raise ArmError(f"tilt_deg = {tilt:g}: at most {self.max_tilt_deg():.1f} "
                           f"deg either way (at {self._tip_deg():.1f} the cylinder tips over "
                           "its plate's edge)")
        self.arm.refresh()
        base = self.arm.data.xpos[self._mount]
        r = 1e-3 * c[:2] - base[:2]
        dist_mm = 1e3 * float(np.hypot(*r))
        if dist_mm > PLACE_AT_MAX_RANGE_MM:
            raise ArmError(f"the centre is {dist_mm:.0f} mm from the arm's base "
                           f"horizontally; at most {PLACE_AT_MAX_RANGE_MM:.0f} mm")
        if c[2] > PLACE_AT_MAX_RANGE_MM:
            raise ArmError(f"centre z = {c[2]:g} mm; at most "
                           f"{PLACE_AT_MAX_RANGE_MM:.0f} mm up")
        radial = np.r_[r / np.linalg.norm(r), 0.0] if dist_mm > 1e-3 else np.array([1.0, 0, 0])
        side = np.cross(radial, [0.0, 0.0, 1.0])  # to the right, looking out from the base
        t = math.radians(tilt)
        axis = math.cos(t) * np.array([0.0, 0.0, 1.0]) + math.sin(t) * side
        # the plate's lowest corner must stay above the floor
        z_min = (self._plate_offset() + _PLATE_HALF[2]) * math.cos(t) \
            + _PLATE_HALF[0] * math.sin(abs(t))
        if 1e-3 * c[2] < z_min:
            raise ArmError(f"centre z = {c[2]:g} mm puts the pedestal below the "
                           f"floor; at tilt {tilt:g} deg the centre must be at least "
                           f"{1e3 * z_min:.0f} mm up")
        self._stand(1e-3 * c, axis)
        return Placement(centre_mm=tuple(float(v) for v in c),
                         axis=tuple(float(v) for v in axis), tilt_deg=tilt, reachable=True)

    def _tip_deg(self) -> float:
        """The lean (deg) at which the cylinder's centre of mass is over its base's rim."""
        w = self.cfg.workcell
        return math.degrees(math.atan(w.cylinder_diameter_mm / w.cylinder_length_mm))

    def max_tilt_deg(self) -> float:
        """The largest lean :meth:`place_at` allows, deg: TIP_MARGIN_DEG short of tipping
        (15 deg for the default 44 x 120 mm cylinder)."""
        return self._tip_deg() - TIP_MARGIN_DEG

    def remove(self) -> None:
        """Take the cylinder out of the scene, whether it stands, lies, or is held in the
        closed gripper (a person lifting it out of the fingers): it goes back to its
        parking spot, upright on the floor at PARK_XY_M, out of both cameras' view. The
        pedestal stays where it was. Returns at once."""
        half = 0.5e-3 * self.cfg.workcell.cylinder_length_mm
        self._set_free([*PARK_XY_M, half], [1.0, 0.0, 0.0, 0.0])

    def disturb(self, mishap: str) -> None:
        """A deliberate mishap (``MISHAPS``). "knock": the standing cylinder is flicked
        off its plate, up at KNOCK_UP_M_S and outwards (away from the arm's base) at
        KNOCK_OUT_M_S, its top turning outwards a quarter turn over the time it takes to
        fall, so it lands lying on the floor clear of the column (a topple alone sends
        it tumbling down from the pedestal's height, to land on an end now and then).
        Blocks for the physics until it rests (REST_SPEED_M_S for REST_HOLD_S,
        REST_TIMEOUT_S of arm time at most); the arm's clock runs on meanwhile, at its
        present commands, as it would while a person knocks the cylinder. ArmError for
        another mishap, or for a cylinder that does not stand on its pedestal."""
        if mishap not in MISHAPS:
            raise ArmError(f"mishap {mishap!r} is not known; allowed: {', '.join(MISHAPS)}")
        if not self._standing():
            raise ArmError("nothing stands on the pedestal to knock over; place the "
                           "cylinder first")
        d = self.arm.data
        centre = d.xpos[self._body].copy()
        rot = d.xmat[self._body].reshape(3, 3)
        axis = rot[:, 2]
        r = centre[:2] - d.xpos[self._mount][:2]
        radial = np.r_[r / np.linalg.norm(r), 0.0]
        radius = 0.5e-3 * self.cfg.workcell.cylinder_diameter_mm
        g = 9.81
        fall_s = (KNOCK_UP_M_S + math.sqrt(KNOCK_UP_M_S ** 2
                                           + 2.0 * g * max(centre[2] - radius, 0.0))) / g
        omega = (0.5 * math.pi / fall_s) * np.cross([0.0, 0.0, 1.0], radial)  # top outwards
        d.qvel[self._dadr:self._dadr + 3] = KNOCK_OUT_M_S * radial + [0.0, 0.0, KNOCK_UP_M_S]
        d.qvel[self._dadr + 3:self._dadr + 6] = rot.T @ omega  # a free joint's: body frame
        self.arm.mark_moved()
        self._come_to_rest()

    def _come_to_rest(self) -> None:
        """Run the full physics until the cylinder rests (see :meth:`disturb`)."""
        d = self.arm.data
        half = 0.5e-3 * self.cfg.workcell.cylinder_length_mm
        t0 = self.arm.now()
        still_since = None
        while self.arm.now() - t0 < REST_TIMEOUT_S:
            self.arm.advance(0.05)
            qv = d.qvel[self._dadr:self._dadr + 6]
            # the fastest point of the body: centre speed plus spin times its half length
            speed = float(np.linalg.norm(qv[:3]) + np.linalg.norm(qv[3:]) * half)
            if speed < REST_SPEED_M_S:
                still_since = self.arm.now() if still_since is None else still_since
                if self.arm.now() - still_since >= REST_HOLD_S:
                    return
            else:
                still_since = None

    def _standing(self) -> bool:
        """The cylinder stands upright (within 30 deg) with its bottom on the plate."""
        self.arm.refresh()
        d = self.arm.data
        axis = d.xmat[self._body].reshape(3, 3)[:, 2]
        if axis[2] < math.cos(math.radians(30.0)):
            return False
        half = 0.5e-3 * self.cfg.workcell.cylinder_length_mm
        bottom = d.xpos[self._body] - half * axis
        pq = d.mocap_quat[self._plate]
        plate_axis = np.empty(9)
        mujoco.mju_quat2Mat(plate_axis, pq)
        top = d.mocap_pos[self._plate] + _PLATE_HALF[2] * plate_axis.reshape(3, 3)[:, 2]
        return float(np.linalg.norm(bottom - top)) < 0.015

    def hand_over(self) -> Placement:
        """Put the cylinder between the fingers of the arm as it stands now, as
        :meth:`place` would for a probe there: an operator handing the object to the open
        gripper (physics checks of the grasp itself, without a reach)."""
        return self._put(*_gripper_frame(self.arm), True, 0.0)

    def _put(self, base, g, travel, reachable: bool, below_mm: float) -> Placement:
        w = self.cfg.workcell
        up = np.array([0.0, 0.0, 1.0])
        axis = up - (up @ travel) * travel
        axis /= np.linalg.norm(axis)
        tilt = math.degrees(math.acos(min(1.0, float(axis @ up)))) * (1 if travel[2] >= 0 else -1)
        grasp = base + 1e-3 * (w.grasp_depth_mm * g - below_mm * up)
        centre = grasp - 1e-3 * (0.5 * w.cylinder_length_mm - w.grasp_below_top_mm) * axis
        if not reachable:
            out = np.array([g[0], g[1], 0.0])
            centre = centre + OUT_OF_REACH_M * out / np.linalg.norm(out) + [0.0, 0.0, 0.3]
        self._stand(centre, axis)
        return Placement(centre_mm=tuple(float(v) * 1e3 for v in centre),
                         axis=tuple(float(v) for v in axis), tilt_deg=tilt,
                         reachable=reachable)

    def _plate_offset(self) -> float:
        """Distance (m) from the cylinder's centre to its plate's centre, along its axis."""
        return 0.5e-3 * self.cfg.workcell.cylinder_length_mm + _PLATE_HALF[2] + 2e-4

    def _stand(self, centre: np.ndarray, axis: np.ndarray) -> None:
        """The pedestal under ``centre`` (m), its plate square to ``axis``, and the
        cylinder on it, at rest (0.2 mm above the plate: the physics lets it down)."""
        d = self.arm.data
        q = _quat_z_to(axis)
        plate_c = centre - self._plate_offset() * axis
        d.mocap_pos[self._plate] = plate_c
        d.mocap_quat[self._plate] = q
        d.mocap_pos[self._column] = plate_c - np.array([0, 0, _COLUMN_HALF[2] + 0.004])
        d.mocap_quat[self._column] = [1.0, 0, 0, 0]
        self._set_free(centre, q)

    def _set_free(self, centre_m, quat) -> None:
        """Put the free cylinder at ``centre_m`` with orientation ``quat``, at rest."""
        d = self.arm.data
        d.qpos[self._qadr:self._qadr + 3] = centre_m
        d.qpos[self._qadr + 3:self._qadr + 7] = quat
        d.qvel[self._dadr:self._dadr + 6] = 0.0
        self.arm.mark_moved()

    def cylinder_pose(self) -> CylinderPose:
        """The cylinder's ground truth now: centre (mm) and axis (unit), arm clock."""
        self.arm.refresh()
        d = self.arm.data
        rot = d.xmat[self._body].reshape(3, 3)
        return CylinderPose(t_s=self.arm.now(),
                            centre_mm=tuple(float(v) * 1e3 for v in d.xpos[self._body]),
                            axis=tuple(float(v) for v in rot[:, 2]))

    def pads_touching(self) -> tuple[bool, bool]:
        """Whether each finger pad touches the cylinder now (a contact in the solver)."""
        self.arm.refresh()
        d = self.arm.data
        n = d.ncon
        pairs = {(int(a), int(b)) for a, b in zip(d.contact.geom1[:n], d.contact.geom2[:n])}
        return tuple((self._geom, pad) in pairs or (pad, self._geom) in pairs
                     for pad in self._pads)

    def close(self) -> None:
        if self._probe is not None:
            self._probe.close()
            self._probe = None

"""The simulated SoftArm as an MJCF string, built from the configuration (Table I).

World frame: metres inside MuJoCo (the config is in mm), z up, the arm suspended
from its top joint at ``plant.mount_height_mm``. At zero angles the arm hangs
straight down; positive pitch angles (joints 2-4) swing the links out towards +x
(at joint 1 = 0), so "upper arm swung out and elbow bent" is joints 2 and 3
positive.

    joint 1  shoulder, about the vertical axis
    joint 2  upper arm pitch    (link upper_arm_length_mm)
    joint 3  elbow / lower arm pitch (link lower_arm_length_mm)
    joint 4  wrist pitch        (link wrist_length_mm to the gripper base)
    joint 5  wrist roll, about the wrist link's axis (joints 4 and 5: a differential)
    gripper  palm, two fingers on slide joints, two spherical lamps on thin struts
             from the roll link, on a line perpendicular to the roll axis (along the
             fingers' travel, i.e. perpendicular to the pitch plane at roll 0), their
             midpoint on the roll axis lights.offset_mm above the gripper base.

The wrist is a differential (Fig. 10, paper IV-A): joint 4's hinge is the pitch about
aa', joint 5's the roll about bb', and neither has a tube pair of its own. Tube pairs
4 and 5 drive two fixed tendons, theta4 = pitch + roll and theta5 = pitch - roll (a
bevel differential), so pitch follows the sum of their turns and roll their
difference; changing P4 alone moves both, and +d on P4 with -d on P5 rolls the
gripper with little pitch. Joint angles (``joint_angles_deg``) stay pitch and roll.

Each tube pair has a ``general`` actuator (on its joint, or on its wrist tendon) with
an affine bias whose gain and bias
the simulator rewrites every control period (``arm.py``); the fingers have position
actuators. Contacts are disabled: nothing in the scene touches (joint limits stay),
except in the grasp demo's workcell (``workcell.py``: cylinder, pedestal, finger pads
and palm, and only those).
Materials have no specular highlight and shadows are off, so the lights are the
only bright regions of a frame.

Why the lamps sit where they do (measured with ``softarm characterize workspace``):
a camera loses a lamp when the palm, a finger or a strut lies between them, or when
it looks nearly along the line through both lamps (they merge). The lamps stand
lights.offset_mm back from the palm towards the wrist, and lights.separation_mm / 2
out from the axis, clear of the palm's 100 mm width and of the fingers below it; the
struts meet each lamp from the wrist side, so seen along the lamps' line they pass
above the lamp rather than across it; the line itself stays horizontal at roll 0
and the cameras look down on it (camera elevation ~30 deg), so it is never seen
end-on. Paper II-A.6: "two small lights fixed to the gripper"; IV: "on a line
perpendicular to its symmetry axis".
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from softarm_cli.config import CameraConfig, Config
from softarm_cli.geometry import camera_axes

JOINTS = ("j1", "j2", "j3", "j4", "j5")
ACTUATORS = ("a1", "a2", "a3", "a4", "a5")
# the wrist's bevel differential (Fig. 10): tube pairs 4 and 5 turn theta4 = pitch + roll
# and theta5 = pitch - roll; MuJoCo's fixed tendons give their torques back by the
# transpose, tau_pitch = tau4 + tau5, tau_roll = tau4 - tau5
WRIST_TENDONS = ("wrist_sum", "wrist_difference")
FINGER_JOINTS = ("finger1", "finger2")
FINGER_ACTUATORS = ("grip1", "grip2")
LIGHT_GEOMS = ("light1", "light2")
CAMERAS = ("camera1", "camera2")


def actuator_angles(q: Sequence[float]) -> list[float]:
    """The angle each tube pair turns (rad) at joint angles ``q`` (rad, joints 1-5):
    joints 1-3 directly, the wrist's pairs theta4 = pitch + roll, theta5 = pitch - roll
    (the differential of Fig. 10). Pure."""
    return [q[0], q[1], q[2], q[3] + q[4], q[3] - q[4]]


def _v(*xs: float) -> str:
    return " ".join(f"{x:.6g}" for x in xs)


def _camera(name: str, cam: CameraConfig) -> str:
    axes = camera_axes(cam.position_mm, cam.look_at_mm)
    right, up = axes.right, axes.up
    pos = np.asarray(cam.position_mm) * 1e-3
    return (f'<camera name="{name}" pos="{_v(*pos)}" xyaxes="{_v(*right, *up)}" '
            f'fovy="{cam.fovy_deg:.6g}"/>')


def build_mjcf(cfg: Config, workcell: bool = False) -> str:
    """The MJCF text of the arm, its cameras and a dim room, for MuJoCo (SI units).

    ``workcell``: add the grasp demo's cylinder, its pedestal, finger pads and the
    contacts between them (``workcell.py``); without it nothing in the scene touches."""
    pl = cfg.plant
    lt = cfg.lights
    mm = 1e-3
    h = pl.mount_height_mm * mm
    drop = pl.shoulder_length_mm * mm
    l2 = pl.upper_arm_length_mm * mm
    l3 = pl.lower_arm_length_mm * mm
    l4 = pl.wrist_length_mm * mm
    m = pl.link_mass_kg
    rng = [math.radians(x) for x in pl.joint_range_deg]
    damp = pl.joint_damping_nm_s_per_rad
    arm_ = pl.joint_armature_kg_m2
    finger_l = pl.finger_length_mm * mm
    finger_mass = 0.05 * pl.gripper_mass_kg
    palm_mass = pl.gripper_mass_kg - 2 * finger_mass
    half_open = 0.5 * pl.gripper_open_mm * mm
    half_closed = 0.5 * pl.gripper_closed_mm * mm
    # the servos stop the fingers short of their limits: an idle limit costs no solver work
    finger_lo, finger_hi = max(0.0, half_closed - 0.002), half_open + 0.002
    lights_z = -(l4 - lt.offset_mm * mm)  # in the roll body's frame (roll axis = -z)
    sep = 0.5 * lt.separation_mm * mm
    lr = lt.radius_mm * mm
    stalk_r = 0.0015
    palm_h = 0.04
    palm_x = 0.015  # half-thickness of the palm across the fingers' travel
    hub = 0.012  # the stalks start inside the roll link
    # the lamps' line: along the fingers' travel (roll frame y), perpendicular to the
    # roll axis; at roll 0 it stays horizontal whatever the pitch joints do, and the
    # cameras look down on it, so neither camera ever looks along it
    ax = np.array([0.0, 1.0, 0.0])
    cz = np.array([0.0, 0.0, lights_z])
    lamp1, lamp2 = cz - sep * ax, cz + sep * ax
    # struts from the roll link, 45 deg back towards the wrist, onto each lamp's top:
    # seen along the lamps' line they pass above the lamps instead of across them
    up = np.array([0.0, 0.0, 1.0])
    s1a, s1b = cz - hub * ax + (sep - hub) * up, cz - sep * ax + 0.7 * lr * up
    s2a, s2b = cz + hub * ax + (sep - hub) * up, cz + sep * ax + 0.7 * lr * up
    off_w = max(cfg.camera1.width_px, cfg.camera2.width_px)
    off_h = max(cfg.camera1.height_px, cfg.camera2.height_px)
    samples = max(cfg.camera1.antialias_samples, cfg.camera2.antialias_samples)
    if workcell:
        from softarm_cli.arm.sim import workcell as wc

        option, option_attr = "", wc.option_attributes(cfg)
        assets = wc.asset_mjcf(cfg)
        scene = wc.world_mjcf(cfg)
        pads = [wc.pad_mjcf(cfg, i, finger_l) for i in range(2)]
        palm_contact, floor_contact = wc.PALM_CONTACT, wc.FLOOR_CONTACT
        grip = wc.clamp_mjcf(cfg, FINGER_ACTUATORS, FINGER_JOINTS, finger_hi)
    else:
        option, option_attr = '<flag contact="disable"/>', ""
        assets = scene = palm_contact = floor_contact = ""
        pads = ["", ""]
        grip = "\n    ".join(
            f'<position name="{a}" joint="{j}" kp="300" ctrlrange="0 {finger_hi:.6g}"/>'
            for a, j in zip(FINGER_ACTUATORS, FINGER_JOINTS))

    def jnt(i: int, axis: str) -> str:
        return (f'<joint name="{JOINTS[i]}" type="hinge" axis="{axis}" '
                f'range="{-rng[i]:.6g} {rng[i]:.6g}" damping="{damp[i]:.6g}" '
                f'armature="{arm_[i]:.6g}"/>')

    lights_block = f"""
                <geom name="stalk1" type="cylinder" fromto="{_v(*s1a, *s1b)}" size="{stalk_r:.6g}" material="joint" mass="0"/>
                <geom name="stalk2" type="cylinder" fromto="{_v(*s2a, *s2b)}" size="{stalk_r:.6g}" material="joint" mass="0"/>
                <geom name="{LIGHT_GEOMS[0]}" type="sphere" pos="{_v(*lamp1)}" size="{lr:.6g}" material="lamp" mass="0"/>
                <geom name="{LIGHT_GEOMS[1]}" type="sphere" pos="{_v(*lamp2)}" size="{lr:.6g}" material="lamp" mass="0"/>"""
    # rods: link geometry carries the link's mass (inertia computed by MuJoCo)
    return f"""<mujoco model="softarm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{pl.timestep_s:.6g}" gravity="0 0 -9.81" integrator="implicitfast"{option_attr}>
    {option}
  </option>
  <visual>
    <global offwidth="{off_w}" offheight="{off_h}"/>
    <quality shadowsize="0" offsamples="{samples}"/>
    <headlight ambient="0.15 0.15 0.15" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
    <rgba haze="0 0 0 1"/>
  </visual>
  <asset>
    <material name="arm" rgba="0.32 0.32 0.34 1" specular="0" shininess="0" reflectance="0"/>
    <material name="joint" rgba="0.22 0.22 0.24 1" specular="0" shininess="0" reflectance="0"/>
    <material name="floor" rgba="0.12 0.12 0.12 1" specular="0" shininess="0" reflectance="0"/>
    <material name="wall" rgba="0.06 0.06 0.07 1" specular="0" shininess="0" reflectance="0"/>
    <material name="lamp" rgba="1 1 1 1" emission="1" specular="0"/>{assets}
  </asset>
  <default>
    <geom contype="0" conaffinity="0" material="arm"/>
    <general ctrllimited="false" forcelimited="false"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="12 12 3" material="floor"{floor_contact}/>
    <geom name="ceiling_beam" type="box" pos="0 0 {h + 0.06:.6g}" size="0.25 0.06 0.04" material="joint" mass="0"/>
    {_camera(CAMERAS[0], cfg.camera1)}
    {_camera(CAMERAS[1], cfg.camera2)}
    <body name="mount" pos="0 0 {h:.6g}">
      <body name="shoulder">
        {jnt(0, "0 0 1")}
        <geom name="shoulder" type="capsule" fromto="0 0 0 0 0 {-drop:.6g}" size="0.045" mass="{m[0]:.6g}"/>
        <body name="upper_arm" pos="0 0 {-drop:.6g}">
          {jnt(1, "0 -1 0")}
          <geom name="j2_hub" type="cylinder" fromto="0 -0.05 0 0 0.05 0" size="0.05" material="joint" mass="0"/>
          <geom name="upper_arm" type="capsule" fromto="0 0 0 0 0 {-l2:.6g}" size="0.035" mass="{m[1]:.6g}"/>
          <body name="lower_arm" pos="0 0 {-l2:.6g}">
            {jnt(2, "0 -1 0")}
            <geom name="j3_hub" type="cylinder" fromto="0 -0.045 0 0 0.045 0" size="0.045" material="joint" mass="0"/>
            <geom name="lower_arm" type="capsule" fromto="0 0 0 0 0 {-l3:.6g}" size="0.03" mass="{m[2]:.6g}"/>
            <body name="wrist" pos="0 0 {-l3:.6g}">
              {jnt(3, "0 -1 0")}
              <geom name="j4_hub" type="cylinder" fromto="0 -0.035 0 0 0.035 0" size="0.035" material="joint" mass="0"/>
              <geom name="wrist" type="capsule" fromto="0 0 0 0 0 {-(0.55 * l4):.6g}" size="0.022" mass="{m[3]:.6g}"/>
              <body name="roll">
                {jnt(4, "0 0 -1")}
                <geom name="roll" type="capsule" fromto="0 0 {-(0.55 * l4):.6g} 0 0 {lights_z + 0.02:.6g}" size="0.016" mass="{m[4]:.6g}"/>
                <geom name="neck" type="cylinder" fromto="0 0 {lights_z + 0.02:.6g} 0 0 {-l4:.6g}" size="0.01" mass="0"/>
{lights_block}
                <body name="gripper" pos="0 0 {-l4:.6g}">
                  <geom name="palm" type="box" pos="0 0 {-palm_h / 2:.6g}" size="{palm_x:.6g} {half_open + 0.01:.6g} {palm_h / 2:.6g}" mass="{palm_mass:.6g}"{palm_contact}/>
                  <body name="finger1" pos="0 0 {-palm_h:.6g}">
                    <joint name="{FINGER_JOINTS[0]}" type="slide" axis="0 1 0" range="{finger_lo:.6g} {finger_hi:.6g}" damping="4"/>
                    <geom type="box" pos="0 0 {-finger_l / 2:.6g}" size="0.012 0.006 {finger_l / 2:.6g}" mass="{finger_mass:.6g}"/>{pads[0]}
                  </body>
                  <body name="finger2" pos="0 0 {-palm_h:.6g}">
                    <joint name="{FINGER_JOINTS[1]}" type="slide" axis="0 -1 0" range="{finger_lo:.6g} {finger_hi:.6g}" damping="4"/>
                    <geom type="box" pos="0 0 {-finger_l / 2:.6g}" size="0.012 0.006 {finger_l / 2:.6g}" mass="{finger_mass:.6g}"/>{pads[1]}
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    {scene}
  </worldbody>
  <tendon>
    <fixed name="{WRIST_TENDONS[0]}"><joint joint="{JOINTS[3]}" coef="1"/><joint joint="{JOINTS[4]}" coef="1"/></fixed>
    <fixed name="{WRIST_TENDONS[1]}"><joint joint="{JOINTS[3]}" coef="1"/><joint joint="{JOINTS[4]}" coef="-1"/></fixed>
  </tendon>
  <actuator>
    <general name="{ACTUATORS[0]}" joint="{JOINTS[0]}" gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    <general name="{ACTUATORS[1]}" joint="{JOINTS[1]}" gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    <general name="{ACTUATORS[2]}" joint="{JOINTS[2]}" gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    <general name="{ACTUATORS[3]}" tendon="{WRIST_TENDONS[0]}" gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    <general name="{ACTUATORS[4]}" tendon="{WRIST_TENDONS[1]}" gaintype="fixed" gainprm="1" biastype="affine" biasprm="0 0 0"/>
    {grip}
  </actuator>
</mujoco>
"""

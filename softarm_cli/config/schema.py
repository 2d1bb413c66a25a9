"""The config's sections: one frozen dataclass per TOML table, the whole :class:`Config`,
and the rules that involve more than one key (:func:`validate_whole`). Every field
carries its unit in its name (``_psi``, ``_mm``, ``_s``, ``_deg``, ``_px``) or in its
help. A controller kind's own settings live beside its code (``Settings``, the table
``[controller.settings]``); the loader is config/machinery.py. Pure."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from softarm_cli.arm.limits import pressure_limits
from softarm_cli.config.fields import field_spec as _f
from softarm_cli.errors import ConfigError


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class RunConfig:
    seed: int = _f(1, "random seed of targets, initial network and plant noise", 0)
    steps: int = _f(1500, "learning steps of `softarm train`", 1, 10_000_000)
    out_dir: str = _f("recordings", "folder for default output files")
    snapshot_every: int = _f(100, "network snapshot attachment every K learning steps", 1)


@dataclass(frozen=True)
class ArmConfig:
    backend: str = _f("sim", "which arm: the MuJoCo simulator or a real arm on a serial port",
                      choices=("sim", "serial"))
    pressure_max_psi: float = _f(60.0, "largest pressure a tube may be given", 1.0, 100.0)
    pressure_bits: int = _f(11, "resolution of the servo-drive units' pressure command", 4, 16)
    total_pressure_psi: list = _f([60.0, 60.0, 60.0, 60.0, 60.0],
                                  "sum of the two tubes' pressures per joint (sets stiffness)",
                                  0.0, 100.0, length=5)
    home_pressure_psi: list = _f([30.0, 30.0, 30.0, 37.0, 37.0],
                                 "tube-1 pressure per joint of the safe resting posture "
                                 "(joints 4 and 5, the wrist's differential: P4 + P5 pitches "
                                 "it ~20 deg up, which keeps the gripper from pointing at a "
                                 "camera; P4 = P5: roll 0)",
                                 0.0, 100.0, length=5)
    port: str | tuple = _f("/dev/ttyUSB0", "serial port of the servo-drive units (backend = "
                           "serial): one shared line (units addressed 1-5), or a list of five, "
                           "one line per unit; a device path or a pyserial URL (socket://...)",
                           ports=5)
    baud: int = _f(9600, "serial baud rate of the servo-drive units", 300, 1_000_000)
    watchdog_s: float = _f(2.0, "a unit that hears nothing from the host for this long vents to "
                           "the home pressures (set on every unit at connect)", 0.05, 60.0)
    retries: int = _f(2, "serial requests are tried 1 + this many times (no reply, bad checksum, "
                      "checksum NAK) before the arm is stopped", 0, 20)
    reply_margin_s: float = _f(0.3, "added to the line time of a request and its reply (10 bits "
                               "a byte at arm.baud) before a reply counts as missing", 0.001, 10.0)
    slew_max_psi: float = _f(20.0, "largest change of a tube-1 pressure one serial command may "
                             "make; larger changes are sent as a ramp of commands", 0.1, 100.0)
    gripper_unit: int = _f(5, "the servo-drive unit that switches the gripper valves", 1, 5)
    # a list of tables, each {kind = "...", its parameters}, checked by _coerce_wrappers
    wrappers: tuple = field(default=(), metadata={
        "help": "changes to the plant, applied around the arm (innermost first), each "
                "{kind = NAME, its parameters}: e.g. [{kind = \"knock-camera\", camera = 1, "
                "dx_px = 4.0, dy_px = -3.0, at_s = 11000.0}]; kinds and parameters: "
                "docs/plant.md", "wrappers": True})


@dataclass(frozen=True)
class PlantConfig:
    """Rigid-body part of the simulated SoftArm (Table I of the paper)."""

    timestep_s: float = _f(0.002, "MuJoCo physics time step", 1e-4, 0.01)
    control_period_s: float = _f(0.01, "period at which the tube model updates the joint torques",
                                 1e-4, 0.1)
    mount_height_mm: float = _f(1900.0, "height of the top (shoulder) joint above the floor",
                                500.0, 5000.0)
    shoulder_length_mm: float = _f(150.0, "drop from joint 1 to joint 2", 0.0, 1000.0)
    upper_arm_length_mm: float = _f(410.0, "link from joint 2 to joint 3 (Table I)", 10.0, 2000.0)
    lower_arm_length_mm: float = _f(370.0, "link from joint 3 to joint 4 (Table I)", 10.0, 2000.0)
    wrist_length_mm: float = _f(270.0, "link from joint 4 to the gripper centre (Table I)",
                                10.0, 2000.0)
    link_mass_kg: list = _f([2.0, 3.0, 2.5, 1.0, 0.5],
                            "mass of the link each joint moves (shoulder .. wrist roll)",
                            0.01, 100.0, length=5)
    gripper_mass_kg: float = _f(1.0, "gripper with fingers", 0.01, 20.0)
    finger_length_mm: float = _f(100.0, "gripper finger length", 10.0, 500.0)
    gripper_open_mm: float = _f(80.0, "gap between the fingers when the gripper is open",
                                1.0, 500.0)
    gripper_closed_mm: float = _f(10.0, "gap between the fingers when the gripper is closed",
                                  0.0, 500.0)
    joint_range_deg: list = _f([60.0, 50.0, 50.0, 45.0, 90.0],
                               "symmetric mechanical range per joint (Table I)", 1.0, 180.0,
                               length=5)
    joint_damping_nm_s_per_rad: list = _f([6.0, 16.0, 7.0, 1.2, 0.1],
                                          "viscous damping per joint (low: the arm oscillates)",
                                          0.0, 1000.0, length=5)
    joint_armature_kg_m2: list = _f([0.05, 0.05, 0.03, 0.01, 0.005],
                                    "reflected inertia of sprocket and chain per joint",
                                    0.0, 10.0, length=5)


@dataclass(frozen=True)
class ActuatorConfig:
    """Rubbertuator pair per joint: eq. (1) theta = (l1 - l2)/(2 pi r), eq. (2) pull."""

    sprocket_radius_mm: list = _f([30.0, 30.0, 25.0, 20.0, 20.0], "sprocket radius r per joint "
                                  "(4 and 5: the wrist differential's two equal pairs)",
                                  1.0, 500.0, length=5)
    tube_diameter_mm: list = _f([41.0, 60.0, 45.0, 22.0, 22.0],
                                "effective tube diameter D before displacement (joints 2, 3: the "
                                "largest, so gravity bends the swung-out arm less)", 1.0, 500.0,
                                length=5)
    tube_length_mm: list = _f([250.0, 300.0, 250.0, 300.0, 300.0], "relaxed tube length L (4, "
                              "5: long enough that the wrist pairs pull over pitch +/- roll up "
                              "to ~85 deg)", 10.0, 5000.0, length=5)
    force_a: float = _f(16.0, "constant a of eq. (2) (F in N with P in Pa, D in m)", 0.0, 100.0)
    force_b: float = _f(9.0, "constant b of eq. (2); a tube stops pulling at eps = 1 - sqrt(b/a)",
                        0.0, 100.0)
    contraction_at_zero: float = _f(0.1, "contraction ratio of both tubes at joint angle 0",
                                    0.0, 0.2)
    valve_time_constant_s: float = _f(0.04, "first-order lag of the servo-valve pressure", 0.0,
                                      5.0)
    pressure_noise_psi: float = _f(0.02, "standard deviation of the pressure a valve delivers "
                                   "around each command (seeded)", 0.0, 10.0)


@dataclass(frozen=True)
class HysteresisConfig:
    """Prandtl-Ishlinskii operator on each joint's pressure: plays of several widths."""

    enabled: bool = _f(True, "turn the hysteresis on or off")
    play_half_width_psi: list = _f([0.15, 0.4, 1.0, 2.0, 4.0, 8.0],
                                   "half-widths of the play elements", 0.0, 100.0)
    play_weight: list = _f([0.06, 0.07, 0.08, 0.1, 0.13, 0.16],
                           "weights of the play elements (the rest is the elastic part)",
                           0.0, 1.0)


@dataclass(frozen=True)
class RelaxationConfig:
    """Creep after a pressure step (Fig. 5): exponential modes on the effective pressure."""

    enabled: bool = _f(True, "turn the creep on or off")
    fraction: list = _f([0.02, 0.03], "share of a pressure step each creep mode adds in the end",
                        0.0, 1.0)
    time_constant_s: list = _f([20.0, 120.0], "time constants of the creep modes at room "
                               "temperature (drift.ambient_c)", 0.01, 1e6)
    glass_transition_c: float = _f(-70.0, "glass transition of the tubes' rubber (natural "
                                   "rubber: about -70 C); anchors the WLF shift of the creep "
                                   "times with temperature", -150.0, 0.0)
    wlf_c1: float = _f(17.44, "WLF constant C1 at the glass transition (universal value, "
                       "Williams, Landel & Ferry 1955); 0 = creep times do not depend on "
                       "temperature", 0.0, 100.0)
    wlf_c2_c: float = _f(51.6, "WLF constant C2 at the glass transition, deg C (universal "
                         "value)", 1.0, 500.0)


@dataclass(frozen=True)
class DriftConfig:
    """Tube heating with use, cooling with rest (Fig. 6 and the paper's one-hour pause)."""

    enabled: bool = _f(True, "turn the thermal drift on or off")
    ambient_c: float = _f(20.0, "room temperature", -20.0, 60.0)
    heating_c_per_psi: float = _f(0.004, "temperature rise per psi of pressure change in a tube",
                                  0.0, 10.0)
    max_rise_c: float = _f(15.0, "temperature rise at which heating saturates", 0.0, 200.0)
    cooling_time_constant_s: float = _f(1200.0, "time constant of cooling towards ambient",
                                        1.0, 1e7)
    offset_psi_per_c: float = _f(0.125, "shift of the effective pressure per degree of warming",
                                 -10.0, 10.0)
    softening_per_c: float = _f(0.004, "relative loss of tube stiffness per degree of warming",
                                0.0, 0.1)


@dataclass(frozen=True)
class SettleConfig:
    velocity_deg_s: float = _f(0.2, "the arm counts as settled when every joint is slower",
                               1e-4, 100.0)
    hold_s: float = _f(0.2, "for this long", 0.0, 10.0)
    timeout_s: float = _f(6.0, "observe anyway after this long (and say so)", 0.01, 600.0)
    time_scale: float = _f(1.0, "multiplies the rates of creep and drift (1 = real time)",
                           1e-3, 1e6)
    rest_physics_s: float = _f(0.5, "physics run that ends a long rest of the simulated arm "
                               "(before it the slow states advance in closed form)", 0.01, 60.0)


CAMERA_REACH_MM = 100_000.0
CAMERA_MIN_SIGHT_MM = 1.0  # position and look-at closer than this give no line of sight


@dataclass(frozen=True)
class CameraConfig:
    # within 100 m of the origin: beyond it the arm is far below a pixel, and larger
    # numbers would overflow the camera's axes and MuJoCo's extent
    position_mm: list = _f([0.0, 0.0, 0.0], "camera position in the world frame",
                           -CAMERA_REACH_MM, CAMERA_REACH_MM, length=3)
    look_at_mm: list = _f([0.0, 0.0, 0.0], "point the line of sight passes through",
                          -CAMERA_REACH_MM, CAMERA_REACH_MM, length=3)
    fovy_deg: float = _f(30.0, "vertical field of view (25 mm lens; ~3 mm per px at 2 m)",
                         1.0, 170.0)
    width_px: int = _f(565, "image width", 16, 4096)
    height_px: int = _f(350, "image height", 16, 4096)
    antialias_samples: int = _f(0, "MSAA samples of the simulator's render (0 = off; 4 roughly "
                                "halves the lights' centroid error but renders ~3x slower)",
                                0, 16)
    source: str = _f("", "real camera for arm.backend = serial: a device index (0), a video file "
                     "or a stream URL (http://.../camera1.mjpg); empty: none")
    open_timeout_s: float = _f(5.0, "a real camera that does not open within this is an error",
                               0.1, 120.0)
    read_timeout_s: float = _f(2.0, "a real camera that delivers no frame within this is an error",
                               0.05, 120.0)
    flush_frames: int = _f(2, "a capture after settling returns the Nth frame that arrives after "
                           "it was asked for (older, buffered frames are stale)", 1, 100)


@dataclass(frozen=True)
class CcdConfig:
    """Sensor of both simulated cameras: a monochrome 2/3-inch interline CCD of the
    paper's class (Cohu 4810), read through an 8-bit frame grabber.

    Applied to every rendered frame (arm/sim/ccd.py): optical blur, then shot noise
    (Poisson, as its Gaussian limit) and read noise in electrons, then 8-bit
    quantisation. Seeded from the arm's seed."""

    enabled: bool = _f(True, "add the sensor's blur and noise to the rendered frames (false: "
                       "the ideal rendered image)")
    full_well_electrons: float = _f(20000.0, "electrons at grey level 255 (sets the shot "
                                    "noise: sigma = sqrt(signal electrons))", 1.0, 1e7)
    read_noise_electrons: float = _f(50.0, "read noise of sensor and video chain, electrons "
                                     "rms (0.64 grey levels at the default full well)",
                                     0.0, 1e5)
    blur_sigma_px: float = _f(0.5, "standard deviation of the Gaussian optical blur (lens and "
                              "pixel aperture), px; 0 = none", 0.0, 10.0)


@dataclass(frozen=True)
class LightsConfig:
    separation_mm: float = _f(200.0, "distance between the two gripper lamps (each on a strut "
                              "from the roll link, clear of the palm's 100 mm width)", 1.0, 1000.0)
    radius_mm: float = _f(10.0, "radius of each spherical lamp", 0.5, 100.0)
    offset_mm: float = _f(35.0, "distance of the lights' midpoint (on the roll axis) back from "
                          "the gripper base, towards the wrist", 0.0, 500.0)


@dataclass(frozen=True)
class VisionConfig:
    threshold: int = _f(200, "grey level (0-255) above which a pixel belongs to a light", 1, 254)
    min_area_px: int = _f(3, "smallest bright region that counts as a light", 1, 10000)
    max_area_px: int = _f(2000, "largest bright region that counts as one light", 1, 1_000_000)
    window_margin_px: int = _f(3, "px around a bright region over which its sub-pixel centroid "
                               "is weighted (catches the anti-aliased edge)", 1, 50)
    noise_floor_sigma: float = _f(2.0, "centroid weight = max(I - background - this x noise, 0); "
                                  "background and noise from the window's border", 0.0, 20.0)
    edge_floor_fraction: float = _f(0.1, "centroid weights also start this fraction of the way "
                                    "from the background to the light's peak (ignores dim "
                                    "structure touching a light)", 0.0, 0.9)
    merged_elongation: float = _f(1.6, "a lone region whose principal-axis ratio is at least this "
                                  "is two merged lights", 1.0, 100.0)
    min_brightness_ratio: float = _f(0.7, "two lights whose summed brightness ratio (fainter / "
                                     "brighter) is below this: one is partly hidden (missing)",
                                     0.0, 1.0)


@dataclass(frozen=True)
class NetworkConfig:
    """Neural map of section III-B: neurons with w_k, P_k and Jacobians A_k."""

    neurons: int = _f(200, "number of neurons N", 2, 100_000)
    sigma: float = _f(5.0, "rank scale of the learning neighbourhood e^{-r/sigma} (eq. 4)",
                      0.01, 1000.0)
    gamma: float = _f(9.0, "time scale of the learning rate e^{-sqrt(t)/gamma} (eq. 4)",
                      0.01, 1e6)
    epsilon: float = _f(0.1, "Jacobian learning rate of eq. (11)", 0.0, 1.0)
    average_ranks: int = _f(50, "S: ranks averaged in the coarse and fine moves (eq. 6, 8)",
                            0, 100_000)
    alpha_scale: float = _f(5.0, "alpha(r) = e^{-r/alpha_scale} (eq. 6, 8)", 0.01, 1000.0)
    weight_cutoff: float = _f(1e-6, "ranks whose weight e^{-r/sigma} is below this are not updated",
                              0.0, 0.5)
    min_dv_px: float = _f(0.3, "no Jacobian update when |dv| is below this", 0.0, 100.0)
    jacobian_init_scale: float = _f(0.3, "initial |A| relative to pressure range / pixel range",
                                    0.0, 100.0)
    edge_max_age: int = _f(30, "competitive Hebbian edges not refreshed in this many wins of "
                           "either end neuron are dropped", 1, 1_000_000)
    init_targets: int = _f(0, "0: w starts uniform over the central half of each image (the "
                           "paper's random start); K > 0: w starts at K observed target "
                           "positions (babbling; pressures stay random)", 0, 100_000)
    init_spread_px: float = _f(3.0, "with init_targets: random spread of w around the observed "
                               "targets", 0.0, 1000.0)


@dataclass(frozen=True)
class ControllerConfig:
    """Which controller position control learns with, found by name among the installed
    kinds (softarm_cli/controllers.py: the built-ins and the ``softarm.controllers``
    entry points), and that kind's own settings: the table ``[controller.settings]``,
    a frozen dataclass the kind declares beside its code (``Settings``), checked on
    load like every other key. The paper's map keeps its settings in [network]."""

    kind: str = _f("neural-map", "position controller, an installed kind: neural-map (the "
                   "paper's map), neural-map+ (the map with the components of "
                   "[controller.settings]), broyden (one global Jacobian, Broyden's rule), "
                   "table (locally weighted regression over a memory), or a plug-in's; "
                   "`softarm check controller NAME` checks one")
    settings: Any = _f(None, "the kind's own settings (its Settings dataclass)",
                       settings_of="kind")


@dataclass(frozen=True)
class ToleranceConfig:
    """Eq. (13): tol(t) = floor + amplitude * exp(-t^2 / time_scale), max-norm in px."""

    floor_px: float = _f(1.51, "the tolerance once the schedule has decayed (t > ~250)", 0.01,
                         1000.0)
    amplitude_px: float = _f(150.0, "extra tolerance at t = 0", 0.0, 10000.0)
    time_scale: float = _f(5000.0, "the t^2 scale of the decay", 1.0, 1e9)


@dataclass(frozen=True)
class FineMoveConfig:
    extra_after: int = _f(5, "after this many fine moves short of tolerance, add an extra move",
                          1, 1000)
    extra_scale: float = _f(0.5, "extra move = this x the last fine move's dP", 0.0, 10.0)
    max_moves: int = _f(30, "cap on fine (and extra) moves per target", 1, 10000)


@dataclass(frozen=True)
class ApproachConfig:
    """The approach from below, a choice of the move for every controller kind: the
    coarse move takes every joint, a fine move every joint whose pressure falls, first
    ``below_psi`` under its new pressure, holds ``hold_s`` there, then goes up to it, so
    that the tubes' hysteresis is on its rising branch whatever came before
    (sessions/observe.py, ``Observer.approach``). 0 psi: the paper's direct moves."""

    below_psi: float = _f(0.0, "every move reaches its pressures from this far below (psi; "
                          "0: the paper's direct moves; neural-map+ is measured at 16)",
                          0.0, 100.0)
    hold_s: float = _f(0.25, "how long (s) the pressures below are held before the move goes "
                       "up to its own (long enough for the valves to get there, not for the "
                       "arm to settle)", 0.0, 10.0)


@dataclass(frozen=True)
class TargetsConfig:
    pressure_min_psi: list = _f([13.0, 22.0, 46.0], "lowest target pressure of joints 1-3 "
                                "(elbow bent >= ~20 deg: never straight)", 0.0, 100.0, length=3)
    pressure_max_psi: list = _f([47.0, 56.0, 54.0], "highest target pressure of joints 1-3",
                                0.0, 100.0, length=3)
    start: str = _f("target", "posture before the coarse move: the target's (paper) or random",
                    choices=("target", "random"))


@dataclass(frozen=True)
class GraspConfig:
    """`softarm grasp train` (paper section IV): the orientation network beside the position
    one. The orientation input is the unit 4-vector o between the lights (both cameras);
    its error is given in px as the largest |o_target,i - o_i| times the target's light
    separation (px, 4-norm over both cameras): the error of the vector between the lights
    at the target's length (~1 px per degree of roll)."""

    steps: int = _f(800, "learning steps of `softarm grasp train` (paper IV-C: 800)", 1,
                    10_000_000)
    rate_time_scale: float = _f(100.0, "time scale T of the orientation learning rate "
                                "e^{-t/T} (IV-C's gamma; not [network]'s gamma, whose rate "
                                "is e^{-sqrt(t)/gamma})", 0.01, 1e6)
    sigma: float = _f(5.0, "rank scale of the orientation neighbourhood e^{-r/sigma}", 0.01,
                      1000.0)
    epsilon: float = _f(0.1, "orientation Jacobian learning rate of eq. (11)", 0.0, 1.0)
    min_dv: float = _f(0.004, "no orientation Jacobian update when |do| (unit 4-vector) is below "
                       "this (~0.13 px of a light at 33 px from the midpoint)", 0.0, 1.0)
    jacobian_init_scale: float = _f(0.3, "initial |A| of the orientation network relative to "
                                    "the joint-4 pressure range / orientation range", 0.0, 100.0)
    init_spread: float = _f(0.3, "orientation neurons start uniform within this of the home "
                            "orientation in each component (unit 4-vector)", 0.001, 2.0)
    roll_span_psi: float = _f(8.0, "grasp targets: joint 4 gets a random pressure within this of "
                              "its home pressure, joint 5 the opposite change (a pure roll; "
                              "~3.5 deg of roll per psi, so about +/-28 deg)", 0.0, 100.0)
    tolerance_floor_px: float = _f(1.51, "orientation tolerance once its schedule has decayed, "
                                   "px (as eq. 13)", 0.01, 1000.0)
    tolerance_amplitude_px: float = _f(30.0, "extra orientation tolerance at t = 0, px", 0.0,
                                       10000.0)
    tolerance_time_scale: float = _f(5000.0, "the t^2 scale of the orientation tolerance's "
                                     "decay", 1.0, 1e9)


@dataclass(frozen=True)
class ViewConfig:
    history_frames: int = _f(200, "camera frames the live Rerun view keeps", 1, 1_000_000)
    map_every: int = _f(1, "log the neural map every K learning steps", 1, 1_000_000)
    encode_frames: bool = _f(True, "PNG-encode live camera frames before logging them "
                             "(~0.6 ms a frame; far less viewer memory and .rrd size)")
    trajectory_moves: int = _f(100, "gripper positions the 3D view's trajectory line shows",
                               2, 1_000_000)
    web_port: int = _f(9090, "HTTP port of the served Rerun web viewer (--view serve)",
                       1, 65535)
    grpc_port: int = _f(9876, "gRPC port the served Rerun viewer reads its data from",
                        1, 65535)


FRAME_MODES = ("video", "png", "none")


@dataclass(frozen=True)
class RecordConfig:
    """What a recording keeps besides the events every report reads."""

    frames: str = _f("video", "how both camera frames of every observation are stored: \"video\" "
                     "(H.264 per camera: ~42 MB for 1500 steps, the lights found in it move "
                     "~0.02 px), \"png\" (lossless, for vision work: ~0.8 GB) or \"none\" (the "
                     "lights found and every other event are kept, the images not: ~17 MB; "
                     "report, evaluate and resume still work, replay shows no frames)",
                     choices=FRAME_MODES)

    # Older spellings, still read in configs, sweep specs and the recorded configs of
    # older recordings: old key -> (new key, {old value: new value}).
    RENAMED = {"camera_frames": ("frames", {True: "png", False: "none"})}

    @classmethod
    def rename(cls, key: str, value: Any, where: str) -> tuple[str, Any]:
        """(key, value) in today's spelling; an old key's value is checked first."""
        if key not in cls.RENAMED:
            return key, value
        new, values = cls.RENAMED[key]
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r} (record.{key} "
                              f"is the old spelling of record.{new})")
        return new, values[value]

    @classmethod
    def upgrade(cls, table: dict, where: str) -> dict:
        """A ``[record]`` table with old keys in today's spelling. Both spellings in one
        table must agree (``camera_frames = true`` agrees with any stored frames)."""
        out = {k: v for k, v in table.items() if k not in cls.RENAMED}
        for old in cls.RENAMED.keys() & table.keys():
            new, value = cls.rename(old, table[old], f"{where}.{old}")
            if new in out and (out[new] == "none") != (value == "none"):
                raise ConfigError(f"{where}: {old} = {str(table[old]).lower()} contradicts "
                                  f"{new} = {out[new]!r}; give {new} alone (allowed: "
                                  f"{', '.join(FRAME_MODES)})")
            out.setdefault(new, value)
        return out


@dataclass(frozen=True)
class EmulatorConfig:
    """`softarm emulate`: the simulated arm behind a pseudo-terminal and MJPEG cameras."""

    time_scale: float = _f(10.0, "simulated seconds per wall second; the serial line stays paced "
                           "at arm.baud in wall time (at 10 the line looks 10x slower to the arm)",
                           0.01, 1000.0)
    lines: int = _f(1, "1: one shared line, units addressed 1-5; 5: one pseudo-terminal per unit",
                    1, 5)
    fps: float = _f(15.0, "frames per wall second each MJPEG camera stream sends", 0.5, 120.0)
    http_port: int = _f(0, "port of the MJPEG camera server on 127.0.0.1 (0: any free port)",
                        0, 65535)
    jpeg_quality: int = _f(95, "JPEG quality of the camera streams", 10, 100)
    workcell: bool = _f(False, "host the grasp demo's cylinder and pedestal in the simulated "
                        "arm, with the control channel on the camera server "
                        "(docs/workcell-channel.md)")


@dataclass(frozen=True)
class WorkcellConfig:
    """`softarm grasp demo`: the cylinder, its pedestal, the gripper's clamp and the contacts.

    Only a grasp scene builds these into the simulator (the position experiment has no
    contacts at all). Contact values after mujoco_menagerie's robotiq_2f85 and
    MetaWorld's pick-place (shared/reference/grasp-serial-notes.md)."""

    cylinder_diameter_mm: float = _f(44.0, "diameter of the cylinder to grasp", 20.0, 70.0)
    cylinder_length_mm: float = _f(120.0, "length of the cylinder to grasp", 40.0, 200.0)
    cylinder_mass_kg: float = _f(0.3, "mass of the cylinder", 0.01, 2.0)
    cylinder_grey: float = _f(0.95, "diffuse grey of the cylinder (0-1; rendered well below the "
                              "lights' vision.threshold, well above the arm's grey)", 0.3, 0.95)
    pedestal_grey: float = _f(0.12, "diffuse grey of the pedestal (0-1; darker than the cylinder)",
                              0.0, 0.5)
    place_margin: float = _f(0.2, "the cylinder is placed where the arm reaches at target "
                             "pressures this fraction of each joint's targets range away from "
                             "either end (inside the learned workspace, not at its edge)",
                             0.0, 0.45)
    max_tilt_deg: float = _f(12.0, "largest lean of the cylinder's axis from vertical, "
                             "sideways to the arm (the roll the gripper must match)", 1.0, 20.0)
    wrist_pitch_deg: float = _f(13.8, "the wrist's pitch at the grasp reaches' P4 + P5 (measured "
                                "on the parked arm); sets the approach direction the demo "
                                "plans with", -45.0, 45.0)
    detect_min_grey: int = _f(58, "grey level from which a pixel may belong to the cylinder's "
                              "silhouette (above the arm and pedestal, below the lights)", 1, 254)
    detect_min_area_px: int = _f(40, "smallest silhouette that counts as the cylinder", 1)
    detect_min_elongation: float = _f(1.3, "a silhouette rounder than this (length / width) is "
                                      "an occluded cylinder", 1.0, 20.0)
    max_redraws: int = _f(5, "a placement the cameras cannot find, or the grasp plan cannot use, "
                          "is drawn again (a person is asked again) at most this often per "
                          "trial", 0, 50)
    control_url: str = _f("", "the workcell's control channel on a serial rig (softarm emulate "
                          "--workcell prints it: http://127.0.0.1:PORT/workcell); empty: a "
                          "person places the cylinder at the prompts")
    friction: float = _f(1.0, "sliding friction of pads, cylinder and pedestal", 0.1, 3.0)
    torsional_friction: float = _f(0.01, "torsional friction (condim 4 on the cylinder)",
                                   0.0, 0.5)
    solref_time_s: float = _f(0.004, "contact solref time constant (at least 2x plant.timestep_s)",
                              0.0005, 0.1)
    impratio: float = _f(10.0, "friction-to-normal impedance ratio (elliptic cones)", 1.0, 100.0)
    noslip_iterations: int = _f(3, "noslip solver iterations against creep of a held object",
                                0, 50)
    clamp_force_n: float = _f(25.0, "force of each finger of the pneumatic clamp", 1.0, 200.0)
    grasp_depth_mm: float = _f(85.0, "cylinder axis distance from the gripper base (palm) at the "
                               "grasp, along the gripper axis", 50.0, 140.0)
    grasp_below_top_mm: float = _f(30.0, "the fingers close this far below the cylinder's top "
                                   "(along its axis)", 10.0, 100.0)
    descent_mm: float = _f(70.0, "pre-grasp point this far above the grasp; the fingers descend "
                           "from there to straddle the cylinder, and lift back to it", 20.0,
                           300.0)
    orientation_tolerance_px: float = _f(4.0, "the demo's orientation tolerance, px (~1 px per "
                                         "deg of roll): the pads close on the cylinder within "
                                         "a few degrees; the grasp plan's lights' line is only "
                                         "as good as its approach direction (~1-2 deg)",
                                         0.1, 100.0)
    hold_s: float = _f(2.0, "hold after the lift, full physics", 0.1, 60.0)
    success_lift_mm: float = _f(50.0, "a grasp succeeds with the cylinder this far above its "
                                "start after the hold", 1.0, 300.0)
    judge_slip_mm: float = _f(10.0, "the cameras' judgement: the cylinder's silhouette may move "
                              "this far relative to the lights' midpoint over the hold (converted "
                              "to px at the cylinder's depth in each camera; ~3 px at 2 m)",
                              1.0, 100.0)


@dataclass(frozen=True)
class Config:
    run: RunConfig = field(default_factory=RunConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    hysteresis: HysteresisConfig = field(default_factory=HysteresisConfig)
    relaxation: RelaxationConfig = field(default_factory=RelaxationConfig)
    drift: DriftConfig = field(default_factory=DriftConfig)
    settle: SettleConfig = field(default_factory=SettleConfig)
    # 2.05 m from the middle of the target workspace, 45 deg either side of the arm's
    # reach (+x), 32 deg above it: lines of sight 74 deg apart (paper II-A6: "about
    # 2 m", "approximately right angles"). Looking down on the lamps' line keeps
    # either camera from seeing it end-on; ~3.1 mm per px at the workspace's middle.
    camera1: CameraConfig = field(default_factory=lambda: CameraConfig(
        position_mm=(1789.0, -1229.0, 2336.0), look_at_mm=(560.0, 0.0, 1250.0)))
    camera2: CameraConfig = field(default_factory=lambda: CameraConfig(
        position_mm=(1789.0, 1229.0, 2336.0), look_at_mm=(560.0, 0.0, 1250.0)))
    ccd: CcdConfig = field(default_factory=CcdConfig)
    lights: LightsConfig = field(default_factory=LightsConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    tolerance: ToleranceConfig = field(default_factory=ToleranceConfig)
    fine: FineMoveConfig = field(default_factory=FineMoveConfig)
    approach: ApproachConfig = field(default_factory=ApproachConfig)
    targets: TargetsConfig = field(default_factory=TargetsConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    view: ViewConfig = field(default_factory=ViewConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)
    workcell: WorkcellConfig = field(default_factory=WorkcellConfig)



def validate_whole(cfg: Config, source: str) -> None:
    """Checks that involve more than one key."""
    h = cfg.hysteresis
    if len(h.play_half_width_psi) != len(h.play_weight):
        raise ConfigError(f"{source}: hysteresis.play_weight needs one weight per play half-width "
                          f"({len(h.play_half_width_psi)}), got {len(h.play_weight)}")
    if sum(h.play_weight) >= 1.0:
        raise ConfigError(f"{source}: hysteresis.play_weight must sum to less than 1 "
                          f"(the rest is the elastic part), got {sum(h.play_weight):.3g}")
    r = cfg.relaxation
    if len(r.fraction) != len(r.time_constant_s):
        raise ConfigError(f"{source}: relaxation.fraction and relaxation.time_constant_s "
                          "need the same length")
    t = cfg.targets
    for j, (lo, hi) in enumerate(zip(t.pressure_min_psi, t.pressure_max_psi)):
        if lo > hi:
            raise ConfigError(f"{source}: targets.pressure_min_psi[{j}] = {lo} exceeds "
                              f"targets.pressure_max_psi[{j}] = {hi}")
        if hi > cfg.arm.pressure_max_psi:
            raise ConfigError(f"{source}: targets.pressure_max_psi[{j}] = {hi} exceeds "
                              f"arm.pressure_max_psi = {cfg.arm.pressure_max_psi}")
    pmax = cfg.arm.pressure_max_psi
    for j, tot in enumerate(cfg.arm.total_pressure_psi):
        if tot > 2 * pmax:
            raise ConfigError(f"{source}: arm.total_pressure_psi[{j}] = {tot} leaves no allowed "
                              f"pressure: both tubes must be at most arm.pressure_max_psi = "
                              f"{pmax}, so the total may be at most {2 * pmax:g}")
    lo, hi = pressure_limits(cfg.arm)
    for j, p in enumerate(cfg.arm.home_pressure_psi):
        if not lo[j] <= p <= hi[j]:
            raise ConfigError(f"{source}: arm.home_pressure_psi[{j}] = {p} is outside joint "
                              f"{j + 1}'s allowed {lo[j]:g} .. {hi[j]:g} psi (both tubes within "
                              f"0 .. arm.pressure_max_psi, their sum arm.total_pressure_psi)")
    for j, (tlo, thi) in enumerate(zip(t.pressure_min_psi, t.pressure_max_psi)):
        if tlo < lo[j] or thi > hi[j]:
            raise ConfigError(f"{source}: targets.pressure_min_psi/max_psi[{j}] = {tlo}..{thi} "
                              f"leaves joint {j + 1}'s allowed {lo[j]:g} .. {hi[j]:g} psi")
    span = cfg.grasp.roll_span_psi
    for j in (3, 4):  # joint 5 compensates joint 4: both swing by the span about home
        home = cfg.arm.home_pressure_psi[j]
        if home - span < lo[j] or home + span > hi[j]:
            raise ConfigError(f"{source}: grasp.roll_span_psi = {span:g} takes joint {j + 1} to "
                              f"{home - span:g}..{home + span:g} psi (home {home:g}), outside "
                              f"its allowed {lo[j]:g} .. {hi[j]:g} psi")
    for name in ("camera1", "camera2"):
        cam = getattr(cfg, name)
        sight = math.dist(cam.position_mm, cam.look_at_mm)
        if sight < CAMERA_MIN_SIGHT_MM:
            raise ConfigError(f"{source}: {name}.look_at_mm {list(cam.look_at_mm)} is "
                              f"{sight:g} mm from {name}.position_mm: the camera has no line "
                              f"of sight; put them at least {CAMERA_MIN_SIGHT_MM:g} mm apart")
    w = cfg.workcell
    if w.success_lift_mm > w.descent_mm:
        raise ConfigError(f"{source}: workcell.success_lift_mm = {w.success_lift_mm:g} exceeds "
                          f"workcell.descent_mm = {w.descent_mm:g}: the lift goes back up to the "
                          "pre-grasp point, so no grasp could succeed")
    if w.grasp_below_top_mm > w.cylinder_length_mm / 2:
        raise ConfigError(f"{source}: workcell.grasp_below_top_mm = {w.grasp_below_top_mm:g} is "
                          "more than half of workcell.cylinder_length_mm: the grasp would be "
                          "below the cylinder's middle")
    if w.solref_time_s < 2 * cfg.plant.timestep_s:
        raise ConfigError(f"{source}: workcell.solref_time_s = {w.solref_time_s:g} s is less than "
                          f"twice plant.timestep_s = {cfg.plant.timestep_s:g} s: MuJoCo's contacts "
                          "need a time constant of at least two time steps")
    url = cfg.workcell.control_url
    if url and not (url.startswith("http://") or url.startswith("https://")):
        raise ConfigError(f"{source}: workcell.control_url = {url!r}: allowed an http:// URL "
                          "(softarm emulate --workcell prints it) or empty (a person places "
                          "the cylinder)")
    if cfg.emulator.lines not in (1, 5):
        raise ConfigError(f"{source}: emulator.lines = {cfg.emulator.lines}: allowed 1 (one shared "
                          "line) or 5 (one per unit)")
    if cfg.plant.control_period_s < cfg.plant.timestep_s:
        raise ConfigError(f"{source}: plant.control_period_s must be at least plant.timestep_s")


def pressure_step_psi(cfg: Config) -> float:
    """One least-significant bit of the servo-drive units' pressure command, psi."""
    return cfg.arm.pressure_max_psi / (2 ** cfg.arm.pressure_bits - 1)

"""``SimArm``: the simulated SoftArm behind the ``Arm`` protocol (MuJoCo + tube model).

Time: the arm's clock is simulated time (s). Every call advances it and blocks only
for the computation, never for wall time.

Physics loop: per control period (``plant.control_period_s``) Python advances the
tube model (valve lag, hysteresis, creep, heating) and hands MuJoCo the local
linearisation of the tubes' torque about the present angle theta_0,

    tau(theta) ~= tau(theta_0) + tau'(theta_0) (theta - theta_0),

as a ``general`` actuator with an affine bias (ctrl = tau - tau' theta_0, bias =
tau' theta, theta the actuator's length: the joint angle, or for the wrist's
differential pair pitch +/- roll, see ``model.py``); MuJoCo then runs ``nstep`` physics steps in C with gravity, link
coupling, joint damping and limits. Nothing Python runs per physics step.

``rest`` advances the slow states (creep, cooling) in closed form, moves the resting
arm to the static equilibrium that moved with them, and checks it with a short
physics run, so an hour costs about the same as a second.

Cameras: each camera has its own MuJoCo renderer, created in and only ever used by
its own worker thread (an EGL context is current in one thread at a time). The scene
is filled from ``data`` in the caller's thread, then both cameras render, turn the
RGB into grey and pass it through the CCD model (``ccd.py``) at the same time:
``mjr_render``/``mjr_readPixels`` and the numpy/OpenCV work release the GIL, so
the two frames use both cores. Each camera's sensor noise has its own generator
(spawned from the arm's seed), so frames do not depend on thread timing.

The thread layout follows the CPUs the thread that builds the arm may run on
(``os.sched_getaffinity``): with two or more, the cameras render on their worker
threads as above; with one (a sweep's worker given one core of its own, ``taskset -c
0 softarm train``) both render in turn on the caller's thread, where worker threads
would only take turns on that core and cost the hand-overs. Then the renderers belong
to the thread of the first ``capture``, which must make every capture (as the
session's thread does). The frames are the same bit for bit either way.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

import cv2
import mujoco
import numpy as np

from softarm_cli.arm.limits import check_pressures, pressure_counts, pressure_limits
from softarm_cli.arm.protocol import Frames, GroundTruth, PressureCommand, SettleResult
from softarm_cli.arm.sim.ccd import CcdSensor
from softarm_cli.arm.sim.model import (ACTUATORS, CAMERAS, FINGER_ACTUATORS, JOINTS,
                                       LIGHT_GEOMS, actuator_angles, build_mjcf)
from softarm_cli.arm.sim.tubes import TubeModel
from softarm_cli.config import Config
from softarm_cli.errors import ArmError
from softarm_cli.geometry import CameraAxes, project_pinhole
from softarm_cli.machine import usable_cpus

_RAD2DEG = 180.0 / math.pi


class SimArm:
    """A simulated SoftArm (MuJoCo). Implements ``softarm_cli.arm.protocol.Arm``.

    ``seed`` drives the small random scatter of the valves' delivered pressure
    (``actuator.pressure_noise_psi`` per command) and the cameras' sensor noise
    (``ccd.*``), each from its own stream. Extras outside the protocol:
    ``timings`` (cumulative wall seconds of "physics" and "render"),
    ``physics_steps`` (MuJoCo steps taken), ``last_command``, ``joint_angles_deg()``,
    ``joint_speeds_deg_s()``, ``advance()``, ``project()``, ``replace_tube()``,
    ``model``/``data``.
    """

    n_joints = 5

    def __init__(self, cfg: Config, seed: int = 0, workcell: bool = False) -> None:
        self.cfg = cfg
        self.pressure_max_psi = float(cfg.arm.pressure_max_psi)
        self._bits = int(cfg.arm.pressure_bits)
        self._levels = 2 ** self._bits - 1
        self._home = np.asarray(cfg.arm.home_pressure_psi, dtype=float)
        self._lo, self._hi = pressure_limits(cfg.arm)
        # independent streams: the valves, then one per camera's sensor
        streams = np.random.SeedSequence(seed).spawn(3)
        self._rng = np.random.default_rng(streams[0])
        self._sensors = [CcdSensor(cfg.ccd, np.random.default_rng(s)) for s in streams[1:]]
        self._noise_psi = float(cfg.actuator.pressure_noise_psi)

        # workcell: the grasp demo's cylinder, pedestal and contacts (workcell.py)
        self.workcell = workcell
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(cfg, workcell=workcell))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in JOINTS])
        # the arm's joints come first in qpos/qvel; the workcell's free body after them
        self._dadr = np.array([m.jnt_dofadr[m.joint(n).id] for n in JOINTS])
        act = [m.actuator(n).id for n in ACTUATORS]
        # contiguous slices are cheaper than fancy indexing in the control loop
        assert list(self._qadr) == list(range(5)) and list(self._dadr) == list(range(5))
        assert act == list(range(5))
        # views into MuJoCo's arrays (they never move): the arm joints' state, the tube
        # actuators' ctrl and the slope of their affine bias
        self._qpos, self._qvel = self.data.qpos[:5], self.data.qvel[:5]
        self._ctrl, self._bias = self.data.ctrl[:5], m.actuator_biasprm[:5, 1]
        self._grip = [m.actuator(n).id for n in FINGER_ACTUATORS]
        self._light_geoms = [m.geom(n).id for n in LIGHT_GEOMS]
        # the chain drawn in 3D views: shoulder (mount), joints 2, 3, 4 and the roll body
        self._chain_bodies = [m.body(n).id for n in ("mount", "upper_arm", "lower_arm", "wrist",
                                                     "roll")]
        self._cams = [m.camera(n).id for n in CAMERAS]
        self._cam_cfg = (cfg.camera1, cfg.camera2)

        self._dt = float(m.opt.timestep)
        self._nstep = max(1, int(round(cfg.plant.control_period_s / self._dt)))
        self._period = self._nstep * self._dt
        st = cfg.settle
        self._settle_speed = float(st.velocity_deg_s) / _RAD2DEG
        self._hold_n = max(1, int(math.ceil(st.hold_s / self._period - 1e-9)))
        self._timeout_n = max(1, int(math.ceil(st.timeout_s / self._period - 1e-9)))
        self._rest_tail_s = float(st.rest_physics_s)

        self.tubes = TubeModel(cfg)
        self._clock = 0.0  # arm time not spent in data.time (closed-form rests)
        self.timings = {"physics": 0.0, "render": 0.0}
        self.physics_steps = 0
        self._renderers: list = [None, None]
        self._rgb: list[np.ndarray | None] = [None, None]  # each camera's render buffer
        self._workers: list[ThreadPoolExecutor | None] = [None, None]
        self.render_threads = 2 if usable_cpus() >= 2 else 0  # camera threads (module doc)
        self._scene_opt = mujoco.MjvOption()
        self._closed = False
        self._fresh = False  # data's derived quantities match qpos

        self.last_command = self._send(self._home)
        self.set_gripper(False)
        # start at rest at the home posture: fingers where they are commanded
        for i, jn in enumerate(("finger1", "finger2")):
            self.data.qpos[m.jnt_qposadr[m.joint(jn).id]] = self.data.ctrl[self._grip[i]]
        self._apply_torque()
        mujoco.mj_forward(m, self.data)

    # --------------------------------------------------------------- commands

    def _check_open(self) -> None:
        if self._closed:
            raise ArmError("the simulated arm is closed; create a new SimArm")

    def _send(self, pressures_psi: np.ndarray) -> PressureCommand:
        counts = pressure_counts(self.cfg.arm, pressures_psi)
        q = counts * (self.pressure_max_psi / self._levels)
        delivered = q
        if self._noise_psi > 0.0:
            delivered = np.clip(q + self._rng.normal(0.0, self._noise_psi, 5), self._lo, self._hi)
        self.tubes.set_command(delivered)
        cmd = PressureCommand(t_s=self.now(), pressures_psi=tuple(float(x) for x in q),
                              counts=tuple(int(c) for c in counts))
        self.last_command = cmd
        return cmd

    def command(self, pressures_psi: Sequence[float]) -> PressureCommand:
        """Set every joint's tube-1 pressure (psi); returns at once with what was sent.

        Values are quantised to ``arm.pressure_bits`` over 0..``arm.pressure_max_psi``;
        tube 2 gets ``total - p``. Raises ArmError for a wrong length, a non-number or a
        value outside max(0, total - max) .. min(total, max).
        """
        self._check_open()
        p = check_pressures(self.cfg.arm, pressures_psi, self.n_joints)
        return self._send(np.clip(p, self._lo, self._hi))

    def set_gripper(self, closed: bool) -> None:
        """Open or close the two fingers (position servos; they move in ~0.1 s of arm time)."""
        self._check_open()
        gap = self.cfg.plant.gripper_closed_mm if closed else self.cfg.plant.gripper_open_mm
        for a in self._grip:
            self.data.ctrl[a] = 0.5 * gap * 1e-3

    # ---------------------------------------------------------------- physics

    def _apply_torque(self) -> None:
        # the tubes turn their actuator angles (the wrist's: pitch +/- roll), which MuJoCo
        # reads as the tendons' lengths in the affine bias
        ctrl, dtau = self.tubes.linearised(actuator_angles(self._qpos.tolist()))
        self._ctrl[:] = ctrl
        self._bias[:] = dtau

    def _periods(self, n: int, stop_when_settled: bool = False,
                 record: list | None = None) -> tuple[int, bool]:
        """Run n control periods (blocks for the computation). Returns (periods run, settled)."""
        m, d = self.model, self.data
        dt_p, nstep = self._period, self._nstep
        # ~330,000 periods per 300 learning steps: locals, cached views, one tube call
        step = mujoco.mj_step
        tube_step = self.tubes.advance_linearised
        qpos, qvel, ctrl_v, bias_v = self._qpos, self._qvel, self._ctrl, self._bias
        thr = self._settle_speed
        hold = 0
        ran = 0
        settled = False
        t0 = time.perf_counter()
        for _ in range(n):
            # the tube model's period, then _apply_torque's linearisation, in one call
            ctrl, dtau = tube_step(dt_p, actuator_angles(qpos.tolist()))
            ctrl_v[:] = ctrl
            bias_v[:] = dtau
            step(m, d, nstep)
            ran += 1
            if record is not None:
                record.append(qpos.copy())
            if stop_when_settled:
                if max(map(abs, qvel.tolist())) < thr:
                    hold += 1
                    if hold >= self._hold_n:
                        settled = True
                        break
                else:
                    hold = 0
        self.physics_steps += ran * nstep
        self.timings["physics"] += time.perf_counter() - t0
        self._fresh = False
        return ran, settled

    def advance(self, duration_s: float, record: bool = False) -> np.ndarray | None:
        """Run the full physics for duration_s of arm time (rounded to control periods).

        With ``record`` returns the joint angles (deg) after each control period, shape
        (periods, 5). Blocks for the computation only.
        """
        self._check_open()
        n = max(0, int(round(duration_s / self._period)))
        trace: list | None = [] if record else None
        self._periods(n, record=trace)
        if record:
            return np.array(trace).reshape(-1, 5) * _RAD2DEG
        return None

    def settle(self) -> SettleResult:
        """Advance until every joint is slower than settle.velocity_deg_s for settle.hold_s,
        or settle.timeout_s runs out. Blocks for the computation only (arm clock)."""
        self._check_open()
        ran, ok = self._periods(self._timeout_n, stop_when_settled=True)
        return SettleResult(settled=ok, duration_s=ran * self._period,
                            residual_speed_deg_s=float(np.abs(self.data.qvel[:5]).max()
                                                       * _RAD2DEG))

    def rest(self, duration_s: float) -> None:
        """Hold the present pressures for duration_s of arm time (creep and cooling go on).

        Short rests run the full physics. Longer ones let a still-moving arm settle
        in full physics first, then advance the slow states in closed form and
        put the mechanics at the equilibrium that moved with them (Newton on the
        static balance) and run settle.rest_physics_s of physics. The clock advances by
        duration_s (to the control period). Blocks for the computation only.
        """
        self._check_open()
        if not math.isfinite(duration_s) or duration_s < 0:
            raise ArmError(f"rest duration must be a finite number of seconds >= 0, "
                           f"got {duration_s!r}")
        tail = self._rest_tail_s
        # a free object in the scene (the workcell's cylinder) moves with the arm only
        # through contacts: the closed-form rest would leave it behind, so full physics
        if duration_s <= 2 * tail or self.workcell:
            self.advance(duration_s)
            return
        moving = (np.abs(self.data.qvel[:5]).max() >= self._settle_speed
                  or np.abs(self.tubes.command_psi - self.tubes.valve_psi).max() > 1e-6)
        if moving:  # a fresh command: the mechanics come to rest first, in full
            limit = int((duration_s - 2 * tail) / self._period)
            ran, _ = self._periods(min(self._timeout_n, limit), stop_when_settled=True)
            duration_s -= ran * self._period
        t0 = time.perf_counter()
        slow = duration_s - tail
        self.tubes.advance_slow(slow)
        self._clock += slow
        # the arm was at rest: the slow change moved its equilibrium quasi-statically
        self._equilibrate()
        self.timings["physics"] += time.perf_counter() - t0
        self.advance(tail)

    def _equilibrate(self, iterations: int = 10) -> None:
        """Move the resting arm to its static equilibrium under the present tube state.

        Newton's method on the arm joints' acceleration at zero velocity (gravity,
        tubes, joint limits: everything mj_forward computes), with a finite-difference
        Jacobian. The slow states change an arm at rest quasi-statically, so this is
        where it would have crept to.
        """
        m, d = self.model, self.data
        d.qvel[:] = 0.0
        jac = np.empty((5, 5))
        h = 1e-6
        for _ in range(iterations):
            self._apply_torque()
            mujoco.mj_forward(m, d)
            acc = d.qacc[:5].copy()
            if np.abs(acc).max() < 1e-7:
                break
            q0 = d.qpos[:5].copy()
            for k in range(5):
                d.qpos[k] = q0[k] + h
                mujoco.mj_forward(m, d)
                jac[:, k] = (d.qacc[:5] - acc) / h
                d.qpos[k] = q0[k]
            try:
                dq = -np.linalg.solve(jac, acc)
            except np.linalg.LinAlgError:
                break
            d.qpos[:5] = q0 + np.clip(dq, -0.1, 0.1)
        d.qacc_warmstart[:] = 0.0
        self._apply_torque()
        self._fresh = False

    # ----------------------------------------------------------------- sensing

    def replace_tube(self, joint: int, force_scale: float) -> None:
        """Replace joint ``joint``'s (1-5) tube pair now by a fresh, cool one that pulls
        ``force_scale`` times as hard per psi (``TubeModel.replace_pair``); the arm then
        moves to its new balance at the next settle. The seam of the ``replace-tube``
        arm wrapper (arm/wrappers.py). Returns at once."""
        self._check_open()
        self.tubes.replace_pair(joint, force_scale)
        self._apply_torque()
        self._fresh = False

    def now(self) -> float:
        """The arm's clock, s (simulated time)."""
        return self._clock + float(self.data.time)

    def mark_moved(self) -> None:
        """Say that something outside the control loop changed ``data`` (a workcell placed
        its object): derived quantities are recomputed before the next read."""
        self._fresh = False

    def refresh(self) -> None:
        """Bring ``data``'s derived quantities (positions, contacts) up to date with qpos."""
        self._forward()

    def _forward(self) -> None:
        if not self._fresh:
            mujoco.mj_forward(self.model, self.data)
            self._fresh = True

    def joint_angles_deg(self) -> np.ndarray:
        """Joint angles of joints 1-5, deg (copy)."""
        return self.data.qpos[:5] * _RAD2DEG

    def joint_speeds_deg_s(self) -> np.ndarray:
        """Joint speeds of joints 1-5, deg/s (copy)."""
        return self.data.qvel[:5] * _RAD2DEG

    def _renderer(self, i: int) -> mujoco.Renderer:
        """Camera i's renderer, created on first use in the thread that renders camera i:
        its worker thread, or the caller's when ``render_threads`` is 0."""
        r = self._renderers[i]
        if r is None:
            cam = self._cam_cfg[i]
            try:
                if self.render_threads:
                    worker = ThreadPoolExecutor(max_workers=1,
                                                thread_name_prefix=f"softarm-{CAMERAS[i]}")
                    self._workers[i] = worker
                    r = worker.submit(mujoco.Renderer, self.model, cam.height_px,
                                      cam.width_px).result()
                else:
                    r = mujoco.Renderer(self.model, cam.height_px, cam.width_px)
            except Exception as exc:  # noqa: BLE001 - MuJoCo's FatalError and GL errors
                raise ArmError(f"cannot render the simulated cameras ({exc}); import "
                               "softarm_cli.arm.sim before mujoco or set MUJOCO_GL=egl "
                               "(or osmesa)") from None
            self._renderers[i] = r
        return r

    def _expose(self, i: int) -> np.ndarray:
        """Render camera i's prepared scene; the sensor's uint8 frame. Camera i's thread
        (render() makes its renderer's context current there)."""
        r = self._renderers[i]
        if self._rgb[i] is None:
            self._rgb[i] = np.empty((r.height, r.width, 3), np.uint8)
        # into the same buffer every time: a fresh 0.6 MB array per frame costs page faults
        rgb = r.render(out=self._rgb[i])
        # ITU-R BT.601 luma, as a monochrome CCD behind a colour scene would give
        return self._sensors[i].apply(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))

    def capture(self) -> Frames:
        """Render both cameras now (concurrently, or in turn with ``render_threads`` 0),
        through the CCD model; monochrome uint8 (H, W) each. Blocks for the render."""
        self._check_open()
        self._forward()
        t0 = time.perf_counter()
        pending = []
        for i, cam_id in enumerate(self._cams):
            r = self._renderer(i)
            r.update_scene(self.data, camera=cam_id, scene_option=self._scene_opt)
            scn = r.scene
            scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            if self.render_threads:
                pending.append(self._workers[i].submit(self._expose, i))
        images = ([f.result() for f in pending] if self.render_threads
                  else [self._expose(i) for i in range(len(self._cams))])
        self.timings["render"] += time.perf_counter() - t0
        return Frames(t_s=self.now(), images=tuple(images))

    def project(self, points_world_mm) -> list[np.ndarray]:
        """Pinhole projection of world points (mm, shape (N, 3)) into each camera.

        Returns one (N, 2) array of (x, y) pixel coordinates per camera, computed from
        MuJoCo's camera pose and fovy by :func:`softarm_cli.geometry.project_pinhole`
        (its docstring gives the pixel convention). Points behind a camera get NaN.
        """
        self._forward()
        pts = np.atleast_2d(np.asarray(points_world_mm, dtype=float)) * 1e-3
        # MuJoCo's own camera pose (from the MJCF, i.e. what is rendered), not the config's
        return [project_pinhole(pts, self.data.cam_xpos[cam_id],
                                CameraAxes.from_gl_matrix(self.data.cam_xmat[cam_id]),
                                self.model.cam_fovy[cam_id], cam.width_px, cam.height_px)
                for cam_id, cam in zip(self._cams, self._cam_cfg)]

    def ground_truth(self) -> GroundTruth:
        """Joint angles (deg), tube temperatures (deg C), lights (world mm and px, see
        ``project``) and the gripper (the lights' midpoint, mm). Never shown to the
        controller."""
        self._check_open()
        self._forward()
        lights = np.array([self.data.geom_xpos[g] for g in self._light_geoms]) * 1e3
        px = self.project(lights)
        mid = lights.mean(axis=0)
        return GroundTruth(
            t_s=self.now(),
            joint_angles_deg=tuple(float(x) for x in self.joint_angles_deg()),
            tube_temperature_c=tuple(float(x) for x in self.tubes.temperature_c()),
            lights_mm=tuple(tuple(float(v) for v in p) for p in lights),
            lights_px=tuple(tuple(float(v) for v in p) for cam in px for p in cam),
            gripper_mm=tuple(float(v) for v in mid),
            joint_positions_mm=tuple(tuple(float(v) * 1e3 for v in self.data.xpos[b])
                                     for b in self._chain_bodies),
        )

    # ------------------------------------------------------------------ safety

    def safe_stop(self) -> None:
        """Command the home pressures; the gripper stays as it is (a closed one may hold
        the cylinder, which must not fall from height: the Arm protocol's rule). Never
        raises."""
        if self._closed:
            return
        try:
            self._send(self._home.copy())
        except Exception:  # noqa: BLE001 - a safe stop must not fail the caller
            pass

    def close(self) -> None:
        """Safe-stop and release the renderers. Idempotent."""
        if self._closed:
            return
        self.safe_stop()
        for i, (r, worker) in enumerate(zip(self._renderers, self._workers)):
            try:
                if r is not None and worker is not None:  # its context lives in its thread
                    worker.submit(r.close).result()
                elif r is not None:  # rendered on the caller's thread
                    r.close()
            except Exception:  # noqa: BLE001
                pass
            if worker is not None:
                worker.shutdown(wait=True)
        self._renderers = [None, None]
        self._workers = [None, None]
        self._closed = True

    def __del__(self) -> None:
        # an arm dropped without close(): free each renderer in its own thread now,
        # before the garbage collector would try it from whichever thread it runs in
        try:
            self.close()
        except Exception:  # noqa: BLE001 - nothing to report to at collection time
            pass

    def __enter__(self) -> "SimArm":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

"""A made-up but realistic event stream, for the view's tests and benchmarks.

Not a simulator: the gripper is placed at random points of a box in front of the
cameras, its two lights are projected through pinhole models of the configured
cameras (position, look-at point, vertical field of view, image size) and drawn as
bright discs on a dark frame with a grey arm. The error of every move comes from that
projection, so ``u``, the detected lights, the frames and the ground truth agree. Each
learning step follows the order in which ``sessions/position.py`` emits its events:

    PressureCommandEvent, Observation("target"), GroundTruthEvent, Target,
    PressureCommandEvent, Observation("coarse"), GroundTruthEvent, Move("coarse"),
    (PressureCommandEvent, Observation("fine"|"extra"), GroundTruthEvent, Move)*,
    StepSummary, NeuralMapEvent

The coarse error shrinks with the step, each fine move removes most of what is left,
and the loop stops at the tolerance of eq. (13) or at the cap, as the session does.
Pure: no I/O, no clock; the same seed gives the same stream.
"""

from __future__ import annotations

import math
from typing import Iterator

import cv2
import numpy as np

from softarm_cli.config import CameraConfig, Config, load_config
from softarm_cli.record.events import (
    Event,
    GroundTruthEvent,
    LightDetection,
    Move,
    NeuralMapEvent,
    Note,
    Observation,
    PressureCommandEvent,
    StepSummary,
    Target,
)

SETTLE_S = 1.5  # arm-clock time every synthetic move takes, s


class PinholeCamera:
    """Projects world points (mm) to image pixels like a camera of the config."""

    def __init__(self, cam: CameraConfig) -> None:
        self.pos = np.asarray(cam.position_mm, dtype=float)
        fwd = np.asarray(cam.look_at_mm, dtype=float) - self.pos
        self.fwd = fwd / np.linalg.norm(fwd)
        right = np.cross(self.fwd, (0.0, 0.0, 1.0))
        self.right = right / np.linalg.norm(right)
        self.down = np.cross(self.fwd, self.right)
        self.width, self.height = cam.width_px, cam.height_px
        self.focal_px = (cam.height_px / 2) / math.tan(math.radians(cam.fovy_deg) / 2)

    def project(self, p_mm: np.ndarray) -> np.ndarray:
        """(..., 3) world points, mm -> (..., 2) pixels (x right, y down)."""
        d = np.asarray(p_mm, dtype=float) - self.pos
        z = d @ self.fwd
        x = self.width / 2 + self.focal_px * (d @ self.right) / z
        y = self.height / 2 + self.focal_px * (d @ self.down) / z
        return np.stack([x, y], axis=-1)

    def depth_mm(self, p_mm: np.ndarray) -> float:
        return float((np.asarray(p_mm, dtype=float) - self.pos) @ self.fwd)


def _tolerance(t: int, cfg: Config) -> float:
    tc = cfg.tolerance
    return tc.floor_px + tc.amplitude_px * math.exp(-t * t / tc.time_scale)


class SyntheticRun:
    """Generates the events of ``steps`` learning steps; see the module docstring."""

    def __init__(self, cfg: Config | None = None, seed: int = 0, frames: bool = True,
                 neurons: int | None = None) -> None:
        self.cfg = cfg or load_config(None)
        self.rng = np.random.default_rng(seed)
        self.with_frames = frames
        self.cams = (PinholeCamera(self.cfg.camera1), PinholeCamera(self.cfg.camera2))
        self.mount_mm = np.array([0.0, 0.0, self.cfg.plant.mount_height_mm])
        self.centre_mm = np.array([0.0, 0.0, 1000.0])
        n = neurons or self.cfg.network.neurons
        w = []
        for c in self.cams:
            w.append(self.rng.uniform(0.25 * c.width, 0.75 * c.width, n))
            w.append(self.rng.uniform(0.25 * c.height, 0.75 * c.height, n))
        self.w = np.stack(w, axis=1)  # (N, 4): x1, y1, x2, y2
        self.edges: set[tuple[int, int]] = set()
        self.move = 0
        self.t_s = 0.0
        self.temperature_c = np.full(5, self.cfg.drift.ambient_c)
        self.commanded = np.asarray(self.cfg.arm.home_pressure_psi, dtype=float)

    # ------------------------------------------------------------------ pieces
    def _lights_mm(self, gripper: np.ndarray, angle: float) -> np.ndarray:
        half = self.cfg.lights.separation_mm / 2
        d = np.array([math.cos(angle), math.sin(angle), 0.0]) * half
        return np.stack([gripper - d, gripper + d])

    def _frame(self, cam: PinholeCamera, lights: np.ndarray, gripper: np.ndarray) -> np.ndarray:
        img = np.zeros((cam.height, cam.width), np.uint8)
        img[:] = np.linspace(12, 40, cam.height, dtype=np.uint8)[:, None]  # dim backdrop
        a = cam.project(self.mount_mm)
        b = cam.project(gripper)
        cv2.line(img, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 110, 9, cv2.LINE_AA)
        r_px = max(1, int(round(cam.focal_px * self.cfg.lights.radius_mm / cam.depth_mm(gripper))))
        for p in cam.project(lights):
            cv2.circle(img, (int(round(p[0])), int(round(p[1]))), r_px, 255, -1, cv2.LINE_AA)
        return img

    def _command(self, step: int, p3: np.ndarray) -> PressureCommandEvent:
        total = np.asarray(self.cfg.arm.total_pressure_psi)
        p = self.commanded.copy()
        p[:3] = p3
        p = np.clip(p, 0.0, total)
        lsb = self.cfg.arm.pressure_max_psi / (2 ** self.cfg.arm.pressure_bits - 1)
        counts = np.round(p / lsb).astype(int)
        self.temperature_c += self.cfg.drift.heating_c_per_psi * np.abs(p - self.commanded)
        self.commanded = counts * lsb
        return PressureCommandEvent(step, self.move, self.t_s, tuple(map(float, self.commanded)),
                                    tuple(map(int, counts)))

    def _observe(self, step: int, purpose: str, gripper: np.ndarray, angle: float
                 ) -> tuple[list[Event], np.ndarray]:
        self.t_s += SETTLE_S
        lights = self._lights_mm(gripper, angle)
        dets, u = [], []
        for i, cam in enumerate(self.cams):
            px = cam.project(lights)
            dets.append(LightDetection(i + 1, "ok", tuple((float(x), float(y)) for x, y in px),
                                       (30.0, 30.0)))
            u.extend(px.mean(axis=0))
        frames = tuple(self._frame(c, lights, gripper) for c in self.cams) if self.with_frames \
            else ()
        uu = np.asarray(u)
        o = np.concatenate([dets[0].lights_px[1], dets[1].lights_px[1]]) - \
            np.concatenate([dets[0].lights_px[0], dets[1].lights_px[0]])
        o = o / np.linalg.norm(o)
        obs = Observation(step, self.move, self.t_s, purpose, frames, tuple(dets),
                          tuple(map(float, uu)), tuple(map(float, o)), True, SETTLE_S)
        angles = self.rng.normal(0, 20, 5)
        gt = GroundTruthEvent(step, self.move, self.t_s, tuple(map(float, angles)),
                              tuple(map(float, self.temperature_c)),
                              tuple(tuple(map(float, p)) for p in lights),
                              tuple(map(float, gripper)))
        self.move += 1
        return [obs, gt], uu

    def _learn_map(self, u: np.ndarray, t: int) -> None:
        d = np.linalg.norm(self.w - u, axis=1)
        order = np.argsort(d)
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        rate = np.exp(-rank / self.cfg.network.sigma) * math.exp(-math.sqrt(t) / self.cfg.network.gamma)
        self.w += rate[:, None] * (u - self.w)
        a, b = int(order[0]), int(order[1])
        self.edges.add((min(a, b), max(a, b)))

    # ------------------------------------------------------------------ a step
    def step_events(self, t: int) -> list[Event]:
        """All events of learning step ``t``, in the order the session emits them."""
        cfg, rng = self.cfg, self.rng
        ev: list[Event] = []
        tol = _tolerance(t, cfg)
        p_target = rng.uniform(cfg.targets.pressure_min_psi, cfg.targets.pressure_max_psi)
        target_mm = self.centre_mm + rng.uniform(-250, 250, 3) * (1.0, 1.0, 0.6)
        angle = rng.uniform(0, math.pi)
        ev.append(self._command(t, p_target))
        obs, u = self._observe(t, "target", target_mm, angle)
        ev += obs
        ev.append(Target(t, self.move - 1, self.t_s, tuple(map(float, p_target)),
                         tuple(map(float, u)), obs[0].orientation))
        # the coarse move lands off the target by an amount that shrinks as the map learns
        miss_mm = 120.0 * math.exp(-t / 120.0) + 2.5
        direction = rng.normal(size=3)
        offset = direction / np.linalg.norm(direction) * miss_mm * rng.uniform(0.5, 1.5)
        p = p_target + rng.normal(0, 2.0 * math.exp(-t / 200) + 0.2, 3)
        coarse_error = 0.0
        fine = extra = 0
        err = euc = 0.0
        kind, index = "coarse", 0
        capped = False
        while True:
            prev = self.commanded[:3].copy()
            ev.append(self._command(t, p))
            obs, v = self._observe(t, kind, target_mm + offset, angle)
            ev += obs
            d = u - v
            err, euc = float(np.max(np.abs(d))), float(np.linalg.norm(d))
            ev.append(Move(t, self.move - 1, self.t_s, kind, index, tuple(map(float, self.commanded[:3])),
                           tuple(map(float, self.commanded[:3] - prev)), tuple(map(float, v)),
                           err, euc, tol, err <= tol))
            if kind == "coarse":
                coarse_error = err
            if err <= tol:
                break
            if fine >= cfg.fine.max_moves:
                capped = True
                break
            index += 1
            fine += 1
            if fine > 1 and (fine - 1) % cfg.fine.extra_after == 0:
                kind = "extra"
                extra += 1
            else:
                kind = "fine"
            offset = offset * rng.uniform(0.15, 0.55) + rng.normal(0, 0.4, 3)
            p = p + rng.normal(0, 0.3, 3)
        self._learn_map(u, t)
        ev.append(StepSummary(
            step=t, move=self.move - 1, t_s=self.t_s, tolerance_px=tol,
            coarse_error_px=coarse_error, final_error_px=err, final_error_euclid_px=euc,
            final_error_mm=float(np.linalg.norm(offset)), fine_moves=fine, extra_moves=extra,
            capped=capped, learning_rate=math.exp(-math.sqrt(t) / cfg.network.gamma),
            jacobian_updates=fine, mean_dw_px=0.1, wall_s=0.01))
        if t % 7 == 6:
            ev.append(Note(t, self.move, self.t_s, "warning",
                           f"step {t}: synthetic settle timeout (for the text log)"))
        edges = np.array(sorted(self.edges), dtype=np.int64).reshape(-1, 2)
        ev.append(NeuralMapEvent(t, self.move - 1, self.t_s, self.w.astype(np.float32).copy(), edges))
        return ev

    def events(self, steps: int, first_step: int = 0) -> Iterator[Event]:
        """The events of learning steps first_step .. first_step + steps - 1."""
        for t in range(first_step, first_step + steps):
            yield from self.step_events(t)


def synthetic_events(steps: int, seed: int = 0, frames: bool = True,
                     cfg: Config | None = None) -> list[Event]:
    """All events of a synthetic run of ``steps`` learning steps, as a list."""
    return list(SyntheticRun(cfg, seed=seed, frames=frames).events(steps))

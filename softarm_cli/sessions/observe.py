"""Shared session plumbing: send pressures, wait for the arm to settle, look, emit.

An ``Eye`` wraps an Arm and an event sink. ``Eye.send`` commands pressures and emits
the command; ``Eye.look`` settles, captures both cameras, finds the lights and emits
the Observation (and the simulator's ground truth, when the arm reports one). It
counts observations: the ``move`` index of every event. Nothing here knows which
backend it drives.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from softarm_cli.arm.limits import clamp_pressures
from softarm_cli.arm.protocol import Arm, GroundTruth
from softarm_cli.config import Config
from softarm_cli.record.events import (
    EventSink,
    GroundTruthEvent,
    Note,
    Observation,
    PressureCommandEvent,
)
from softarm_cli.vision.lights import locate


class Eye:
    """Commands and observations of one session; owns the step and move counters."""

    def __init__(self, arm: Arm, cfg: Config, sink: EventSink,
                 find_lights: Callable = locate) -> None:
        self.arm = arm
        self.find_lights = find_lights  # vision.locate; injectable so a benchmark can time it
        self.cfg = cfg
        self.sink = sink
        self.step = 0
        self.move = 0  # index of the next observation
        self.commanded = tuple(float(p) for p in cfg.arm.home_pressure_psi)
        self.last_truth: GroundTruth | None = None

    def note(self, text: str, level: str = "warning") -> None:
        self.sink.emit(Note(self.step, self.move, self.arm.now(), level, text))

    def send(self, pressures_psi: Sequence[float]) -> tuple[float, ...]:
        """Command all five joints (psi, clipped to each tube's allowed range); returns
        what was sent."""
        cmd = self.arm.command(clamp_pressures(self.cfg.arm, pressures_psi))
        self.commanded = tuple(cmd.pressures_psi)
        self.sink.emit(PressureCommandEvent(self.step, self.move, cmd.t_s,
                                            tuple(cmd.pressures_psi), tuple(cmd.counts)))
        return self.commanded

    def send_position(self, p3: Sequence[float]) -> tuple[float, ...]:
        """Command joints 1-3 (psi); joints 4 and 5 keep what they had. Returns joints 1-3 sent."""
        full = list(self.commanded)
        full[:3] = [float(x) for x in p3]
        return self.send(full)[:3]

    def look(self, purpose: str):
        """Block until settled, capture both cameras, find the lights; emit and return the Sighting."""
        settle = self.arm.settle()
        frames = self.arm.capture()
        sighting = self.find_lights(frames, self.cfg.vision)
        self.sink.emit(Observation(
            step=self.step, move=self.move, t_s=frames.t_s, purpose=purpose,
            frames=tuple(frames.images), detections=tuple(sighting.detections),
            u=sighting.u, orientation=sighting.orientation,
            settled=settle.settled, settle_s=settle.duration_s))
        truth = self.arm.ground_truth()
        self.last_truth = truth
        if truth is not None:
            self.sink.emit(GroundTruthEvent(
                self.step, self.move, truth.t_s, tuple(truth.joint_angles_deg),
                tuple(truth.tube_temperature_c), tuple(tuple(p) for p in truth.lights_mm),
                tuple(truth.gripper_mm), tuple(tuple(p) for p in truth.joint_positions_mm),
                truth.source, tuple(truth.measured_pressures_psi)))
        if not settle.settled:
            self.note(f"{purpose}: the arm had not settled after {settle.duration_s:.1f} s "
                      f"(fastest joint {settle.residual_speed_deg_s:.2f} deg/s); observed anyway")
        if not sighting.ok:
            self.note(f"{purpose}: lights not found ({sighting.reason})")
        self.move += 1
        return sighting


StopFlag = Callable[[], bool]

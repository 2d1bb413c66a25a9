"""Arm wrappers: a change to the plant applied around any ``Arm``, without editing a backend.

The idea is Gymnasium's ``Wrapper``: an ``ArmWrapper`` holds an arm, is an ``Arm`` itself
(``arm/protocol.py``) and passes every call through, changing the few it is about. The
config applies them (``arm.wrappers``, a list of tables, innermost first; docs/plant.md)::

    [[arm.wrappers]]
    kind = "knock-camera"   # camera 1 is knocked: its image moves 4 px right, 3 px up
    camera = 1
    dx_px = 4.0
    dy_px = -3.0
    at_s = 11000.0          # on the arm's clock (step 957 of the paper's map at seed 1)

and ``arm/factory.make_arm`` builds them around the backend, so sessions see one ``Arm``
and never know. Built in: ``knock-camera`` (a camera knocked at a given time: every frame
it takes from then on, and the ground truth's projection of the lights into it, moved by
a few px) and ``replace-tube`` (a joint's tube pair replaced by a stiffer one at a given
time; the simulator only, through ``SimArm.replace_tube``). Changes fall at a time on the
arm's own clock (s), because that is what the ``Arm`` protocol knows: a learning step is
a session's idea. An arm rebuilt for a resumed run reaches the same clock; a fresh arm
(``softarm evaluate``) starts at 0 again.

A plug-in adds a kind through the entry-point group ``softarm.arm_wrappers``: the entry
point names an ``ArmWrapper`` subclass whose ``Params`` is a frozen dataclass of its
parameters, each made with :func:`param` (a default, a help text with the unit, a range),
which the config checks on load exactly as it checks its own keys::

    [project.entry-points."softarm.arm_wrappers"]
    dim-camera = "my_plugin:DimCamera"

Pure: numpy and the standard library; nothing here blocks beyond the wrapped arm's calls.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar, Sequence

import numpy as np

from softarm_cli.arm.protocol import Arm, Frames, GroundTruth, PressureCommand, SettleResult
from softarm_cli.errors import ConfigError
from softarm_cli.registry import Registry

ARM_WRAPPERS: Registry[type] = Registry("arm wrapper", "softarm.arm_wrappers",
                                        builtins=("softarm_cli.arm.wrappers",))


def param(default: Any, help: str, lo: float | None = None, hi: float | None = None,
          choices: tuple[str, ...] | None = None) -> Any:
    """A wrapper parameter: its default, its help text (say the unit) and its allowed
    range or choices, checked on load like a config key (the metadata ``config.py``'s
    fields carry)."""
    return field(default=default, metadata={"help": help, "min": lo, "max": hi,
                                            "choices": choices, "length": None,
                                            "ports": None})


class ArmWrapper:
    """An ``Arm`` around another ``Arm`` (``self.arm``): every protocol call passes through
    unchanged; a subclass overrides the calls it changes. ``Params`` is the frozen dataclass
    of its parameters; ``params`` the checked values. Attributes outside the protocol (a
    backend's extras: ``timings``, ``model``, ...) are read from the wrapped arm; its
    innermost arm is ``unwrapped``."""

    Params: ClassVar[type] = None  # type: ignore[assignment]
    kind: ClassVar[str] = ""  # its name in ARM_WRAPPERS (set by ``register``)

    def __init__(self, arm: Arm, params: Any) -> None:
        self.arm = arm
        self.params = params

    # the protocol, passed through
    @property
    def n_joints(self) -> int:
        return self.arm.n_joints

    @property
    def pressure_max_psi(self) -> float:
        return self.arm.pressure_max_psi

    def command(self, pressures_psi: Sequence[float]) -> PressureCommand:
        return self.arm.command(pressures_psi)

    def set_gripper(self, closed: bool) -> None:
        self.arm.set_gripper(closed)

    def settle(self) -> SettleResult:
        return self.arm.settle()

    def capture(self) -> Frames:
        return self.arm.capture()

    def rest(self, duration_s: float) -> None:
        self.arm.rest(duration_s)

    def now(self) -> float:
        return self.arm.now()

    def ground_truth(self) -> GroundTruth | None:
        return self.arm.ground_truth()

    @property
    def last_command(self) -> PressureCommand | None:
        return self.arm.last_command

    def safe_stop(self) -> None:
        self.arm.safe_stop()

    def close(self) -> None:
        self.arm.close()

    @property
    def unwrapped(self) -> Arm:
        """The backend inside every wrapper."""
        return unwrap(self.arm)

    def __getattr__(self, name: str) -> Any:
        # only reached for names the wrapper lacks: a backend's extras
        if name.startswith("__") or name == "arm":
            raise AttributeError(name)
        return getattr(self.arm, name)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.arm!r}, {self.params!r})"


def unwrap(arm: Arm) -> Arm:
    """The backend inside any number of wrappers (``arm`` itself when not wrapped)."""
    while isinstance(arm, ArmWrapper):
        arm = arm.arm
    return arm


def register(name: str):
    """Class decorator: a built-in wrapper kind, found by ``name`` in ARM_WRAPPERS."""
    def add(cls: type) -> type:
        cls.kind = name
        return ARM_WRAPPERS.register(name)(cls)
    return add


def wrapper_class(kind: str, key: str | None = None) -> type:
    """The wrapper class registered as ``kind``; ConfigError naming ``key`` and listing the
    installed kinds when there is none, or when the entry point is not an ArmWrapper with
    a Params dataclass."""
    cls = ARM_WRAPPERS.get(kind, key=key)
    if not (isinstance(cls, type) and issubclass(cls, ArmWrapper)
            and dataclasses.is_dataclass(cls.Params)):
        raise ConfigError(f"{key or 'arm wrapper'} = {kind!r}: {ARM_WRAPPERS.origin(kind)} "
                          "registers something that is not an ArmWrapper subclass with a "
                          "Params dataclass")
    return cls


def apply_wrappers(arm: Arm, wrappers: Sequence[tuple[str, Any]]) -> Arm:
    """``arm`` inside each (kind, params) of ``wrappers`` in turn (the first innermost)."""
    try:
        for kind, params in wrappers:
            arm = wrapper_class(kind)(arm, params)
    except BaseException:
        arm.close()  # a wrapper refused the arm: leave it safe and released
        raise
    return arm


# ------------------------------------------------------------------------- built in


@dataclass(frozen=True)
class KnockCameraParams:
    camera: int = param(1, "the camera that is knocked (1 or 2)", 1, 2)
    dx_px: float = param(4.0, "how far its image moves to the right, px (a few px: a small "
                         "turn of the camera; about 3.1 mm per px at the workspace)", -50.0, 50.0)
    dy_px: float = param(-3.0, "how far its image moves down, px (negative: up)", -50.0, 50.0)
    at_s: float = param(11000.0, "when, on the arm's clock, s (about 11.4 s a learning step "
                        "with the paper's map, 16 with neural-map+)", 0.0)


@register("knock-camera")
class KnockCamera(ArmWrapper):
    """A camera knocked at ``at_s``: every frame it takes at or after that time is its
    image moved by (dx_px, dy_px), bilinear for fractional px, the pixels that come in at
    the border repeated from the edge (the background there is the dark wall); and the
    ground truth's projection of the lights into that camera moves with it (it is where
    the knocked camera sees them). The other camera, the arm and its clock are untouched.
    A small turn of the camera moves the image nearly uniformly; this is that, not a
    change of perspective."""

    Params = KnockCameraParams

    def _knocked(self, t_s: float) -> bool:
        return t_s >= self.params.at_s

    def capture(self) -> Frames:
        frames = self.arm.capture()
        if not self._knocked(frames.t_s):
            return frames
        images = list(frames.images)
        i = self.params.camera - 1
        images[i] = shift_image(images[i], self.params.dx_px, self.params.dy_px)
        return Frames(t_s=frames.t_s, images=tuple(images))

    def ground_truth(self) -> GroundTruth | None:
        gt = self.arm.ground_truth()
        if gt is None or not self._knocked(gt.t_s) or len(gt.lights_px) < 4:
            return gt
        px = list(gt.lights_px)
        for k in (2 * (self.params.camera - 1), 2 * (self.params.camera - 1) + 1):
            x, y = px[k]
            px[k] = (x + self.params.dx_px, y + self.params.dy_px)
        return dataclasses.replace(gt, lights_px=tuple(px))


def shift_image(img: np.ndarray, dx_px: float, dy_px: float) -> np.ndarray:
    """``img`` (uint8, H x W) with its content moved by (dx_px, dy_px): out[y, x] =
    img[y - dy, x - dx], bilinear between pixels, the border's pixels repeated outside."""
    h, w = img.shape
    ys = np.clip(np.arange(h) - dy_px, 0, h - 1)
    xs = np.clip(np.arange(w) - dx_px, 0, w - 1)
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    fy, fx = ys - y0, xs - x0
    if not fy.any() and not fx.any():  # whole px: a plain copy, bit for bit
        return np.ascontiguousarray(img[y0][:, x0])
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    f = img.astype(np.float32)
    top = f[y0][:, x0] * (1 - fx) + f[y0][:, x1] * fx
    bottom = f[y1][:, x0] * (1 - fx) + f[y1][:, x1] * fx
    out = top * (1 - fy)[:, None] + bottom * fy[:, None]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class ReplaceTubeParams:
    joint: int = param(2, "the joint whose tube pair is replaced (1 = shoulder .. 5)", 1, 5)
    force_scale: float = param(1.3, "the new pair's pull per psi over the old one's (eq. 2; "
                               "above 1: stiffer)", 0.2, 5.0)
    at_s: float = param(11000.0, "when, on the arm's clock, s (about 11.4 s a learning step "
                        "with the paper's map, 16 with neural-map+)", 0.0)


@register("replace-tube")
class ReplaceTube(ArmWrapper):
    """A joint's tube pair replaced at ``at_s`` by one that pulls ``force_scale`` times as
    hard per psi (a stiffer rubber): the change is made at the first call the arm gets
    once its clock has reached ``at_s`` (time passes only inside ``settle`` and ``rest``),
    through the simulator's ``replace_tube`` (docs/plant.md). A backend without one (a
    real arm: its tubes are changed by hand) is refused when the arm is built."""

    Params = ReplaceTubeParams

    def __init__(self, arm: Arm, params: ReplaceTubeParams) -> None:
        super().__init__(arm, params)
        if not callable(getattr(unwrap(arm), "replace_tube", None)):
            raise ConfigError(f"arm wrapper 'replace-tube' needs an arm whose tubes can be "
                              f"replaced in software (arm.backend = sim); "
                              f"{type(unwrap(arm)).__name__} has none")
        self.replaced = False

    def _check(self) -> None:
        if not self.replaced and self.arm.now() >= self.params.at_s:
            unwrap(self.arm).replace_tube(self.params.joint, self.params.force_scale)
            self.replaced = True

    def command(self, pressures_psi: Sequence[float]) -> PressureCommand:
        self._check()
        return self.arm.command(pressures_psi)

    def settle(self) -> SettleResult:
        self._check()
        return self.arm.settle()

    def rest(self, duration_s: float) -> None:
        self._check()
        self.arm.rest(duration_s)

    def capture(self) -> Frames:
        self._check()
        return self.arm.capture()

    def ground_truth(self) -> GroundTruth | None:
        self._check()
        return self.arm.ground_truth()


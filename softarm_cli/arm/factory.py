"""Build the arm a configuration names. The only place that picks a backend."""

from __future__ import annotations

from softarm_cli.arm.protocol import Arm, Placement, Workcell
from softarm_cli.config import Config
from softarm_cli.errors import ArmError, ConfigError


def make_arm(cfg: Config, seed: int = 0, workcell: bool = False) -> Arm:
    """The simulated SoftArm (``arm.backend = "sim"``) or a real one on its serial
    port(s) (``"serial"``: connects, blocks ~1 s), inside the arm wrappers the config
    names (``arm.wrappers``, arm/wrappers.py: a change to the plant, e.g. a camera
    knocked at a given time). ``workcell``: the simulator with the grasp demo's cylinder
    and contacts (see :func:`make_workcell`)."""
    from softarm_cli.arm.wrappers import apply_wrappers

    return apply_wrappers(_backend(cfg, seed, workcell), cfg.arm.wrappers)


def _backend(cfg: Config, seed: int, workcell: bool) -> Arm:
    if cfg.arm.backend == "sim":
        from softarm_cli.arm.sim import SimArm

        return SimArm(cfg, seed=seed, workcell=workcell)
    if cfg.arm.backend == "serial":
        from softarm_cli.arm.serial.arm import SerialArm
        from softarm_cli.arm.sim.kinematics import Kinematics

        return SerialArm(cfg, kinematics=Kinematics(cfg))
    raise ArmError(f"arm.backend = {cfg.arm.backend!r} is not available; allowed: sim, serial")


def make_workcell(cfg: Config, arm: Arm, draw_pressures=None, operator=None) -> Workcell:
    """The grasp demo's scene around ``arm`` (built by ``make_arm(..., workcell=True)``).

    - the simulator (``arm.backend = "sim"``): its own cylinder, placed at the postures
      ``draw_pressures(rng)`` gives (psi), ground truth from the physics;
    - a serial rig: someone puts the cylinder down. ``operator(truth)`` builds the
      person at the prompts (the shell's, softarm_cli/operator.py); ``truth`` is the
      emulator's control channel when ``workcell.control_url`` names one (its pose then
      checks the cameras), else None. Without an operator (``--yes``) the channel places
      and removes the cylinder itself, or, without a channel, nobody is asked: the
      cylinder stands wherever an automated workcell of one's own put it."""
    if cfg.arm.backend == "sim":
        from softarm_cli.arm.sim.workcell import SimWorkcell
        from softarm_cli.arm.wrappers import unwrap

        # the scene is built into the simulator itself, inside any wrappers
        return SimWorkcell(unwrap(arm), cfg, draw_pressures)
    if cfg.arm.backend == "serial":
        truth = None
        if cfg.workcell.control_url:
            from softarm_cli.arm.serial.workcell import RemoteWorkcell

            truth = RemoteWorkcell(cfg.workcell.control_url, cfg)
        if operator is not None:
            return operator(truth)
        return truth if truth is not None else UnattendedWorkcell()
    raise ConfigError(f"arm.backend = {cfg.arm.backend!r} has no workcell; allowed: sim, serial")


class UnattendedWorkcell:
    """A serial rig's workcell with nobody asked (``--yes`` without a control channel):
    the cylinder stands wherever one's own automation put it; nothing is known of it
    but what the cameras see, and nothing takes it out of the gripper (it falls when the
    gripper opens at the park)."""

    def place(self, seed: int, reachable: bool = True, again: str = "") -> Placement:
        if again:
            raise ArmError(f"the cylinder cannot be used where it stands ({again}) and "
                           "nobody is asked to move it (--yes without workcell.control_url)")
        return Placement(None, None, float("nan"), reachable)

    def remove(self) -> None:
        pass

    def disturb(self, mishap: str) -> None:
        raise ArmError(f"mishap {mishap!r} needs someone to make it: a person at the prompts "
                       "(no --yes) or workcell.control_url")

    def cylinder_pose(self):
        return None

    def pads_touching(self):
        return None

    def close(self) -> None:
        pass


def make_emulator(cfg: Config, seed: int | None = None, place=None):
    """The simulated arm (seeded with ``seed``, default run.seed) behind pseudo-terminals
    that speak the serial protocol, and its cameras as MJPEG on 127.0.0.1; not started.

    With ``emulator.workcell`` the arm is built with the grasp workcell, and a
    ``SimWorkcell`` around it answers the control channel; ``place(cfg, rng) ->
    pressures`` (psi) is its rule for the postures it may put the cylinder at (the grasp
    demo's, handed over by the caller: the arm does not know the networks' ranges).
    Without a rule only placements at given coordinates work."""
    from softarm_cli.arm.serial.emulator import Emulator
    from softarm_cli.arm.sim import SimArm

    s = cfg.run.seed if seed is None else seed
    hosted = bool(cfg.emulator.workcell)
    make_cell = None
    if hosted:
        from softarm_cli.arm.sim.workcell import SimWorkcell

        draw = None if place is None else (lambda rng: place(cfg, rng))
        make_cell = lambda arm: SimWorkcell(arm, cfg, draw)  # noqa: E731
    return Emulator(cfg, make_plant=lambda: SimArm(cfg, seed=s, workcell=hosted),
                    make_workcell=make_cell)


def serve_emulator(cfg: Config, say=print, place=None) -> None:
    """`softarm emulate`: ``make_emulator`` served until Ctrl-C or SIGTERM (blocks); says
    the device path(s), both camera URLs and, with ``emulator.workcell``, the control
    channel's base URL, one per line."""
    from softarm_cli.arm.serial.emulator import run_emulator

    run_emulator(make_emulator(cfg, place=place), say=say)


def serial_ports() -> list[dict]:
    """The serial ports on this machine: device, description, hardware id (pyserial)."""
    from softarm_cli.arm.serial.arm import list_ports

    return list_ports()

"""Bringing a fresh arm to the state it had at a snapshot, so a run can resume there.

A network snapshot holds the network and the session's random state, not the arm's:
warm tubes, creep in progress and the hysteresis elements' positions are the plant's
own, and only a simulator could write them out (a real arm cannot). So the state is
rebuilt the way the arm got it: the run's pressure commands up to the snapshot are
sent again, in order, each followed by the settle that followed it in the run
(every command of a session is followed by exactly one settle, the observation's or
the start posture's), with the rests the run made. Nothing is captured: no frames,
no vision, no events. On the simulator the result is the original state (the valve
noise is seeded per arm and drawn per command, the physics deterministic), at the
cost of the physics alone; on a real arm it is the same motions again, at the arm's
pace, which reproduces its warm-up only approximately.

Sessions only: the history comes in as plain values (the runner reads it from the
recording). Blocks on the arm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

from softarm_cli.arm.protocol import Arm
from softarm_cli.sessions.observe import Observer


@dataclass(frozen=True)
class Command:
    """A pressure command of the run being rebuilt (all five joints, psi, as sent)."""

    pressures_psi: tuple[float, ...]


@dataclass(frozen=True)
class Rest:
    """A rest of the run being rebuilt: the arm held its pressures for ``seconds`` s."""

    seconds: float


@dataclass(frozen=True)
class Rebuilt:
    commands: int  # commands replayed
    rested_s: float  # rests replayed, s of arm clock
    last_command_psi: tuple[float, ...] | None  # what the arm was last sent (5 joints)


def rebuild_arm_state(arm: Arm, history: Iterable[Command | Rest],
                      stop: Callable[[], bool] = lambda: False) -> Rebuilt:
    """Replay ``history`` on ``arm`` (blocks: one settle per command); returns what was
    replayed. ``stop`` is checked after every command; when it is true the replay ends
    early (the arm is then not in the snapshot's state, and the caller stops too)."""
    n, rested, last = 0, 0.0, None
    for item in history:
        if isinstance(item, Rest):
            arm.rest(item.seconds)
            rested += item.seconds
            continue
        last = tuple(arm.command(item.pressures_psi).pressures_psi)
        arm.settle()
        # the run read the ground truth after every settle; so does the replay, so
        # that the simulator computes its derived state at the same points
        arm.ground_truth()
        n += 1
        if stop():
            break
    return Rebuilt(n, rested, last)


def resume_at(observer: Observer, history: Sequence[Command | Rest], step: int, move: int,
              rest_s: float, origin: str, stop: Callable[[], bool] = lambda: False) -> bool:
    """Before a resumed run's first step: rebuild the arm's state from ``history`` (the
    original run up to ``step``, ``origin`` names it), then rest ``rest_s`` s (the
    paper's one-hour pause), each said in a Note. The observer continues the original's
    step and move counters and its last command. Blocks; False when stopped during the
    replay (the arm is then not in the snapshot's state: do not run the steps)."""
    observer.step, observer.move = step, move
    t0 = observer.arm.now()
    done = rebuild_arm_state(observer.arm, history, stop)
    if done.last_command_psi is not None:
        observer.commanded = done.last_command_psi
    observer.note(f"rebuilt the arm's state at step {step} by replaying {done.commands} "
                  f"pressure commands of {origin} (and {done.rested_s:g} s of its rests): "
                  f"{observer.arm.now() - t0:.1f} s of arm time", "info")
    if done.commands < sum(isinstance(h, Command) for h in history):
        return False
    if rest_s > 0:
        observer.note(f"resting {rest_s:g} s before step {step}", "info")
        observer.rest(rest_s)
    return True

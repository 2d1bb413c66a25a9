"""`softarm arm pose`: send the arm to given pressures, let it settle, and look (blocks)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from softarm_cli.arm.limits import pressure_limits
from softarm_cli.arm.protocol import Arm, GroundTruth
from softarm_cli.config import Config
from softarm_cli.errors import UsageError
from softarm_cli.record.events import EventSink, FanOut, ListSink, Observation
from softarm_cli.sessions.observe import Observer


@dataclass(frozen=True)
class PoseResult:
    pressures_psi: tuple[float, ...]  # what was sent (5 joints, quantised)
    observation: Observation
    truth: GroundTruth | None


def pose_pressures(cfg: Config, pressures_psi: Sequence[float]) -> list[float]:
    """All five pressures (psi) of a pose given for joints 1.. (the rest at home); raises
    UsageError for a wrong count or a value outside the limits (before anything is made)."""
    if not 1 <= len(pressures_psi) <= 5:
        raise UsageError(f"--pressures: give 1 to 5 values in psi, got {len(pressures_psi)}")
    full = list(cfg.arm.home_pressure_psi)
    full[:len(pressures_psi)] = pressures_psi
    for j, (p, lo, hi) in enumerate(zip(full, *pressure_limits(cfg.arm))):
        if not lo <= p <= hi:
            raise UsageError(f"--pressures: joint {j + 1} pressure {p} psi is outside "
                             f"{lo:g}..{hi:g}")
    return full


def pose(arm: Arm, cfg: Config, pressures_psi: Sequence[float],
         sink: EventSink | None = None) -> PoseResult:
    """Joints given (1 to 5 values, psi) are set; the others stay at their home pressures.

    The command, observation and ground truth also go to ``sink`` (a live view) if given."""
    full = pose_pressures(cfg, pressures_psi)
    kept = ListSink()
    observer = Observer(arm, cfg, FanOut(kept, sink))
    sent = observer.send(full)
    observer.look("pose")
    obs = next(e for e in kept.events if isinstance(e, Observation))
    return PoseResult(sent, obs, observer.last_truth)

"""The fine loop of section III-C, shared by every session that reaches for a target.

After the coarse move, fine moves dP (eq. 8) are made and observed until the error is
under the tolerance: after every ``fine.extra_after`` fine moves that missed, an extra
move along the last fine move (``control.schedules.move_kind`` / ``extra_move``), and
at most ``fine.max_moves`` moves (the cap is recorded). After every move the Jacobians
learn from what the move did (eq. 11). Each move is emitted as a ``Move`` event.

What is reached for is a :class:`FineTarget`: the position session's target u
(joints 1-3, max-norm pixel error), or the grasp session's position and orientation
together (joints 1-5). The loop itself knows neither. It blocks on the arm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np

from softarm_cli.config import FineMoveConfig
from softarm_cli.control.schedules import extra_move, move_kind
from softarm_cli.record.events import Move
from softarm_cli.sessions.observe import Observer
from softarm_cli.vision.lights import Sighting


class FineTarget(Protocol):
    """What the fine loop reaches for."""

    joints: Sequence[int]  # the joints the fine moves change (0-based)
    tolerance_px: float  # reached when errors(seen)[0] <= tolerance_px
    # A joint whose pressure falls comes up from approach_psi below, held approach_s
    # (Observer.approach); 0: direct moves.
    approach_psi: float
    approach_s: float

    def errors(self, seen: Sighting) -> tuple[float, float]:
        """(error compared with the tolerance, Euclidean error), px, of a sighting."""

    def correction(self, seen: Sighting) -> np.ndarray:
        """The next fine move dP for ``joints`` from the last sighting, psi (eq. 8)."""

    def learn(self, dp_psi: np.ndarray, before: Sighting, after: Sighting) -> bool:
        """Learn from a move that changed ``joints`` by ``dp_psi`` (eq. 11); True when the
        network was updated."""

    # Optional: ``move_fields(seen) -> dict`` of Move fields that replace or add to the
    # position ones (the grasp session's: its orientation error, and reached meaning both
    # tolerances met).


def _move_fields(target: FineTarget, seen: Sighting) -> dict:
    extra = getattr(target, "move_fields", None)
    return extra(seen) if extra is not None else {}


@dataclass(frozen=True)
class FineOutcome:
    """How a fine loop ended. ``lost``: the lights were lost after a move (``seen`` is
    then the last sighting that had them, and the reach is void)."""

    seen: Sighting
    error_px: float
    error_euclid_px: float
    moves: int  # fine and extra moves made
    extra_moves: int
    capped: bool  # stopped at fine.max_moves without reaching the tolerance
    updates: int  # moves the network learnt from
    lost: bool = False


def fine_loop(observer: Observer, fine: FineMoveConfig, target: FineTarget, start: Sighting,
              check_stop: Callable[[], None]) -> FineOutcome:
    """Fine (and extra) moves from the sighting ``start`` until ``target`` is reached, the
    cap is hit or the lights are lost (blocks). ``check_stop`` raises to abandon the
    reach; it is called after every move."""
    seen = start
    err, euc = target.errors(seen)
    n = n_extra = n_updates = 0
    last_dp = np.zeros(len(target.joints))
    capped = False
    while err > target.tolerance_px:
        if n >= fine.max_moves:
            capped = True
            break
        kind = move_kind(n + 1, fine)
        if kind == "extra":
            dp = extra_move(last_dp, fine.extra_scale)
            n_extra += 1
        else:
            with observer.timer("learning"):
                dp = target.correction(seen)
        before = observer.commanded_joints(target.joints)
        sent = observer.approach(target.joints, before + dp, target.approach_psi,
                                 target.approach_s, every_joint=False)
        dp_sent = sent - before  # after clipping and quantisation
        after = observer.look(kind)
        n += 1
        if not after.ok:
            check_stop()
            return FineOutcome(seen, err, euc, n, n_extra, False, n_updates, lost=True)
        with observer.timer("learning"):
            if target.learn(dp_sent, seen, after):
                n_updates += 1
        if np.any(dp_sent != 0):
            last_dp = dp_sent
        seen = after
        err, euc = target.errors(seen)
        fields = dict(step=observer.step, move=observer.move - 1, t_s=observer.arm.now(),
                      kind=kind, index=n, pressures_psi=tuple(map(float, sent)),
                      dp_psi=tuple(map(float, dp_sent)), u=tuple(map(float, seen.u)),
                      error_px=err, error_euclid_px=euc, tolerance_px=target.tolerance_px,
                      reached=err <= target.tolerance_px)
        observer.emit(Move(**{**fields, **_move_fields(target, seen)}))
        check_stop()
    return FineOutcome(seen, err, euc, n, n_extra, capped, n_updates)

"""Stage timers a session is handed: where its wall time goes, for `softarm bench train`.

A session wraps each stage of its work in ``with timer(stage):``

- ``"arm"``:      commanding, settling, capturing, reading ground truth, resting (blocks
                  on the arm; on the simulator this is physics and rendering);
- ``"vision"``:   finding the lights in both frames;
- ``"learning"``: the network's moves (ranking, coarse, fine) and learning rules;
- ``"events"``:   handing events to the sinks (recording, live view).

Stages do not nest, so their times add up to the part of the wall time the session
accounts for. The default :data:`NO_TIMING` measures nothing; :class:`StageTimes`
adds up wall seconds and counts calls per stage. The benchmark hands the real
session a ``StageTimes`` and reads it afterwards: the code path is `softarm train`'s.
"""

from __future__ import annotations

import contextlib
import time
from typing import Callable, ContextManager, Iterator, Protocol

STAGES = ("arm", "vision", "learning", "events")


class StageTimer(Protocol):
    """``with timer(stage):`` around one stage of a session's work."""

    def __call__(self, stage: str) -> ContextManager[None]: ...


class _NoTiming:
    """Measures nothing (the default): one shared, reusable null context."""

    _null = contextlib.nullcontext()

    def __call__(self, stage: str) -> ContextManager[None]:
        return self._null


NO_TIMING: StageTimer = _NoTiming()


class StageTimes:
    """Wall seconds (``seconds``) and number of calls (``calls``) per stage, summed.

    ``clock`` returns seconds (default ``time.perf_counter``); reading it is the only
    cost added to a stage."""

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(STAGES, 0.0)
        self.calls: dict[str, int] = dict.fromkeys(STAGES, 0)
        self._clock = clock

    @contextlib.contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        if stage not in self.seconds:
            raise ValueError(f"unknown stage {stage!r}; known: {', '.join(STAGES)}")
        t0 = self._clock()
        try:
            yield
        finally:
            self.seconds[stage] += self._clock() - t0
            self.calls[stage] += 1

"""`softarm check controller NAME`: the controller contract as a command (the idea of
Gymnasium's ``check_env``), one line per check, for any installed kind.

- determinism: two controllers from the same seed, driven through the same reaches of a
  fixed linear plant (pure numbers, no arm), ask for the same moves, bit for bit;
- snapshot: ``to_arrays`` -> ``from_arrays`` -> ``to_arrays`` gives the same arrays, and
  the restored controller then asks for the same moves as the original;
- no I/O: while it is driven, nothing opens a file or socket, starts a process or reads
  a clock (an audit hook, :func:`sys.addaudithook`, and the time functions counted);
- target pressures: in a short real run on the simulated arm, no value handed to the
  controller is a target's own pressures (the paper's rule: the network never sees them);
- learns: in that run the controller needs fewer fine moves per target after learning
  than the same fresh controller, learning off, needs for the same targets.

Assembly (arm through arm/factory.py, the position session, a ListSink); blocks for the
short real run (two of ``steps`` reaches on the simulator).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from contextlib import contextmanager
from typing import Callable, Iterator

import numpy as np

from softarm_cli.config import Config
from softarm_cli.controllers import CONTROLLERS, babble_targets

# the audit events that are I/O (files, sockets, processes), see the audit events table
_IO_EVENTS = ("open", "os.listdir", "os.scandir", "os.remove", "os.rename", "os.mkdir",
              "os.rmdir", "os.chdir", "os.system", "os.exec", "os.posix_spawn", "os.spawn",
              "os.fork", "subprocess.Popen", "socket.connect", "socket.bind",
              "socket.getaddrinfo", "socket.sendto", "shutil.copyfile", "shutil.rmtree")
_CLOCKS = ("time", "perf_counter", "monotonic", "process_time", "time_ns", "perf_counter_ns",
           "monotonic_ns", "sleep")


@dataclasses.dataclass
class CheckLine:
    name: str
    ok: bool
    detail: str


class _Watch:
    """Counts I/O audit events and clock calls while ``on``."""

    def __init__(self) -> None:
        self.on = False
        self.seen: list[str] = []
        sys.addaudithook(self._hook)

    def _hook(self, event: str, args) -> None:
        if self.on and event.startswith(_IO_EVENTS):
            self.seen.append(f"{event} {str(args)[:80]}")

    @contextmanager
    def watching(self) -> Iterator[None]:
        saved = {name: getattr(time, name) for name in _CLOCKS}

        def counted(name: str, f: Callable) -> Callable:
            def call(*a, **k):
                if self.on:
                    self.seen.append(f"time.{name}()")
                return f(*a, **k)
            return call

        for name, f in saved.items():
            setattr(time, name, counted(name, f))
        self.on = True
        try:
            yield
        finally:
            self.on = False
            for name, f in saved.items():
                setattr(time, name, f)


_WATCH: _Watch | None = None


def _plant(cfg: Config) -> Callable[[np.ndarray], np.ndarray]:
    """A fixed linear stand-in for the arm: lights v (px) = c + M p for pressures p (psi),
    M of the order of the image over the target pressure range."""
    g = np.random.default_rng(20240601)
    lo, hi = np.asarray(cfg.targets.pressure_min_psi), np.asarray(cfg.targets.pressure_max_psi)
    M = g.uniform(-1.0, 1.0, (4, 3)) * (0.5 * cfg.camera1.width_px / (hi - lo))[None, :]
    c = np.array([cfg.camera1.width_px, cfg.camera1.height_px,
                  cfg.camera2.width_px, cfg.camera2.height_px]) / 2.0 - M @ (0.5 * (lo + hi))
    return lambda p: c + M @ np.asarray(p, dtype=float)


def _drive(ctrl, cfg: Config, reaches: int, seed: int, t0: int = 0) -> list[np.ndarray]:
    """``reaches`` reaches of the linear plant, learning on: every move the controller
    asks for, in order (pure numbers)."""
    plant = _plant(cfg)
    g = np.random.default_rng(seed)
    lo, hi = np.asarray(cfg.targets.pressure_min_psi), np.asarray(cfg.targets.pressure_max_psi)
    moves = []
    for t in range(t0, t0 + reaches):
        u = plant(g.uniform(lo, hi))
        reach = ctrl.coarse(u)
        p = np.clip(np.asarray(reach.pressures_psi, dtype=float), lo, hi)
        moves.append(np.asarray(reach.pressures_psi, dtype=float).copy())
        v = plant(p)
        reach.started(p, v, True)
        for _ in range(3):
            dp = np.asarray(reach.correction(v), dtype=float)
            moves.append(dp.copy())
            p2 = np.clip(p + dp, lo, hi)
            v2 = plant(p2)
            reach.moved(p2 - p, v, v2, True)
            p, v = p2, v2
        ctrl.finish(reach, t, True)
    return moves


def _same(a: list, b: list) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))


def check_determinism(kind, cfg: Config) -> CheckLine:
    a = kind.initial(cfg, np.random.default_rng(7))
    b = kind.initial(cfg, np.random.default_rng(7))
    ma, mb = _drive(a, cfg, 20, 1), _drive(b, cfg, 20, 1)
    ok = _same(ma, mb)
    return CheckLine("same seed, same moves", ok,
                     f"{len(ma)} moves of 20 reaches agree bit for bit" if ok else
                     "two controllers from seed 7 asked for different moves on the same reaches")


def check_snapshot(kind, cfg: Config) -> CheckLine:
    ctrl = kind.initial(cfg, np.random.default_rng(7))
    _drive(ctrl, cfg, 15, 2)
    arrays = ctrl.to_arrays()
    again = kind.from_arrays(cfg, {k: np.copy(v) for k, v in arrays.items()})
    back = again.to_arrays()
    if arrays.keys() != back.keys():
        return CheckLine("snapshot round-trips", False,
                         f"arrays {sorted(arrays)} came back as {sorted(back)}")
    diff = [k for k in arrays if not (np.array_equal(arrays[k], back[k])
                                      and np.asarray(arrays[k]).dtype == np.asarray(back[k]).dtype)]
    if diff:
        return CheckLine("snapshot round-trips", False, f"{', '.join(diff)} changed")
    if not _same(_drive(ctrl, cfg, 10, 3, 15), _drive(again, cfg, 10, 3, 15)):
        return CheckLine("snapshot round-trips", False,
                         "the restored controller asks for other moves than the original")
    return CheckLine("snapshot round-trips", True,
                     f"{len(arrays)} arrays exact; the restored controller moves the same")


def check_no_io(kind, cfg: Config) -> CheckLine:
    global _WATCH
    if _WATCH is None:
        _WATCH = _Watch()
    ctrl = kind.initial(cfg, np.random.default_rng(7))
    _drive(ctrl, cfg, 3, 4)  # warm up: imports the controller makes on first use
    _WATCH.seen.clear()
    with _WATCH.watching():
        ctrl = kind.initial(cfg, np.random.default_rng(8))
        _drive(ctrl, cfg, 10, 5)
        kind.from_arrays(cfg, ctrl.to_arrays())
    seen = list(_WATCH.seen)
    return CheckLine("no I/O, no clock", not seen,
                     "no file, socket, process or clock touched" if not seen else
                     f"{len(seen)} calls, first: {seen[0]}")


class _Spy:
    """Wraps a controller and its reaches; keeps every array handed to them."""

    def __init__(self, inner, handed: list) -> None:
        self._inner, self._handed = inner, handed

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def coarse(self, u):
        self._handed.append(np.asarray(u, dtype=float))
        return _SpyReach(self._inner.coarse(u), self._handed)

    def finish(self, reach, t, learn):
        return self._inner.finish(reach._inner, t, learn)


class _SpyReach:
    def __init__(self, inner, handed: list) -> None:
        self._inner, self._handed = inner, handed

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def started(self, sent_psi, v, learn):
        self._handed += [np.asarray(sent_psi, dtype=float), np.asarray(v, dtype=float)]
        return self._inner.started(sent_psi, v, learn)

    def correction(self, v):
        self._handed.append(np.asarray(v, dtype=float))
        return self._inner.correction(v)

    def moved(self, dP, v_before, v_after, learn):
        self._handed += [np.asarray(a, dtype=float) for a in (dP, v_before, v_after)]
        return self._inner.moved(dP, v_before, v_after, learn)


@dataclasses.dataclass(frozen=True)
class ShortRun:
    """What the short real run measured: fine moves per target over steps N/2..N-1 with
    learning on (``learnt``) and, for the same targets, by the same fresh controller with
    learning off (``never``; a reach that lost the lights has no entry); how many arrays
    were handed to the controller, over how many targets, and how many of them were a
    target's own pressures (``leaked``)."""

    steps: int
    learnt: tuple[int, ...]
    never: tuple[int, ...]
    handed: int
    targets: int
    leaked: int

    def lines(self) -> tuple[CheckLine, CheckLine]:
        """The two check lines of the run: target pressures, and learning."""
        n = self.steps
        line1 = CheckLine("target pressures never handed to it", self.leaked == 0,
                          f"{self.handed} values handed over {self.targets} targets, none a "
                          "target's pressures" if self.leaked == 0 else
                          f"{self.leaked} values handed to it were a target's own pressures")
        a = float(np.mean(self.learnt)) if self.learnt else float("nan")
        b = float(np.mean(self.never)) if self.never else float("nan")
        ok = bool(self.never) and bool(self.learnt) and a < b
        return line1, CheckLine("learns on the simulated arm", ok,
                                f"fine moves per target {b:.2f} unlearnt -> {a:.2f} after "
                                f"{n // 2} steps of learning (steps {n // 2}-{n - 1})")


def short_run(kind, cfg: Config, steps: int) -> ShortRun:
    """The short real run on the simulated arm (or the arm ``cfg`` names): ``steps``
    learning steps from seed ``run.seed``, then the same fresh controller (after its
    babbling, when it babbles), learning off, on the targets of the second half, from a
    cold arm (blocks)."""
    from softarm_cli.arm.factory import make_arm
    from softarm_cli.record.events import ListSink, Target
    from softarm_cli.sessions.position import PositionSession, train

    handed: list = []
    sink = ListSink()
    rng = np.random.default_rng(cfg.run.seed)
    arm = make_arm(cfg, seed=cfg.run.seed)
    babbled = None
    # the kind handed in decides, not the one cfg names (a kind under test may be neither)
    k_babble = babble_targets(cfg, kind)
    try:
        session = PositionSession(arm, _Spy(kind.initial(cfg, rng), handed), cfg, sink, rng)
        if k_babble > 0:
            seen = session.observe_targets(k_babble)
            start = kind.initial(cfg, rng, seen)
            # the frozen run starts where learning started, babbling included
            babbled = {k: np.copy(v) for k, v in start.to_arrays().items()}
            session.use(_Spy(start, handed))
        learnt = [s.fine_moves for s in train(session, 0, steps).summaries
                  if s.step >= steps // 2]
    finally:
        arm.close()
    targets = [np.asarray(e.pressures_psi[:3]) for e in sink.events if isinstance(e, Target)]
    leaked = sum(1 for a in handed if a.shape == (3,)
                 for p in targets if np.allclose(a, p, rtol=0, atol=1e-9))
    rng = np.random.default_rng(cfg.run.seed)
    arm = make_arm(cfg, seed=cfg.run.seed)
    try:
        # targets are drawn per step, so these are the learnt run's targets N/2..N-1;
        # the random start is drawn in either case, so that without babbling the rng
        # stands where the learnt run's did
        fresh = kind.initial(cfg, rng)
        if babbled is not None:
            fresh = kind.from_arrays(cfg, babbled)
        frozen = PositionSession(arm, fresh, cfg, ListSink(), rng, learn=False)
        never = [s.fine_moves for s in (frozen.step(t) for t in range(steps // 2, steps))
                 if s is not None]
    finally:
        arm.close()
    return ShortRun(steps, tuple(learnt), tuple(never), len(handed), len(targets), leaked)


def real_run(kind, cfg: Config, steps: int) -> tuple[CheckLine, CheckLine]:
    """The two check lines of :func:`short_run` (blocks)."""
    return short_run(kind, cfg, steps).lines()


def check_controller(name: str, cfg: Config, steps: int = 40,
                     say: Callable[[CheckLine], None] = lambda line: None) -> list[CheckLine]:
    """Every check of the controller kind ``name`` (a ConfigError names the installed
    kinds when there is none) under ``cfg`` with ``controller.kind = name``; ``say``
    gets each line as it is known. Blocks for the real run."""
    kind = CONTROLLERS.get(name, key="controller")
    lines = []
    for check in (check_determinism, check_snapshot, check_no_io):
        try:
            line = check(kind, cfg)
        except Exception as exc:  # a broken plug-in fails its check, not the command
            line = CheckLine(check.__name__[6:].replace("_", " "), False,
                             f"raised {type(exc).__name__}: {exc}")
        lines.append(line)
        say(line)
    try:
        found = real_run(kind, cfg, steps)
    except Exception as exc:
        found = (CheckLine("short real run", False, f"raised {type(exc).__name__}: {exc}"),)
    for line in found:
        lines.append(line)
        say(line)
    return lines

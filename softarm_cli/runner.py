"""The thin shell between the CLI and the sessions: builds arm, network, sinks; runs; cleans up.

Everything here is assembly: which file to write, which snapshot to resume from,
signal handling so that Ctrl-C or SIGTERM stops after the current move with the
recording closed and the arm in its safe state. The experiment itself lives in
``sessions/``.
"""

from __future__ import annotations

import datetime as _dt
import signal
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from softarm_cli.arm.factory import make_arm
from softarm_cli.config import Config, config_from_toml, dump_toml
from softarm_cli.control.network import NeuralMap
from softarm_cli.errors import RecordingError, UsageError
from softarm_cli.record.events import EventSink, FanOut
from softarm_cli.sessions.position import (
    PositionSession,
    TrainOutcome,
    evaluate,
    initial_network,
    rng_from_snapshot,
    train,
)
from softarm_cli.sessions.resume import Command, Rest, resume_at


def default_out(cfg: Config, kind: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(cfg.run.out_dir) / f"{stamp}-{kind}.mcap"


def _fresh_path(path: Path) -> Path:
    if path.exists():
        raise UsageError(f"{path} already exists; choose another --out (recordings are never "
                         "overwritten)")
    if path.suffix != ".mcap":
        raise UsageError(f"--out {path}: the recording must end in .mcap")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


class StopFlag:
    """Set by SIGINT/SIGTERM; a second Ctrl-C interrupts at once."""

    def __init__(self) -> None:
        self.set = False

    def __call__(self) -> bool:
        return self.set


@contextmanager
def stop_on_signals() -> Iterator[StopFlag]:
    flag = StopFlag()

    def handler(signum, frame):  # noqa: ARG001
        if flag.set and signum == signal.SIGINT:
            raise KeyboardInterrupt
        flag.set = True
        print("\nstopping after the current move (Ctrl-C again to abort at once) ...",
              file=sys.stderr)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_info(kind: str, argv: list[str], seed: int) -> dict:
    return {"kind": kind, "command_line": " ".join(argv), "seed": str(seed)}


def make_view(mode: str | None, cfg: Config, name: str, fallback: Path,
              say=print) -> EventSink | None:
    """The live Rerun view of ``--view MODE`` (None without one); says where it is."""
    if not mode:
        return None
    from softarm_cli.viz.view import RerunView

    view = RerunView.from_option(mode, cfg.view, recording_name=name, scene=cfg,
                                 spawn_fallback=fallback)
    if view.message:
        say(view.message)
    return view


def _hold(view: EventSink | None, say=print) -> None:
    """A served viewer stays up after the session until Ctrl-C (only on a terminal)."""
    if view is not None and getattr(view, "mode", None) is not None \
            and view.mode.kind == "serve" and sys.stdin.isatty():
        say("session finished; the viewer is still served - Ctrl-C to stop it")
        view.hold()


@dataclass
class TrainRun:
    out: Path
    outcome: TrainOutcome


@dataclass
class ResumePoint:
    """Where a resumed run starts: the recorded config, the network and random state of
    the snapshot, its step and move, and the arm's history up to it (sessions/resume.py)."""

    cfg: Config
    net: NeuralMap
    rng: np.random.Generator
    step: int  # the first step the resumed run makes
    move: int
    history: list


def resume_point(resume: Path, at_step: int | None = None) -> ResumePoint:
    """The snapshot a resumed run starts from: the last one, or the one a run made before
    step ``at_step`` (refused, naming the steps that have one, when there is none)."""
    from softarm_cli.record.reader import open_recording

    rec = open_recording(resume)
    cfg = config_from_toml(rec.config_toml, f"{resume} (recorded config)")
    if at_step is None:
        snap = rec.load_snapshot("last")
    else:
        # a snapshot taken before step N is stored as the one of step N - 1
        have = sorted({step + 1 for step, _ in rec.snapshots()})
        if at_step not in have:
            listed = ", ".join(map(str, have)) or "none"
            raise UsageError(f"--at-step {at_step}: {resume} has a network snapshot only "
                             f"before steps {listed} (every run.snapshot_every steps)")
        snap = rec.load_snapshot(at_step - 1)
    if "session_rng_state" not in snap.arrays:
        raise RecordingError(f"{resume}: its network snapshot has no session state to resume")
    step = int(snap.arrays["session_next_step"])
    return ResumePoint(cfg, NeuralMap.from_arrays(cfg.network, snap.arrays),
                       rng_from_snapshot(snap.arrays), step, snap.move,
                       arm_history(resume, snap.move))


def arm_history(path: Path, move: int) -> list:
    """What the arm of the run recorded in ``path`` went through before its observation
    ``move`` (a snapshot's move: every command before a snapshot was followed by an
    observation before it): the run it was resumed from, up to its resume point, the
    rest between the two, then its own pressure commands (sessions.resume's Command and
    Rest). Blocks on reading."""
    from softarm_cli.record.events import PressureCommandEvent
    from softarm_cli.record.reader import open_recording

    rec = open_recording(path)
    info = rec.run_info
    history: list = []
    if "resumed_from" in info:
        parent = Path(info["resumed_from"])
        if "resumed_at_move" not in info or not parent.exists():
            raise RecordingError(f"{path} was resumed from {parent}, which is needed to "
                                 "rebuild the arm's state and is not there (or is older "
                                 "than this version)")
        history = arm_history(parent, int(info["resumed_at_move"]))
        if float(info.get("rest_s", 0.0)) > 0:
            history.append(Rest(float(info["rest_s"])))
    history += [Command(e.pressures_psi) for e in rec.events(kinds=(PressureCommandEvent,))
                if e.move < move]
    return history


def run_train(cfg: Config, out: Path | None, resume: Path | None, steps: int | None,
              view: str | None, argv: list[str], on_step=None, progress_factory=None,
              say=print, at_step: int | None = None, rest_s: float = 0.0) -> TrainRun:
    """Train (or resume) and record to ``out``. Blocks until done or stopped. A resumed
    run starts from the last snapshot of ``resume`` (or the one before step ``at_step``)
    on an arm brought to the state it had there, after ``rest_s`` s of rest."""
    from softarm_cli.record.writer import McapRecorder

    if not 0.0 <= rest_s < float("inf"):
        raise UsageError(f"--rest-s {rest_s:g}: allowed a finite number of seconds >= 0")
    first_step = 0
    net: NeuralMap | None = None
    rng = np.random.default_rng(cfg.run.seed)
    if resume is not None:
        point = resume_point(resume, at_step)
        cfg, net, rng, first_step = point.cfg, point.net, point.rng, point.step
    last_step = steps if steps is not None else cfg.run.steps
    if resume is not None and steps is None and last_step <= first_step:
        last_step = first_step + cfg.run.steps
    if last_step <= first_step:
        raise UsageError(f"--steps {last_step}: the run is already at step {first_step}; "
                         f"give a larger total")
    out = _fresh_path(out if out is not None else default_out(cfg, "train"))
    info = run_info("train", argv, cfg.run.seed)
    if resume is not None:
        info["resumed_from"] = str(resume.resolve())
        info["resumed_at_step"] = str(first_step)
        info["resumed_at_move"] = str(point.move)
        info["rest_s"] = str(float(rest_s))
    fresh = net is None
    if fresh:
        net = initial_network(cfg, rng)
    arm = make_arm(cfg, seed=cfg.run.seed)
    sink = None
    try:
        recorder = McapRecorder(out, dump_toml(cfg), info)
        live = make_view(view, cfg, out.stem, out.with_suffix(".rrd"), say=say)
        sink = FanOut(recorder, live)
        with stop_on_signals() as stop:
            session = PositionSession(arm, net, cfg, sink, rng, learn=True,
                                      start=cfg.targets.start, stop=stop)
            if fresh and cfg.network.init_targets > 0:
                session.net = initial_network(cfg, rng,
                                              session.observe_targets(cfg.network.init_targets))
            if resume is not None and not resume_at(session.observer, point.history,
                                                    first_step, point.move, rest_s,
                                                    str(resume), stop):
                outcome = TrainOutcome(first_step, first_step, [], True, 0)
            elif progress_factory is not None:
                with progress_factory(last_step, first_step) as bar:
                    outcome = train(session, first_step, last_step, on_step=bar.update)
            else:
                outcome = train(session, first_step, last_step, on_step=on_step)
        recorder.close()  # the recording is complete before anyone waits on the viewer
        _hold(live, say)
    finally:
        try:
            if sink is not None:
                sink.close()
        finally:
            arm.close()
    return TrainRun(out, outcome)


def load_trained(run: Path) -> tuple[Config, NeuralMap, object]:
    """The recorded config and the final (or last) network of a recording."""
    from softarm_cli.record.reader import open_recording

    rec = open_recording(run)
    cfg = config_from_toml(rec.config_toml, f"{run} (recorded config)")
    snap = rec.load_snapshot("final")
    return cfg, NeuralMap.from_arrays(cfg.network, snap.arrays), rec


def run_evaluate(run: Path, targets: int, seed: int, start: str, view: str | None,
                 progress_factory=None, say=print, warm_up: int = 0,
                 rest_s: float = 0.0) -> list:
    """Reach ``targets`` fresh targets with the recording's final network, learning frozen."""
    from softarm_cli.record.events import ListSink

    cfg, net, _ = load_trained(run)
    arm = make_arm(cfg, seed=seed)
    name = f"{run.stem}-evaluate"
    live = make_view(view, cfg, name, run.with_name(name + ".rrd"), say=say)
    sink = FanOut(ListSink(), live)
    try:
        with stop_on_signals() as stop:
            session = PositionSession(arm, net, cfg, sink, np.random.default_rng(seed),
                                      learn=False, start=start, stop=stop, targets_seed=seed)
            if progress_factory is None:
                result = evaluate(session, targets, warm_up=warm_up, rest_s=rest_s)
            else:
                with progress_factory(warm_up + targets, 0) as bar:
                    result = evaluate(session, targets, on_step=bar.update, warm_up=warm_up,
                                      rest_s=rest_s)
        _hold(live, say)
        return result
    finally:
        try:
            sink.close()
        finally:
            arm.close()

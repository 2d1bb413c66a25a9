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


def run_train(cfg: Config, out: Path | None, resume: Path | None, steps: int | None,
              view: str | None, argv: list[str], on_step=None, progress_factory=None,
              say=print) -> TrainRun:
    """Train (or resume) and record to ``out``. Blocks until done or stopped."""
    from softarm_cli.record.reader import open_recording
    from softarm_cli.record.writer import McapRecorder

    first_step = 0
    net: NeuralMap | None = None
    rng = np.random.default_rng(cfg.run.seed)
    if resume is not None:
        rec = open_recording(resume)
        cfg = config_from_toml(rec.config_toml, f"{resume} (recorded config)")
        snap = rec.load_snapshot("last")
        net = NeuralMap.from_arrays(cfg.network, snap.arrays)
        if "session_rng_state" not in snap.arrays:
            raise RecordingError(f"{resume}: its network snapshot has no session state to resume")
        rng = rng_from_snapshot(snap.arrays)
        first_step = int(snap.arrays["session_next_step"])
    last_step = steps if steps is not None else cfg.run.steps
    if resume is not None and steps is None and last_step <= first_step:
        last_step = first_step + cfg.run.steps
    if last_step <= first_step:
        raise UsageError(f"--steps {last_step}: the run is already at step {first_step}; "
                         f"give a larger total")
    out = _fresh_path(out if out is not None else default_out(cfg, "train"))
    info = run_info("train", argv, cfg.run.seed)
    if resume is not None:
        info["resumed_from"] = str(resume)
        info["resumed_at_step"] = str(first_step)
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
            if progress_factory is not None:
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


def load_trained(run: Path, overrides=()) -> tuple[Config, NeuralMap, object]:
    """The recorded config (with ``--set``-style ``overrides``, e.g. the arm to use) and the
    final (or last) network of a recording."""
    from softarm_cli.record.reader import open_recording

    rec = open_recording(run)
    cfg = config_from_toml(rec.config_toml, f"{run} (recorded config)", overrides)
    snap = rec.load_snapshot("final")
    return cfg, NeuralMap.from_arrays(cfg.network, snap.arrays), rec


def run_evaluate(run: Path, targets: int, seed: int, start: str, view: str | None,
                 progress_factory=None, say=print, warm_up: int = 0,
                 rest_s: float = 0.0, overrides=()) -> list:
    """Reach ``targets`` fresh targets with the recording's final network, learning frozen.
    ``overrides`` (``--set`` items) change the recorded config, e.g. which arm."""
    from softarm_cli.record.events import ListSink

    cfg, net, _ = load_trained(run, overrides)
    arm = make_arm(cfg, seed=seed)
    name = f"{run.stem}-evaluate"
    live = make_view(view, cfg, name, run.with_name(name + ".rrd"), say=say)
    sink = FanOut(ListSink(), live)
    try:
        with stop_on_signals() as stop:
            session = PositionSession(arm, net, cfg, sink, np.random.default_rng(seed),
                                      learn=False, start=start, stop=stop)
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

"""The thin shell between the CLI and the sessions: builds arm, view, recorder and the
experiment, runs it through the one run loop, cleans up.

Every command that runs an experiment (train, grasp train, evaluate, grasp demo, a sweep
trial, `softarm bench train`, `softarm run NAME`) goes through one assembly,
:func:`run_experiment`: config -> arm -> view -> recorder -> experiment (found by name
in softarm_cli/experiments.py) -> loop (sessions/loop.py) -> :class:`Run`. The command
functions below only prepare what differs (which snapshot to restore, the run
information, the options). Everything here is assembly: which file to write, which snapshot to resume from,
signal handling so that Ctrl-C or SIGTERM stops after the current move with the
recording closed and the arm in its safe state, and the files a command leaves
(recording, frames, JSON). The experiment itself lives in ``sessions/``.

The order of a run is what keeps a failed start from leaving anything behind: every
check that can fail without touching anything (config, view mode, served ports, output
folders) runs first; then the recording is created exclusively (``output``), then the
live view and the arm are built (:func:`arm_and_view`). A run that fails or is stopped
before its first learning step removes the recording it created, so a name is never
blocked by a file without a step. Every call blocks until the run is over.
"""

from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from softarm_cli import output
from softarm_cli.arm.factory import make_arm, make_workcell
from softarm_cli.arm.protocol import Arm
from softarm_cli.config import Config, config_from_toml, dump_toml
from softarm_cli.control.controller import Controller
from softarm_cli.controllers import controller_from_arrays, grasp_refusal
from softarm_cli.errors import (OutputError, RecordingError, SoftarmError, UsageError, add_line,
                                recorded_line)
from softarm_cli.experiments import EXPERIMENTS
from softarm_cli.record.events import EventSink, FanOut
from softarm_cli.sessions.experiment import Outcome, Setup
from softarm_cli.sessions.loop import run_experiment as loop_run
from softarm_cli.sessions.position import rng_from_snapshot
from softarm_cli.sessions.resume import Command, Rest
from softarm_cli.sessions.timing import NO_TIMING, StageTimer

Say = Callable[[str], None]

# The longest --rest-s evaluate and train --resume accept: a week is far beyond the slowest cooling and
# creep of the default plant (1200 s and 120 s time constants) and keeps the arm clock
# (float s, integer control periods) exact; longer rests change nothing but the clock.
MAX_REST_S = 7 * 24 * 3600.0


def _check_rest(rest_s: float) -> None:
    if not 0 <= rest_s <= MAX_REST_S:
        raise UsageError(f"--rest-s {rest_s:g}: allowed 0 .. {MAX_REST_S:g} s (7 days; "
                         "longer rests change nothing more in the plant)")

class StopFlag:
    """Set by SIGINT/SIGTERM; a second Ctrl-C interrupts at once."""

    def __init__(self) -> None:
        self.set = False
        self.release: Callable[[], None] = lambda: None  # give the signals back early

    def __call__(self) -> bool:
        return self.set


@contextmanager
def stop_on_signals() -> Iterator[StopFlag]:
    """SIGINT and SIGTERM set the flag (and say so once) instead of killing the process.
    Off the main thread (a Dask worker's task) signals cannot be caught: the flag then
    stays unset and the process's owner stops it."""
    flag = StopFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):  # noqa: ARG001
        if flag.set and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if not flag.set:
            print("\nstopping after the current move (Ctrl-C again to abort at once) ...",
                  file=sys.stderr)
        flag.set = True

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def release() -> None:
        for s, h in old.items():
            signal.signal(s, h)
        old.clear()

    flag.release = release
    try:
        yield flag
    finally:
        release()


def run_info(kind: str, argv: list[str], seed: int) -> dict:
    return {"kind": kind, "command_line": " ".join(argv), "seed": str(seed)}


# ----------------------------------------------------------------------------- view + arm
def check_view(mode: str | None, cfg: Config, fallback: Path | None,
               force: bool = False) -> None:
    """Every check of ``--view MODE`` that can fail, opening nothing (see
    ``viz.view.preflight``). Raises UsageError or OutputError with one line."""
    if not mode:
        return
    from softarm_cli.viz.view import preflight

    preflight(mode, cfg.view, spawn_fallback=fallback, force=force)


def make_view(mode: str | None, cfg: Config, name: str, fallback: Path, say: Say = print,
              force: bool = False) -> EventSink | None:
    """The live Rerun view of ``--view MODE`` (None without one); says where it is."""
    if not mode:
        return None
    from softarm_cli.viz.view import RerunView

    view = RerunView.from_option(mode, cfg.view, recording_name=name, scene=cfg,
                                 spawn_fallback=fallback, force=force)
    if view.message:
        say(view.message)
    return view


@dataclass
class Rig:
    """What a session runs on: the arm and the live view (None without ``--view``)."""

    arm: Arm
    live: EventSink | None


@contextmanager
def arm_and_view(cfg: Config, view: str | None, name: str, fallback: Path, *, seed: int,
                 say: Say = print, force: bool = False, workcell: bool = False) -> Iterator[Rig]:
    """Build the live view (if any), then the arm (``workcell``: with the grasp demo's
    scene); on leaving, however it is left, close the view and then the arm (which puts
    it in its safe state). Blocks while building."""
    live = make_view(view, cfg, name, fallback, say=say, force=force)
    try:
        arm = make_arm(cfg, seed=seed, workcell=workcell)
    except BaseException:
        if live is not None:
            live.close()
        raise
    try:
        yield Rig(arm, live)
    finally:
        try:
            if live is not None:
                live.close()
        finally:
            arm.close()


def _hold(view: EventSink | None, stop: StopFlag, say: Say = print) -> None:
    """A served viewer stays up after the session until Ctrl-C (only on a terminal);
    Ctrl-C then ends the wait at once, so the signals are given back first."""
    stop.release()
    if view is not None and getattr(view, "mode", None) is not None \
            and view.mode.kind == "serve" and sys.stdin.isatty():
        say("session finished; the viewer is still served - Ctrl-C to stop it")
        view.hold()


# ----------------------------------------------------------------------------- recordings
def _recorded_config(rec, path: Path, overrides=(), fresh_sections=()) -> Config:
    """The config a recording ran with, with ``--set``-style ``overrides`` (e.g. the arm
    to use); refuses one without (never the defaults). ``fresh_sections`` take the
    defaults instead of the recorded values (see ``config_from_toml``)."""
    return config_from_toml(rec.config_toml, f"{path} (recorded config)", overrides,
                            fresh_sections)


def load_trained(run: Path, which: str | int = "final", warn: Say | None = None,
                 overrides=()):
    """(config, controller, snapshot, recording) of a recording's final controller (or,
    with a warning naming its step, the last intact one), of the recorded
    ``controller.kind``. ``warn`` gets the reader's warnings; ``overrides`` (``--set``
    items) change the recorded config, e.g. which arm."""
    cfg, snap, rec = _recorded_snapshot(run, which, warn, overrides)
    return cfg, controller_from_arrays(cfg, snap.arrays), snap, rec


def _recorded_snapshot(run: Path, which: str | int, warn: Say | None, overrides,
                       fresh_sections=()):
    """(config, snapshot, recording): a recording's config and one network snapshot."""
    from softarm_cli.record.reader import open_recording

    rec = open_recording(run)
    cfg = _recorded_config(rec, run, overrides, fresh_sections)
    snap = rec.load_snapshot(which)
    if warn is not None:
        for w in rec.warnings:
            warn(w)
    return cfg, snap, rec


def load_grasp_trained(run: Path, which: str | int = "final", warn: Say | None = None,
                       overrides=(), fresh_sections=()):
    """(config, GraspNetworks, snapshot, recording) of a `softarm grasp train` recording's
    final network (or, with a warning naming its step, the last intact one): the
    position and the orientation network together. Raises ControllerError for a
    recording without an orientation network (a `softarm train` one). ``overrides``
    (``--set`` items) change the recorded config. Blocks on reading."""
    from softarm_cli.sessions.grasp import GraspNetworks

    cfg, snap, rec = _recorded_snapshot(run, which, warn, overrides, fresh_sections)
    return cfg, GraspNetworks.from_arrays(cfg, snap.arrays), snap, rec


def _create_recording(cfg: Config, out: Path | None, info: dict, prefix: str = "train"):
    """Create the recording exclusively: ``out``, or a new dated name in run.out_dir."""
    from softarm_cli.record.writer import McapRecorder

    toml = dump_toml(cfg)
    frames = cfg.record.frames
    if out is not None:
        return McapRecorder(out, toml, info, frames=frames)
    folder = Path(cfg.run.out_dir)
    output.prepare_folder(folder / "x.mcap", "the recording")
    path, f = output.create_unique(folder, prefix, ".mcap", "recording")
    return McapRecorder(path, toml, info, file=f, frames=frames)


def _check_out(out: Path | None, cfg: Config) -> None:
    """What can be known about the recording's name before it is created."""
    if out is None:
        output.prepare_folder(Path(cfg.run.out_dir) / "x.mcap", "the recording")
        return
    if out.suffix != ".mcap":
        raise UsageError(f"--out {out}: the recording must end in .mcap")
    output.refuse_existing(out, "the recording", hint="recordings are never overwritten; "
                           "choose another --out")
    output.prepare_folder(out, "the recording")


@dataclass
class Run:
    """What a run left: its recording (None: not recorded), its outcome, and whether the
    recording was removed because it held no step (stopped before the first)."""

    out: Path | None
    outcome: Outcome
    removed: bool = False


class Hooks:
    """Points of a run a benchmark times (all no-ops here): ``ready`` just before the
    first step (the arm, view and recorder built), ``done`` after the last, ``closed``
    once the recording is closed."""

    def ready(self, rig: Rig, recorder) -> None:
        pass

    def done(self) -> None:
        pass

    def closed(self) -> None:
        pass


def run_experiment(cfg: Config, name: str, last_step: int, *, out: Path | None = None,
                   record: bool = True, view: str | None = None, info: dict | None = None,
                   seed: int | None = None, first_step: int = 0, rng=None,
                   restore: dict | None = None, history=(), first_move: int = 0,
                   options: dict | None = None, view_name: str | None = None,
                   fallback: Path | None = None, say: Say = print, force: bool = False,
                   progress_factory=None, on_step=None, timer: StageTimer = NO_TIMING,
                   hooks: Hooks | None = None, arm_seed: int | None = None,
                   operator=None) -> Run:
    """Run the experiment ``name`` (softarm_cli/experiments.py) up to step ``last_step``
    - 1 from ``first_step``: the one assembly of every command. Checks what can fail
    without touching anything (the recording's name, the view), then creates the
    recording (``record``: ``out`` or a dated name in run.out_dir, prefixed as the
    experiment says; its run information ``info``; removed again when the experiment
    made no step), builds the live view and the arm
    (seeded ``arm_seed``, default ``seed``, default run.seed; with the scene when the experiment asks for
    it), the experiment (handed a :class:`Setup`: ``rng`` (default: from the seed),
    ``restore`` arrays, the arm's ``history``, ``options``) and runs it through the
    loop, snapshotting every run.snapshot_every steps when it snapshots.
    ``progress_factory(total, first)``: a progress bar whose ``update`` sees every step.
    ``operator(arm, cfg, truth, restore, stop)``: the person at a serial rig's workcell
    (``arm.factory.make_workcell``; None: nobody is asked). Blocks until done or stopped
    (SIGINT/SIGTERM)."""
    kind = EXPERIMENTS.get(name)
    seed = cfg.run.seed if seed is None else seed
    hooks = hooks or Hooks()
    with stop_on_signals() as stop:
        if record:
            _check_out(out, cfg)
        if fallback is None and out is not None:
            fallback = out.with_suffix(".rrd")
        check_view(view, cfg, fallback, force)
        with _recording(cfg, out if record else None, info or {}, view, stop, record=record,
                        prefix=kind.prefix, say=say, force=force, workcell=kind.workcell,
                        seed=seed if arm_seed is None else arm_seed, view_name=view_name,
                        fallback=fallback) as run:
            cell = None
            if kind.workcell:
                place = getattr(kind, "place")
                cell = make_workcell(cfg, run.rig.arm, lambda r: place(cfg, r),
                                     None if operator is None else
                                     (lambda truth: operator(run.rig.arm, cfg, truth, restore, stop)))
            try:
                setup = Setup(cfg, run.rig.arm, run.sink,
                              np.random.default_rng(seed) if rng is None else rng, seed, stop,
                              dict(options or {}), restore, list(history), first_step,
                              first_move, cell, timer)
                experiment = kind(setup)
                hooks.ready(run.rig, run.recorder)
                if progress_factory is not None:
                    with progress_factory(last_step, first_step) as bar:
                        outcome = loop_run(experiment, first_step, last_step,
                                           snapshot_every=cfg.run.snapshot_every, stop=stop,
                                           on_step=bar.update)
                else:
                    outcome = loop_run(experiment, first_step, last_step,
                                       snapshot_every=cfg.run.snapshot_every, stop=stop,
                                       on_step=on_step)
                run.stepped = bool(outcome.results)
                hooks.done()
            finally:
                if cell is not None:
                    cell.close()
            run.closed = hooks.closed
        return Run(run.out, outcome, run.removed)


@dataclass
class _Recording:
    """A run being recorded: where (None: not recorded), on which rig, into which sink
    (recording + live view); ``removed`` is set on leaving when it held no step."""

    out: Path | None
    rig: Rig
    sink: EventSink
    recorder: object | None
    removed: bool = False
    stepped: bool = False  # the experiment made a step (set by the body)
    closed: Callable[[], None] = lambda: None  # called once the recording is closed


@contextmanager
def _recording(cfg: Config, out: Path | None, info: dict, view: str | None, stop: StopFlag, *,
               record: bool = True, prefix: str = "train", say: Say = print,
               force: bool = False, workcell: bool = False, seed: int, view_name: str | None,
               fallback: Path | None) -> Iterator[_Recording]:
    """Create the recording (when ``record``), then the live view and the arm; the body
    runs the experiment into ``sink``. On a normal exit the recording is closed before a
    served viewer is held; after a failure it keeps what reached the disk. Either way a
    recording without a step is removed with its .rrd (``removed``). Blocks."""
    recorder = _create_recording(cfg, out, info, prefix) if record else None
    out = recorder.path if recorder is not None else None
    if out is not None:
        view_name = view_name or out.stem
        fallback = fallback or out.with_suffix(".rrd")
    rrd: list[Path] = []  # the .rrd this run writes, if any: it goes with an empty recording
    try:
        with arm_and_view(cfg, view, view_name or prefix, fallback, seed=seed, say=say,
                          force=force, workcell=workcell) as rig:
            if getattr(getattr(rig.live, "mode", None), "kind", None) == "save":
                rrd.append(rig.live.mode.path)
            run = _Recording(out, rig, FanOut(recorder, rig.live), recorder)
            yield run
            if recorder is None:
                run.closed()
                _hold(rig.live, stop, say)
                return
            recorder.close()  # the recording is complete before anyone waits on the viewer
            run.closed()
            if run.stepped:
                _hold(rig.live, stop, say)
    except BaseException as exc:
        if recorder is not None:
            _abandon(recorder, rrd)
            if isinstance(exc, SoftarmError) and not isinstance(exc, RecordingError) \
                    and recorder.steps_written and recorder.last_step is not None:
                # what the file keeps (a RecordingError says where its file stops itself;
                # a file without a step is gone, and a failed start stays one line)
                add_line(exc, recorded_line(recorder.path, recorder.steps_written,
                                            recorder.last_step))
        raise
    if recorder is not None:
        run.removed = not run.stepped and _remove_empty(recorder, rrd)


@dataclass
class ResumePoint:
    """Where a resumed run starts: the recorded config, the network and random state of
    the snapshot, its step and move, and the arm's history up to it (sessions/resume.py)."""

    cfg: Config
    net: Controller
    arrays: dict  # the snapshot's arrays (the experiment restores from them)
    rng: np.random.Generator
    step: int  # the first step the resumed run makes
    move: int
    history: list


def resume_point(resume: Path, at_step: int | None = None,
                 warn: Say | None = None) -> ResumePoint:
    """The snapshot a resumed run starts from: the last one, or the one a run made before
    step ``at_step`` (refused, naming the steps that have one, when there is none), and
    the arm's history up to it. Blocks on reading."""
    from softarm_cli.record.reader import open_recording

    which: str | int = "last"
    if at_step is not None:
        # a snapshot taken before step N is stored as the one of step N - 1
        have = sorted({step + 1 for step, _ in open_recording(resume).snapshots()})
        if at_step not in have:
            listed = ", ".join(map(str, have)) or "none"
            raise UsageError(f"--at-step {at_step}: {resume} has a network snapshot only "
                             f"before steps {listed} (every run.snapshot_every steps)")
        which = at_step - 1
    cfg, net, snap, _ = load_trained(resume, which, warn=warn)
    if "session_rng_state" not in snap.arrays:
        raise RecordingError(f"{resume}: its network snapshot has no session state to resume")
    return ResumePoint(cfg, net, snap.arrays, rng_from_snapshot(snap.arrays),
                       int(snap.arrays["session_next_step"]), snap.move,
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
              say: Say = print, warn: Say = print, force: bool = False,
              at_step: int | None = None, rest_s: float = 0.0,
              info: dict | None = None, timer: StageTimer = NO_TIMING,
              hooks: Hooks | None = None) -> Run:
    """`softarm train`: the ``train`` experiment, recorded to ``out``. Blocks until done
    or stopped. ``force`` lets ``--view save:`` overwrite an existing .rrd (never a
    recording). A resumed run starts from the last snapshot of ``resume`` (or the one
    before step ``at_step``) on an arm brought to the state it had there, after
    ``rest_s`` s of rest. ``info`` is added to the recording's run information (e.g. a
    sweep's trial)."""
    _check_rest(rest_s)
    first_step, restore, rng, history, move = 0, None, None, (), 0
    if resume is not None:
        point = resume_point(resume, at_step, warn=warn)
        cfg, rng, first_step = point.cfg, point.rng, point.step
        restore, history, move = point.arrays, point.history, point.move
    last_step = steps if steps is not None else cfg.run.steps
    if resume is not None and steps is None and last_step <= first_step:
        last_step = first_step + cfg.run.steps
    if last_step <= first_step:
        raise UsageError(f"--steps {last_step}: the run is already at step {first_step}; "
                         f"give a larger total")
    info = {**run_info("train", argv, cfg.run.seed), **(info or {})}
    options = {}
    if resume is not None:
        info["resumed_from"] = str(resume.resolve())
        info["resumed_at_step"] = str(first_step)
        info["resumed_at_move"] = str(move)
        info["rest_s"] = str(float(rest_s))
        options = {"rest_s": float(rest_s), "resumed_from": str(resume)}
    return run_experiment(cfg, "train", last_step, out=out, view=view, info=info,
                          first_step=first_step, rng=rng, restore=restore, history=history,
                          first_move=move, options=options, say=say, force=force,
                          progress_factory=progress_factory, on_step=on_step, timer=timer,
                          hooks=hooks)


def run_grasp_train(cfg: Config, out: Path | None, steps: int | None, view: str | None,
                    argv: list[str], progress_factory=None, say: Say = print,
                    force: bool = False) -> Run:
    """`softarm grasp train`: the ``grasp-train`` experiment (section IV: position and
    orientation together), recorded to ``out`` like `softarm train`. A controller kind
    that cannot learn the grasp task is refused with the reason it declares. Blocks
    until done or stopped."""
    why = grasp_refusal(cfg)
    if why:
        raise UsageError(f"controller.kind = {cfg.controller.kind!r}: `softarm grasp train` "
                         f"cannot learn with it: {why}")
    last_step = steps if steps is not None else cfg.grasp.steps
    return run_experiment(cfg, "grasp-train", last_step, out=out, view=view,
                          info=run_info("grasp-train", argv, cfg.run.seed), say=say,
                          force=force, progress_factory=progress_factory)


def run_grasp_demo(net: Path, trials: int, seed: int, out: Path | None, view: str | None,
                   argv: list[str], say: Say = print, warn: Say = print, force: bool = False,
                   overrides=(), on_trial=None, reachable: bool = True, mishaps=(),
                   operator=None) -> Run:
    """`softarm grasp demo`: the ``grasp-demo`` experiment, ``trials`` grasps of a
    cylinder the cameras find, with the final networks of the `softarm grasp train`
    recording ``net``, all recorded into ``out``. ``reachable=False`` places every
    cylinder out of the arm's reach (the failure path); ``mishaps`` are taken in turn
    (sessions/demo.py MISHAPS, "none"); ``operator``: the person at a serial rig's
    workcell (see :func:`run_experiment`; None: nobody is asked, ``--yes``). Blocks
    until done or stopped."""
    from softarm_cli.sessions.demo import mishap_cycle
    from softarm_cli.sessions.grasp import GraspNetworks

    try:
        mishap_cycle(mishaps)
    except ValueError as exc:
        raise UsageError(f"--mishaps: {exc}") from None
    # the arm, cameras and networks as trained; the workcell is the demo's own
    cfg, snap, _ = _recorded_snapshot(net, "final", warn, overrides, ("workcell",))
    GraspNetworks.from_arrays(cfg, snap.arrays)  # refuses a position run before anything
    info = run_info("grasp-demo", argv, seed)
    info["network"] = str(net)
    return run_experiment(cfg, "grasp-demo", trials, out=out, view=view, info=info,
                          seed=seed, restore=snap.arrays,
                          options={"reachable": reachable, "mishaps": list(mishaps)},
                          say=say, force=force, on_step=on_trial, arm_seed=cfg.run.seed,
                          operator=operator)


def run_evaluate(run: Path, targets: int, seed: int, start: str, view: str | None,
                 progress_factory=None, say: Say = print, warm_up: int = 0,
                 rest_s: float = 0.0, warn: Say = print, force: bool = False,
                 overrides=(), out: Path | None = None, info: dict | None = None) -> list:
    """`softarm evaluate`: the ``evaluate`` experiment (a grasp run's: ``grasp-evaluate``,
    both networks, position and orientation targets): ``targets`` fresh targets with
    the recording's final network, learning frozen; returns their summaries (not the
    warm-up's). ``overrides`` (``--set`` items) change the recorded config, e.g. which
    arm. ``out``: also record the evaluation there (.mcap, created exclusively; its run
    information says which run was evaluated, how, plus ``info``). Blocks."""
    _check_rest(rest_s)
    cfg, snap, rec = _recorded_snapshot(run, "final", warn, overrides)
    grasp_run = rec.run_info.get("kind") == "grasp-train"
    if grasp_run and (warm_up or rest_s or start != "target"):
        raise UsageError("--warm-up, --rest-s and --start random evaluate position runs; "
                         f"{run} is a `softarm grasp train` run")
    name = f"{run.stem}-evaluate"
    info = {**run_info("evaluate", sys.argv, seed), "evaluated": str(run.resolve()),
            "targets": str(targets), "start": start, "warm_up": str(warm_up),
            "rest_s": str(float(rest_s)), **(info or {})}
    result = run_experiment(cfg, "grasp-evaluate" if grasp_run else "evaluate",
                            warm_up + targets, out=out, record=out is not None, view=view,
                            info=info, seed=seed, restore=snap.arrays,
                            options={"start": start, "warm_up": warm_up, "rest_s": rest_s},
                            view_name=name, fallback=run.with_name(name + ".rrd"), say=say,
                            force=force, progress_factory=progress_factory)
    return result.outcome.results[warm_up:]


def _abandon(recorder, rrd: list[Path]) -> None:
    """After a failure: close the recording with what reached the disk (another error of
    it would only hide the first); remove it when it holds no learning step."""
    try:
        recorder.close()
    except RecordingError:
        pass
    if recorder.steps_written == 0:
        _remove_empty(recorder, rrd)


def _remove_empty(recorder, rrd: list[Path]) -> bool:
    """Remove a recording without a learning step, and the live view's .rrd beside it,
    so that neither blocks its name (True when the recording is gone)."""
    for p in rrd:
        output.remove_quietly(p)
    return output.remove_quietly(recorder.path)


# ----------------------------------------------------------------------------- arm pose
def run_pose(cfg: Config, pressures_psi: list[float], out_dir: Path, view: str | None,
             say: Say = print, force: bool = False) -> dict:
    """Send the arm to the pressures, look, write camera1.png and camera2.png (lights
    marked) into ``out_dir``; returns the JSON-ready result (psi, px, deg, s). Blocks."""
    import cv2

    from softarm_cli.sessions.pose import pose, pose_pressures
    from softarm_cli.vision.lights import draw_detections

    pose_pressures(cfg, pressures_psi)  # refused pressures make no folder
    paths = [out_dir / f"camera{i}.png" for i in (1, 2)]
    output.prepare_folder(paths[0], "camera frames")
    fallback = out_dir / "pose.rrd"
    check_view(view, cfg, fallback, force)
    with arm_and_view(cfg, view, "pose", fallback, seed=cfg.run.seed, say=say,
                      force=force) as rig:
        result = pose(rig.arm, cfg, pressures_psi, rig.live)
    obs = result.observation
    for path, img, det in zip(paths, obs.frames, obs.detections):
        _ok, buf = cv2.imencode(".png", draw_detections(img, det))  # uint8 BGR always encodes
        _write_bytes(path, buf.tobytes(), "a camera frame")
    return {"pressures_psi": list(result.pressures_psi),
            "u_px": list(obs.u) if obs.u is not None else None,
            "orientation": list(obs.orientation) if obs.orientation is not None else None,
            "lights": [{"camera": d.camera, "status": d.status,
                        "lights_px": [list(p) for p in d.lights_px]} for d in obs.detections],
            "settled": obs.settled, "settle_s": obs.settle_s,
            "joint_angles_deg": list(result.truth.joint_angles_deg) if result.truth else None,
            "frames": [str(p) for p in paths[:len(obs.frames)]]}


def _write_bytes(path: Path, data: bytes, what: str) -> None:
    output.refuse_existing(path, what, force=True)  # replaced, unless it is a recording
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise OutputError(output.os_error_line(exc, path, what)) from None


# ----------------------------------------------------------------------------- characterize
def run_characterize(cfg: Config, kind: str, joint: int, out: Path | None,
                     targets: int | None = None, argv: list[str] = (),
                     say: Say = print, dwell_s: float | None = None) -> tuple[dict, Path]:
    """`softarm characterize KIND`: the ``characterize`` experiment, one measurement of
    the plant: hysteresis, relaxation or drift of one joint (Figs. 4-6), the target
    workspace over ``targets`` targets (section III-C, default 300) or the approach's
    repeatability over ``targets`` targets (default 12, each start held ``dwell_s`` s,
    default 0), recorded to ``out`` (default
    run.out_dir/characterize-NAME-DATE.mcap) as Measurement events; `softarm report`
    draws its figure. Blocks on the arm's clock. Returns (the result without its lists,
    the recording)."""
    from softarm_cli.sessions.characterize import KINDS, check_dwell

    if kind not in KINDS:
        raise UsageError(f"no such characterisation {kind!r}; allowed: {', '.join(KINDS[:-1])} or "
                         f"{KINDS[-1]}")
    if not 1 <= joint <= 5:
        raise UsageError(f"--joint {joint}: allowed 1..5")
    if kind == "workspace" and targets is not None and targets < 10:
        raise UsageError(f"--targets {targets}: allowed 10 or more")
    if kind == "repeatability" and targets is not None and targets < 1:
        raise UsageError(f"--targets {targets}: allowed 1 or more")
    if dwell_s is not None and kind != "repeatability":
        raise UsageError(f"--dwell-s is repeatability's; {kind} holds no start posture")
    if dwell_s is not None:
        check_dwell(dwell_s)  # before a recording is opened
    options = {"kind": kind, "joint": joint}
    if targets is not None:
        options["targets"] = targets
    if dwell_s is not None:
        options["dwell_s"] = dwell_s
    info = {**run_info("characterize", list(argv), cfg.run.seed), "measurement": kind}
    if kind not in ("workspace", "repeatability"):
        info["joint"] = str(joint)
    run = run_experiment(cfg, "characterize", 1, out=out, info=info, options=options, say=say)
    if not run.outcome.results:
        raise UsageError("characterize was stopped before its measurement ended; nothing "
                         "recorded")
    result = run.outcome.results[0]
    return {k: v for k, v in result.items() if not isinstance(v, list)}, run.out

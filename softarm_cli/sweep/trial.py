"""One trial of a sweep, run inside a Dask worker process: its recordings and its measures.

A trial trains (``runner.run_train``), then, as the spec says, evaluates its final
network (``runner.run_evaluate``, recorded) and makes the paper's pause (``run_train``
resumed at a step after a rest). Each stage is written under ``<DIR>/.incomplete/``
with a name of its own and linked to its final name, ``<variant>-seed<seed>[-stage].mcap``,
only once it is complete: a final name always holds a complete recording, so a trial
whose recordings are all there is done (:func:`pending_stages`), and a sweep that was
stopped resumes with the stages that are not. A stage that fails leaves its partial
file in ``.incomplete/`` (nothing recorded is deleted) and the trial stops there.

The worker's process builds the simulator, which sets ``MUJOCO_GL=egl`` when it is
unset (softarm_cli.arm.sim), exactly as ``softarm train`` does; the trial reports the
value it ran with. Every call blocks until the trial is over.

Threads per trial = cores / workers: given ``cpu_share`` (cores per worker, set by the
sweep for its own LocalCluster), a trial runs on the CPUs of its worker's slot, local
worker k on CPUs k*share .. (k+1)*share - 1 (Linux thread affinity, set for the trial's
thread and so for every thread it starts, restored afterwards). The simulator lays out
its camera threads by the CPUs it is given: with one, both cameras render on the
trial's own thread (softarm_cli.arm.sim.arm). The results do not depend on it.
"""

from __future__ import annotations

import os
import resource
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from softarm_cli import output
from softarm_cli.config import config_from_toml
from softarm_cli.errors import RecordingError, SoftarmError
from softarm_cli.record import topics
from softarm_cli.sweep.spec import Trial

INCOMPLETE = ".incomplete"


@dataclass
class TrialResult:
    """What a trial did: ``status`` "done", "skipped" (already complete) or "failed"
    (``cause``: one line); its recordings; its measures (sweep.aggregate.trial_measures)."""

    variant: str
    seed: int
    status: str
    cause: str = ""
    recordings: dict = field(default_factory=dict)  # stage -> path
    measures: dict = field(default_factory=dict)
    wall_s: float = 0.0
    worker: str = ""  # host:pid
    cpus: list = field(default_factory=list)  # the CPUs the trial's threads could run on
    mujoco_gl: str | None = None
    peak_rss_mb: float | None = None  # of the worker process, so far
    warnings: list = field(default_factory=list)
    started_s: float | None = None  # Unix time its worker began it (None: not run here)


def _same_values(recorded: str, wanted: str) -> bool:
    """True when two config TOMLs are the same configuration: equal once each is read as
    a recorded config is (``config_from_toml``). The dump carries every key's help as a
    comment, and a reworded help is not another config. A dump of before a key existed
    reads with the value that softarm ran with (the key's default, or the value
    ``config.machinery`` keeps for recordings of before it), so a recording made before a
    new setting whose default keeps the old behaviour is still this trial's; one made
    with another value, or holding a key this softarm does not know, is not."""
    try:
        return config_from_toml(recorded) == config_from_toml(wanted)
    except SoftarmError:
        return False


def _stage_complete(path: Path, trial: Trial, stage: str) -> bool:
    """True when ``path`` is a recording of this stage of this trial, closed, with all
    its steps. RecordingError when it is there but was made by another config (the spec
    changed: the name is taken, and a recording is never overwritten). Configs are compared
    by their values, not their comments."""
    from softarm_cli.record.reader import open_recording

    if not path.exists():
        return False
    rec = open_recording(path)
    info = rec.run_info
    s = trial.session
    # what the spec asks of the stage, as its recording's run information says it
    asked = {"evaluate": {"targets": str(s.evaluate_targets), "seed": str(s.evaluate_seed),
                          "start": s.evaluate_start, "warm_up": str(s.evaluate_warm_up)},
             "pause": {"resumed_at_step": str(s.pause_at_step),
                       "rest_s": str(float(s.pause_rest_s))}}.get(stage, {})
    if (not _same_values(rec.config_toml, trial.config_toml)
            or any(info.get(k) != v for k, v in asked.items())):
        raise RecordingError(f"{path} holds this trial's name but another config or session "
                             "(the spec changed?); move it away or sweep into another --out")
    want = {"train": s.steps, "evaluate": s.evaluate_warm_up + s.evaluate_targets,
            "pause": s.pause_steps}[stage]
    steps = rec.message_counts.get(topics.STEP, 0)
    if rec.truncated or info.get("sweep_stage") != stage or steps < want:
        raise RecordingError(f"{path} is not a complete {stage} recording of trial "
                             f"{trial.name} ({steps} of {want} steps); move it away")
    return True


def pending_stages(trial: Trial, folder: Path) -> list[str]:
    """The stages of ``trial`` without a complete recording in ``folder`` (blocks on
    reading their indexes). RecordingError when a name is taken by something else."""
    return [st for st in trial.stages()
            if not _stage_complete(trial.recording(folder, st), trial, st)]


def _partial(folder: Path, final: Path) -> Path:
    # a name of its own per attempt: Dask may run a trial again after losing its worker
    return folder / INCOMPLETE / f"{final.stem}-{uuid.uuid4().hex[:8]}.mcap"


def _publish(partial: Path, final: Path, trial: Trial, stage: str, warnings: list) -> None:
    """Give the complete ``partial`` its final name; a link fails if the name exists (so
    nothing is overwritten, also on shared storage), then the partial name goes. A final
    name that another attempt (Dask's retry, another sweep) filled meanwhile with a
    complete recording of this stage counts as done: this attempt's copy goes."""
    try:
        os.link(partial, final)
    except FileExistsError:
        try:
            done = _stage_complete(final, trial, stage)
        except SoftarmError:
            done = False
        if not done:
            raise RecordingError(f"{final} appeared while this trial ran and is not a "
                                 f"complete {stage} recording of it; this attempt's "
                                 f"recording is {partial}") from None
        warnings.append(f"{final} was completed by another attempt first; this "
                        "attempt's copy of it was removed")
    except OSError as exc:
        raise RecordingError(output.os_error_line(exc, final, "the trial's recording")) from None
    output.remove_quietly(partial)


def _run_stage(trial: Trial, stage: str, folder: Path, warnings: list) -> None:
    from softarm_cli import runner

    s = trial.session
    final = trial.recording(folder, stage)
    partial = _partial(folder, final)
    info = {"sweep_spec": trial.spec, "sweep_variant": trial.variant,
            "sweep_seed": str(trial.seed), "sweep_stage": stage}
    argv = ["softarm", "sweep", trial.spec, f"# trial {trial.name} {stage}"]
    quiet = lambda _line: None  # noqa: E731 - a worker has no terminal to talk to
    cfg = config_from_toml(trial.config_toml, f"trial {trial.name}")
    if stage == "train":
        run = runner.run_train(cfg, partial, None, s.steps, None, argv, say=quiet,
                               warn=warnings.append, info=info)
        _check_train(run, stage, s.steps)
    elif stage == "evaluate":
        reached = runner.run_evaluate(trial.recording(folder), s.evaluate_targets,
                                      s.evaluate_seed, s.evaluate_start, None, say=quiet,
                                      warm_up=s.evaluate_warm_up, warn=warnings.append,
                                      out=partial, info=info)
        if len(reached) < s.evaluate_targets:
            raise RecordingError(f"the evaluation stopped after {len(reached)} of "
                                 f"{s.evaluate_targets} targets; its recording {partial} "
                                 "is incomplete")
    else:
        # the resumed run takes the recorded config; cfg only seeds what it replaces
        run = runner.run_train(cfg, partial, trial.recording(folder),
                               s.pause_at_step + s.pause_steps, None, argv, say=quiet,
                               warn=warnings.append, at_step=s.pause_at_step,
                               rest_s=s.pause_rest_s, info=info)
        _check_train(run, stage, s.pause_at_step + s.pause_steps)
    _publish(partial, final, trial, stage, warnings)


def _check_train(run, stage: str, last_step: int) -> None:
    if run.removed or run.outcome.interrupted or run.outcome.next_step < last_step:
        raise RecordingError(f"the {stage} run stopped at step {run.outcome.next_step} of "
                             f"{last_step}; its recording {run.out} is incomplete")


def _slot_cpus(cpu_share: int | None) -> set[int] | None:
    """The CPUs of this Dask worker's slot (``cpu_share`` per worker, by the worker's
    number in its LocalCluster), or None: no share, no affinity here, or not a local
    worker with a number."""
    if not cpu_share or not hasattr(os, "sched_setaffinity"):
        return None
    try:
        from distributed import get_worker

        slot = int(get_worker().name)
    except (ImportError, ValueError, TypeError):  # not in a worker, or a named one
        return None
    cpus = sorted(os.sched_getaffinity(0))
    mine = set(cpus[slot * cpu_share:(slot + 1) * cpu_share])
    return mine or None


def run_trial(trial: Trial, folder: str, cpu_share: int | None = None) -> TrialResult:
    """Run the stages of ``trial`` that have no complete recording in ``folder``, then
    measure it from its recordings (blocks). ``cpu_share``: cores per worker (module
    doc). A SoftarmError (bad arm, full disk, ...) makes a "failed" result with its
    line; anything else raises, for Dask to retry."""
    cpus = _slot_cpus(cpu_share)
    before = os.sched_getaffinity(0) if cpus else None
    if cpus:
        os.sched_setaffinity(0, cpus)  # pid 0: this thread, and the threads it starts
    try:
        return _run_trial(trial, Path(folder))
    finally:
        if before:
            os.sched_setaffinity(0, before)


def _run_trial(trial: Trial, folder: Path) -> TrialResult:
    from softarm_cli.sweep.aggregate import trial_measures

    t0 = time.perf_counter()
    result = TrialResult(trial.variant, trial.seed, "done",
                         worker=f"{os.uname().nodename}:{os.getpid()}", started_s=time.time())
    if hasattr(os, "sched_getaffinity"):
        result.cpus = sorted(os.sched_getaffinity(0))
    try:
        pending = pending_stages(trial, folder)
        if not pending:
            result.status = "skipped"
        for stage in pending:
            _run_stage(trial, stage, folder, result.warnings)
        result.recordings = {st: str(trial.recording(folder, st)) for st in trial.stages()}
        result.measures = trial_measures({st: Path(p) for st, p in result.recordings.items()},
                                         trial.session)
    except SoftarmError as exc:
        result.status, result.cause = "failed", f"{type(exc).__name__}: {exc}"
    result.wall_s = time.perf_counter() - t0
    result.mujoco_gl = os.environ.get("MUJOCO_GL")
    result.peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return result

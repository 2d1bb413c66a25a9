"""Run a sweep's trials on Dask distributed and hand back their results as they finish.

Without a scheduler address a ``distributed.LocalCluster`` is started with one worker
process per core (or ``workers``), one thread each: MuJoCo's simulator and its GL
context belong to one thread, and processes keep the trials' memory apart. With an
address (``tcp://host:8786``) the trials go to that cluster's workers, which need
softarm installed and the sweep folder at the same path (shared storage: every
recording is written there by a worker and read by this process).

Dask does the scheduling, and the recovery: a worker that dies mid-trial (killed, out
of memory) has its trial run again elsewhere (the scheduler's
``distributed.scheduler.allowed-failures``, 3 by default), and a trial whose task
raises an unexpected exception is run again ``spec.retries`` times (``submit(...,
retries=)``). A trial that fails for a known reason (a SoftarmError: bad arm, full
disk) is not retried: its result says why, and the others go on.

On a LocalCluster each worker's trials get cores / workers of this machine's cores
(``cpu_share``, see ``trial.py``): two workers on two cores run one trial per core, each
rendering its cameras on its own thread instead of four camera threads taking turns.

Trials whose recordings are all complete are not submitted (``trial.pending_stages``):
their results are read back here, so an interrupted sweep resumes. The others are
submitted in the spec's order, as many at a time as the cluster has threads and the
next one as one finishes, so they start in that order and a sweep stopped midway has
whole rows. Blocks until every trial is done.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import uuid
import warnings
from pathlib import Path
from typing import Callable

from softarm_cli import output
from softarm_cli.errors import Interrupted, SoftarmError, UsageError
from softarm_cli.machine import usable_cpus
from softarm_cli.sweep.spec import SweepSpec, Trial
from softarm_cli.sweep.trial import INCOMPLETE, TrialResult, pending_stages, run_trial

CONNECT_TIMEOUT = "10s"  # how long to try a --scheduler address before giving up


def _done_result(trial: Trial, folder: Path) -> TrialResult:
    """The result of a trial found complete: its measures read back (blocks)."""
    from softarm_cli.sweep.aggregate import trial_measures

    recs = {st: trial.recording(folder, st) for st in trial.stages()}
    result = TrialResult(trial.variant, trial.seed, "skipped",
                         recordings={k: str(v) for k, v in recs.items()})
    try:
        result.measures = trial_measures(recs, trial.session)
    except (SoftarmError, OSError) as exc:
        result.status, result.cause = "failed", f"{type(exc).__name__}: {exc}"
    return result


def plan(spec: SweepSpec, folder: Path) -> tuple[list[Trial], list[TrialResult]]:
    """(trials still to run, results of those that need not or cannot run): a complete
    trial is "skipped", one whose name is taken by another recording "failed"."""
    todo, settled = [], []
    for trial in spec.trials():
        try:
            pending = pending_stages(trial, folder)
        except (SoftarmError, OSError) as exc:  # a name taken, a file that does not read
            settled.append(TrialResult(trial.variant, trial.seed, "failed",
                                       f"{type(exc).__name__}: {exc}"))
            continue
        if pending:
            todo.append(trial)
        else:
            settled.append(_done_result(trial, folder))
    return todo, settled


def _unreachable(scheduler: str, why: str) -> UsageError:
    """The one line for a --scheduler address that does not answer, with ``why``."""
    return UsageError(f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({why}); "
                      "start one with `dask scheduler`")


def _refused(scheduler: str) -> None:
    """UsageError at once when nothing listens at a tcp:// scheduler address (Dask itself
    would retry a refused connection for CONNECT_TIMEOUT); other addresses, and a host
    that does not answer at all, are left to Dask. Blocks at most 2 s."""
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(scheduler)
        host, port = parts.hostname, parts.port
    except ValueError:
        return
    if parts.scheme != "tcp" or host is None or port is None:
        return
    try:
        socket.create_connection((host, port), timeout=2.0).close()
    except ConnectionRefusedError:
        raise _unreachable(scheduler, f"connection refused: nothing listens at {host}:{port}") \
            from None
    except OSError:
        return  # unresolvable or silent: Dask says what it found within CONNECT_TIMEOUT


def start_client(scheduler: str | None, workers: int | None,
                 dashboard_address: str = ":8787"):
    """A ``distributed.Client``: of the scheduler at ``scheduler``, or of a new
    LocalCluster of ``workers`` (default: one per core) single-threaded worker processes.
    UsageError with one line when the address does not answer."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        _refused(scheduler)
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else ""
            raise _unreachable(scheduler, f"{type(exc).__name__}: {first}") from None
    # The workers are spawned with SIGINT ignored (an ignored signal stays ignored across
    # exec): a terminal's Ctrl-C reaches the whole process group, and only this process
    # should answer it, by closing the cluster (run_sweep), not each worker with a traceback.
    # Their own log lines (a cancelled task, a closing nanny) would reach this terminal:
    # the workers log errors only (a trial's failure comes back as its result).
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        with warnings.catch_warnings():
            # a busy dashboard port moves the dashboard to another one; the "dask dashboard:"
            # line names it, so Dask's own warning about it stays off the terminal
            warnings.filterwarnings("ignore", message=r"Port \d+ is already in use",
                                    category=UserWarning)
            cluster = LocalCluster(n_workers=workers or usable_cpus(), threads_per_worker=1,
                                   processes=True, dashboard_address=dashboard_address)
    finally:
        if main:
            signal.signal(signal.SIGINT, old)
    return Client(cluster)


def cpu_share(client) -> int | None:
    """Cores per worker for the trials on ``client``'s cluster: this machine's cores
    divided by its workers for a LocalCluster with fewer workers than cores allow
    (None with one worker, which keeps every core, or more workers than cores, or a
    remote cluster, whose machines this process does not know)."""
    from distributed import LocalCluster

    if not isinstance(client.cluster, LocalCluster):
        return None
    workers = len(client.scheduler_info()["workers"])
    share = usable_cpus() // workers if workers else 0
    return share if 1 <= share < usable_cpus() else None


def close_client(client) -> None:
    """Close the client, and the LocalCluster it started (a remote cluster stays up)."""
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


class _Stop(BaseException):
    """Raised in the main thread by SIGINT or SIGTERM while a sweep waits on its trials."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


@contextlib.contextmanager
def _stop_on_signals():
    """SIGINT and SIGTERM raise _Stop in the main thread while the body runs (off the main
    thread, where handlers cannot be set, nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, _frame):
        raise _Stop(signum)

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _quiet_dask() -> None:
    """Silence Dask's loggers in this process: once a sweep is being stopped, its nannies
    and heartbeats report the workers going away, which is what was asked for."""
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def _complete(trial: Trial, folder: Path) -> bool:
    try:
        return not pending_stages(trial, folder)
    except (SoftarmError, OSError):
        return False


def trial_list(trials: list[Trial]) -> str:
    """The trials, one entry a variant in the order given, its seeds as runs: "mlp seeds
    1-5, mlp-relu seed 2, table seeds 1-2, 4" (so a stopped sweep names its 80 complete
    trials of 95 in 16 entries, not 80)."""
    seeds: dict[str, list[int]] = {}
    for t in trials:
        seeds.setdefault(t.variant, []).append(t.seed)
    out = []
    for variant, got in seeds.items():
        got = sorted(set(got))
        runs, start = [], got[0]
        for a, b in zip(got, got[1:] + [None]):
            if b != a + 1:
                runs.append(f"{start}-{a}" if a != start else f"{a}")
                start = b
        out.append(f"{variant} seed{'s' if len(got) > 1 else ''} {', '.join(runs)}")
    return ", ".join(out)


def _stopped_line(spec: SweepSpec, folder: Path, signum: int) -> str:
    """The line of a stopped sweep, from what its folder holds once the cluster is closed
    (a trial may have finished while it closed)."""
    trials = spec.trials()
    done = [t for t in trials if _complete(t, folder)]
    names = trial_list(done)
    how = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
    spec_path = trials[0].spec if trials else "SPEC.toml"
    rest = len(trials) - len(done)
    return (f"by {how}: {len(done)} of {len(trials)} trials complete in {folder}"
            f"{' (' + names + ')' if names else ''}; the other {rest} left no final "
            f"recording; `softarm sweep {spec_path} --out {folder}` resumes them")


def run_sweep(spec: SweepSpec, folder: Path, scheduler: str | None = None,
              workers: int | None = None, client=None,
              say: Callable[[str], None] = lambda line: None,
              on_plan: Callable[[int, list[TrialResult]], None] = lambda n, done: None,
              on_result: Callable[[TrialResult], None] = lambda r: None) -> list[TrialResult]:
    """Run the trials of ``spec`` that are not complete in ``folder`` (blocks until all
    are over) on ``client``'s cluster, or on one :func:`start_client` connects to (only
    when there is a trial to run; closed at the end), saying its dashboard's address.
    ``on_plan(to_run, settled)`` is called once before anything is submitted;
    ``on_result`` with each trial's result as it finishes (settled ones are not
    repeated). Returns every trial's result, in the spec's order.

    The sweep holds ``folder``'s lock (output.FolderLock) from its plan to its end: a
    second sweep into the same folder is refused with one line naming this one's pid.
    Nothing is created in ``folder`` before the cluster answers. SIGINT or SIGTERM
    stops it: the trials not finished are cancelled, the cluster closed quietly, and
    Interrupted says which trials are complete (a rerun resumes the rest)."""
    folder = Path(os.path.abspath(folder))
    results: dict = {}
    lock = None
    own = False
    with _stop_on_signals():
        try:
            if folder.is_dir():
                lock = _lock(folder)
            todo, settled = plan(spec, folder)
            if client is None and todo:
                client = start_client(scheduler, workers)
                own = True
                # a worker lost mid-trial is this sweep's to report (a failed trial, or the
                # stop line); Dask's own "Couldn't gather keys, rescheduling" is not
                logging.getLogger("distributed.client").setLevel(logging.ERROR)
                say(f"dask dashboard: {client.dashboard_link}")
            if todo:
                output.prepare_folder(folder / INCOMPLETE / "x.mcap", "the sweep's recordings")
                if lock is None:  # a new folder: take it, then see what is there now
                    lock = _lock(folder)
                    todo, settled = plan(spec, folder)
            results.update({(r.variant, r.seed): r for r in settled})
            on_plan(len(todo), settled)
            if not todo:  # every trial complete: no cluster was started, none is needed
                return [results[(t.variant, t.seed)] for t in spec.trials()]
            token = uuid.uuid4().hex[:8]  # Dask keys are per submission, trial names per sweep
            share = cpu_share(client)
            # one at a time per thread of the cluster (counted again as each ends: a
            # remote cluster's workers may come and go), in the spec's order
            running = InOrder(lambda t: client.submit(
                run_trial, t, str(folder), share, key=f"{t.name}-{token}",
                retries=spec.retries, pure=False), todo,
                lambda: max(1, sum(client.nthreads().values())))
            try:
                for t, fut in running:
                    try:
                        result = fut.result()
                    except Exception as exc:  # noqa: BLE001 - a lost worker, an unexpected error
                        first = str(exc).splitlines()[0] if str(exc) else ""
                        result = TrialResult(t.variant, t.seed, "failed",
                                             f"{type(exc).__name__}: {first}")
                    results[(t.variant, t.seed)] = result
                    on_result(result)
            except _Stop:
                _quiet_dask()
                running.cancel()
                raise
        except _Stop as stop:
            _quiet_dask()
            if own and client is not None:
                with contextlib.suppress(Exception):
                    close_client(client)
                own = False
            raise Interrupted(_stopped_line(spec, folder, stop.signum),
                              stop.signum) from None
        finally:
            if own:
                close_client(client)
            if lock is not None:
                lock.release()
    return [results[(t.variant, t.seed)] for t in spec.trials()]


class InOrder:
    """Futures of ``items`` submitted in their order, at most ``width()`` running at a
    time (asked again as each finishes) and the next ones as they finish. Iterating
    yields (item, future) as each finishes (blocks). Dask given every trial at once
    starts them in an order of its own, and a sweep stopped midway should leave whole
    rows (a variant's seeds), not scattered trials."""

    def __init__(self, submit: Callable, items: list, width: Callable[[], int]) -> None:
        from distributed import as_completed

        self._submit = submit
        self._queue = list(items)[::-1]  # popped from the end: the next item is last
        self._width = width
        self._futures: dict = {}
        self._running = as_completed()
        self._top_up()

    def _top_up(self) -> None:
        if self._queue:
            for _ in range(self._width() - len(self._futures)):
                if not self._queue:
                    break
                item = self._queue.pop()
                fut = self._submit(item)
                self._futures[fut] = item
                self._running.add(fut)

    def __iter__(self):
        for fut in self._running:
            item = self._futures.pop(fut)
            self._top_up()
            yield item, fut

    def cancel(self) -> None:
        """Cancel the futures submitted and not yet yielded (those not submitted never are)."""
        for fut in self._futures:
            fut.cancel()


def _lock(folder: Path) -> output.FolderLock:
    return output.FolderLock(folder, "a sweep folder",
                             "wait for that sweep to end, or sweep into another --out")

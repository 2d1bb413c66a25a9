"""Sweep scaling, a benchmark that prints numbers (never a timed test): `softarm bench sweep`.

The same trials (one variant, seeds 1..N, frames off) are swept once on a LocalCluster
of one worker and once on one of two (or the counts given), each into a fresh folder;
the wall time from submitting the first trial to the last result is compared (the
cluster's start-up is reported apart). Each worker process reports its peak RSS
(``getrusage``'s ru_maxrss, MiB) after its trials, and each trial the CPUs it ran on
(``trial_cpus``: cores / workers of them per trial, see ``sweep.trial``). Wall times depend on the machine's
load: the one-minute load average at the start of each sweep is printed beside them.
Blocks for the whole benchmark.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from softarm_cli.config import Config, dump_toml
from softarm_cli.sweep.cluster import close_client, run_sweep, start_client
from softarm_cli.sweep.spec import load_spec


def _spec_text(trials: int, steps: int) -> str:
    seeds = ", ".join(str(s) for s in range(1, trials + 1))
    return (f'base = "base.toml"\nseeds = [{seeds}]\n[session]\nsteps = {steps}\n'
            '[overrides]\n"record.frames" = "none"\n[variants.bench]\n')


def bench_sweep(cfg: Config, trials: int = 4, steps: int = 200,
                workers: tuple[int, ...] = (1, 2)) -> dict:
    """Wall time of the same sweep on LocalClusters of ``workers`` worker processes, the
    speedup of each over the first, and the peak RSS of every worker process (MiB)."""
    runs = []
    for n in workers:
        with tempfile.TemporaryDirectory(prefix="softarm-bench-sweep-") as tmp:
            (Path(tmp) / "base.toml").write_text(dump_toml(cfg))
            (Path(tmp) / "spec.toml").write_text(_spec_text(trials, steps))
            spec = load_spec(Path(tmp) / "spec.toml")
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            client = start_client(None, n, dashboard_address=":0")
            started = time.perf_counter()
            try:
                results = run_sweep(spec, Path(tmp) / "out", client=client)
            finally:
                close_client(client)
            wall = time.perf_counter() - started
        failed = [f"{r.variant} seed {r.seed}: {r.cause}" for r in results if r.status != "done"]
        rss: dict[str, float] = {}
        for r in results:
            rss[r.worker] = max(rss.get(r.worker, 0.0), r.peak_rss_mb or 0.0)
        runs.append({"workers": n, "trials": trials, "steps": steps,
                     "load_average_1min": round(load, 2),
                     "cluster_start_s": round(started - t0, 2), "sweep_s": round(wall, 2),
                     "trials_per_min": round(60 * trials / wall, 2),
                     "steps_per_s_per_trial": [round(r.measures.get("steps_per_s") or 0, 2)
                                               for r in results],
                     "peak_rss_mb_per_worker": {k: round(v, 1) for k, v in sorted(rss.items())},
                     "trial_cpus": sorted({tuple(r.cpus) for r in results}),
                     "failed": failed})
    base = runs[0]["sweep_s"]
    for r in runs:
        r["speedup"] = round(base / r["sweep_s"], 3)
    return {"runs": runs, "speedup": runs[-1]["speedup"], "target_speedup": 1.7,
            "max_peak_rss_mb": max(v for r in runs for v in r["peak_rss_mb_per_worker"].values()),
            "target_rss_mb": 500}

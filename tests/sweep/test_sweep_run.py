"""Sweeps of tiny real trials on a real two-worker Dask LocalCluster: every trial
recorded (no frames), the report's numbers are report.py's on the recordings, finished
trials are skipped, a failed trial is reported and the others go on."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softarm_cli import report
from softarm_cli.cli import app
from softarm_cli.record import topics
from softarm_cli.record.events import StepSummary
from softarm_cli.record.reader import open_recording
from softarm_cli.sweep.cluster import InOrder, cpu_share, plan, run_sweep
from softarm_cli.sweep.spec import load_spec

# one xdist worker for this module: its module fixture (client and swept) is then built
# once, not once on each worker that draws one of its tests
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("sweep-run")]
runner = CliRunner()
STEPS, EVAL = 6, 2

SPEC = f"""
seeds = [1, 2]
[session]
steps = {STEPS}
evaluate_targets = {EVAL}
[overrides]
"record.camera_frames" = false
[variants.paper]
[variants.small]
"network.neurons" = 30
"""


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=":0")
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def swept(tmp_path_factory, client):
    """The spec swept once into a folder: (spec, folder, results)."""
    tmp = tmp_path_factory.mktemp("sweep")
    (tmp / "spec.toml").write_text(SPEC)
    spec = load_spec(tmp / "spec.toml")
    folder = tmp / "out"
    return spec, folder, run_sweep(spec, folder, client=client)


def _summaries(path) -> list:
    return list(open_recording(path).events(kinds=(StepSummary,)))


def test_each_local_worker_runs_its_trials_on_its_share_of_the_cores(swept, client):
    """Threads per trial = cores / workers: on two or more cores the two workers' trials
    run on disjoint CPUs, each worker always on the same ones."""
    _spec, _folder, results = swept
    cpus = sorted(os.sched_getaffinity(0))
    share = cpu_share(client)
    if len(cpus) < 2:
        assert share is None and all(r.cpus == cpus for r in results)
        return
    assert share == len(cpus) // 2
    by_worker = {r.worker: tuple(r.cpus) for r in results}
    assert all(tuple(r.cpus) == by_worker[r.worker] for r in results)
    assert all(len(c) == share for c in by_worker.values())
    assert len(set(by_worker.values())) == 2
    assert set().union(*by_worker.values()) <= set(cpus)
    first, second = by_worker.values()
    assert not set(first) & set(second)


def test_trials_start_in_the_specs_order_as_many_as_there_are_workers(swept, client):
    """Trials go to the cluster in the spec's order, one per thread and the next as one
    ends, so a sweep stopped midway has whole rows. Given all at once, Dask started 30
    tasks of 6 variants in an order of its own (seeds 2 before 1, a later variant first)."""
    _spec, _folder, results = swept
    started = [(r.variant, r.seed) for r in sorted(results, key=lambda r: r.started_s)]
    assert set(started[:2]) == {("paper", 1), ("paper", 2)}, started
    assert started[2:] == [("small", 1), ("small", 2)], started

    # the same on 24 short tasks named as a sweep's trials are, 4 variants x 6 seeds
    def job(name):
        began = time.time()
        time.sleep(0.2)
        return name, began

    names = [f"{v}-seed{s}" for v in ("neural-map", "neural-map+", "table", "mlp")
             for s in range(1, 7)]
    running = InOrder(lambda n: client.submit(job, n, key=f"{n}-0123abcd", pure=False),
                      names, lambda: 2)
    done = [fut.result() for _, fut in running]
    order = [n for n, _ in sorted(done, key=lambda d: d[1])]
    assert sorted(order[:2]) == names[:2] and order[2:] == names[2:], order
    # a width of one runs them one after another, each begun after the last one's sleep
    running = InOrder(lambda n: client.submit(job, n, key=f"{n}-4567abcd", pure=False),
                      names[:4], lambda: 1)
    began = [fut.result()[1] for _, fut in running]
    assert all(b - a >= 0.2 for a, b in zip(began, began[1:])), began


def test_every_trial_runs_on_the_workers_and_records_without_frames(swept):
    spec, folder, results = swept
    assert [(r.variant, r.seed, r.status) for r in results] == [
        ("paper", 1, "done"), ("paper", 2, "done"), ("small", 1, "done"), ("small", 2, "done")]
    assert len({r.worker for r in results}) == 2  # both workers took trials
    assert {r.worker.split(":")[1] for r in results}.isdisjoint({str(os.getpid())})
    # the simulator chose the rendering backend in each worker process, as in softarm train
    assert {r.mujoco_gl for r in results} == {os.environ.get("MUJOCO_GL", "egl")}
    assert all(0 < r.peak_rss_mb < 2000 for r in results)
    for name in ("paper-seed1", "paper-seed2", "small-seed1", "small-seed2"):
        train = open_recording(folder / f"{name}.mcap")
        assert not train.truncated
        assert train.message_counts[topics.STEP] == STEPS
        assert all(train.message_counts.get(t, 0) == 0 for t in topics.CAMERA_TOPICS)
        assert train.message_counts[topics.LIGHTS] > STEPS  # the observations are kept
        assert train.run_info["sweep_stage"] == "train"
        evaluation = open_recording(folder / f"{name}-evaluate.mcap")
        assert evaluation.message_counts[topics.STEP] == EVAL
        assert evaluation.run_info["evaluated"] == str(folder / f"{name}.mcap")
    assert list((folder / ".incomplete").iterdir()) == []


def test_report_numbers_are_report_py_on_the_recordings(swept, tmp_path):
    _spec, folder, _ = swept
    plot = tmp_path / "fine.png"
    res = runner.invoke(app, ["sweep", "report", str(folder), "--json", "--plot", str(plot)])
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)
    assert plot.stat().st_size > 10_000
    assert set(got["variants"]) == {"paper", "small"}
    for variant in ("paper", "small"):
        per_seed = {"last_window_mean_fine_moves": [], "last_window_median_final_error_px": [],
                    "last_window_median_coarse_error_px": [], "lost_targets_fraction": [],
                    "steps_per_s": [], "eval_mean_fine_moves": [],
                    "eval_median_final_error_px": [], "eval_failures": []}
        for seed in (1, 2):
            train = _summaries(folder / f"{variant}-seed{seed}.mcap")
            table = report.step_table(train)
            last = report.windows(table)[-1]
            ev = report.evaluation_stats(_summaries(folder / f"{variant}-seed{seed}-evaluate.mcap"))
            per_seed["last_window_mean_fine_moves"].append(last["mean_fine_moves"])
            per_seed["last_window_median_final_error_px"].append(last["median_final_error_px"])
            per_seed["last_window_median_coarse_error_px"].append(last["median_coarse_error_px"])
            per_seed["lost_targets_fraction"].append(
                report.lost_lights(table)["targets_lost_fraction"]["total"])
            per_seed["steps_per_s"].append(len(train) / sum(s.wall_s for s in train))
            per_seed["eval_mean_fine_moves"].append(ev["fine_moves"]["mean"])
            per_seed["eval_median_final_error_px"].append(ev["final_error_px"]["median"])
            per_seed["eval_failures"].append(ev["failures"])
        m = got["variants"][variant]["measures"]
        assert got["variants"][variant]["seeds"] == [1, 2]
        for key, values in per_seed.items():
            assert m[key]["n"] == 2
            assert m[key]["mean"] == pytest.approx(np.mean(values), rel=1e-12, abs=1e-12), key
            assert m[key]["sd"] == pytest.approx(np.std(values, ddof=1), rel=1e-9, abs=1e-12), key
        # a 6-step run has no steps after 250: those measures are absent, not made up
        assert m["mean_fine_moves_after_250"] == {"mean": None, "sd": None, "n": 0}
    # two seeds of one variant are two different runs
    assert got["variants"]["paper"]["measures"]["last_window_median_final_error_px"]["sd"] > 0


def test_the_controller_table_and_the_coarse_errors_of_a_real_sweep(swept, tmp_path):
    """`sweep report DIR --table controllers --plot F --coarse-plot G`: the table on
    stdout alone, its cells report.py's numbers on the recordings, both figures written."""
    from matplotlib.image import imread

    _spec, folder, _ = swept
    fine, coarse = tmp_path / "fine.png", tmp_path / "coarse.png"
    res = runner.invoke(app, ["sweep", "report", str(folder), "--table", "controllers",
                              "--plot", str(fine), "--coarse-plot", str(coarse)])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert lines[0].startswith("| variant | approach | seeds | fine moves, t > 250 |")
    assert [ln.split(" | ")[:3] for ln in lines[2:]] == [["| paper", "direct", "2"],
                                                        ["| small", "direct", "2"]]
    for variant, line in zip(("paper", "small"), lines[2:]):
        ev = [report.evaluation_stats(_summaries(folder / f"{variant}-seed{s}-evaluate.mcap"))
              for s in (1, 2)]
        fm = [e["fine_moves"]["mean"] for e in ev]
        cells = [c.strip() for c in line.strip("|").split("|")]
        # a 6-step run has no t > 250; its evaluation does, and no pause was made
        assert cells[3:7] == ["-"] * 4 and cells[-2:] == ["-", "-"]
        assert cells[8] == f"{np.mean(fm):.2f} ± {np.std(fm, ddof=1):.2f}"
    assert f"wrote {coarse}" in res.stderr and f"wrote {fine}" in res.stderr
    assert coarse.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    h, w = imread(coarse).shape[:2]
    assert w > h > 200  # one panel, two rows


def test_finished_trials_are_skipped_and_a_missing_stage_is_redone(swept, client):
    spec, folder, first = swept
    stamp = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.glob("*.mcap")}
    todo, settled = plan(spec, folder)
    assert todo == [] and [r.status for r in settled] == ["skipped"] * 4
    again = run_sweep(spec, folder, client=client)
    assert [r.status for r in again] == ["skipped"] * 4
    assert [r.measures for r in again] == [r.measures for r in first]
    assert {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.glob("*.mcap")} == stamp
    # a sweep stopped between a trial's training and its evaluation resumes there
    (folder / "small-seed2-evaluate.mcap").unlink()
    seen = []
    third = run_sweep(spec, folder, client=client, on_plan=lambda n, s: seen.append(n))
    assert seen == [1]
    assert [r.status for r in third] == ["skipped", "skipped", "skipped", "done"]
    after = {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in folder.glob("*.mcap")}
    assert after["small-seed2.mcap"] == stamp["small-seed2.mcap"]  # training not redone
    assert open_recording(folder / "small-seed2-evaluate.mcap").message_counts[topics.STEP] == EVAL


def test_a_failed_trial_is_reported_and_the_sweep_goes_on(tmp_path, client, swept):
    (tmp_path / "spec.toml").write_text(SPEC.split("[variants.small]")[0] + """
[variants.broken]  # valid config, but no arm answers on this port
"arm.backend" = "serial"
"arm.port" = "/dev/softarm-no-such-port"
""")
    spec = load_spec(tmp_path / "spec.toml")
    folder = tmp_path / "out"
    folder.mkdir()
    # a name taken by a recording of another config is never overwritten: that trial fails
    _, done, _ = swept
    (folder / "paper-seed1.mcap").write_bytes((done / "small-seed1.mcap").read_bytes())
    results = run_sweep(spec, folder, client=client)
    status = {(r.variant, r.seed): r for r in results}
    assert [k for k, r in status.items() if r.status == "done"] == [("paper", 2)]
    taken = status[("paper", 1)]
    assert taken.status == "failed" and "another config" in taken.cause
    for seed in (1, 2):
        broken = status[("broken", seed)]
        assert broken.status == "failed"
        assert "/dev/softarm-no-such-port" in broken.cause and "\n" not in broken.cause
        assert not (folder / f"broken-seed{seed}.mcap").exists()


def test_cli_sweeps_on_a_scheduler_and_reports(tmp_path, client):
    (tmp_path / "spec.toml").write_text(SPEC.replace("seeds = [1, 2]", "seeds = [5]")
                                        .replace(f"evaluate_targets = {EVAL}", "") )
    out = tmp_path / "out"
    res = runner.invoke(app, ["sweep", str(tmp_path / "spec.toml"), "--out", str(out),
                              "--scheduler", client.scheduler.address])
    assert res.exit_code == 0, res.output + str(res.exception)
    # progress (each trial as it ends) on stderr; the result, the trials' table, on stdout
    assert "paper seed 5: done" in res.stderr and "small seed 5: done" in res.stderr
    assert "dask dashboard:" in res.stderr
    rows = [ln.split() for ln in res.stdout.splitlines()]
    assert ["paper", "seed", "5", "done"] in [r[:4] for r in rows], res.stdout
    assert ["small", "seed", "5", "done"] in [r[:4] for r in rows], res.stdout
    assert "fine moves: the mean number of fine moves" in res.stdout
    assert sorted(p.name for p in out.glob("*.mcap")) == ["paper-seed5.mcap", "small-seed5.mcap"]
    res = runner.invoke(app, ["sweep", "report", str(out)])
    assert res.exit_code == 0 and "last_window_mean_fine_moves" in res.stdout
    assert "last_window_mean_fine_moves" not in res.stderr


def test_the_pause_stage_resumes_the_trial_after_a_rest(tmp_path, client):
    (tmp_path / "spec.toml").write_text("""
seeds = [3]
[session]
steps = 16
pause_at_step = 8
pause_rest_s = 600.0
pause_steps = 6
[overrides]
"record.camera_frames" = false
"run.snapshot_every" = 4
"tolerance.amplitude_px" = 0.0  # the floor tolerance from step 0: fine moves to count
"fine.max_moves" = 3
[variants.paper]
""")
    folder = tmp_path / "out"
    [result] = run_sweep(load_spec(tmp_path / "spec.toml"), folder, client=client)
    assert result.status == "done", result.cause
    paused = open_recording(folder / "paper-seed3-pause.mcap")
    info = paused.run_info
    assert info["sweep_stage"] == "pause" and float(info["rest_s"]) == 600.0
    assert info["resumed_from"] == str(folder / "paper-seed3.mcap")
    ptable = report.step_table(_summaries(folder / "paper-seed3-pause.mcap"))
    table = report.step_table(_summaries(folder / "paper-seed3.mcap"))
    assert list(ptable["step"]) == list(range(8, 14))
    m = result.measures
    assert table["fine_moves"].sum() > 0
    assert m["pause_before_mean_fine_moves"] == pytest.approx(table["fine_moves"][:8].mean())
    assert m["pause_after_mean_fine_moves"] == pytest.approx(ptable["fine_moves"].mean())
    assert m["no_pause_after_mean_fine_moves"] == pytest.approx(table["fine_moves"][8:].mean())
    # the figure gets a second panel for the steps around the pause
    from matplotlib.image import imread

    from softarm_cli.sweep.aggregate import _pause_rows, draw_fine_moves, sweep_report

    result = sweep_report(folder)
    steps, rested, straight, at = _pause_rows(result["trials"])
    assert at == 8 and list(steps) == list(range(14))  # PAUSE_WINDOW (50) reaches step 0
    assert list(rested[0]) == list(table["fine_moves"][:8]) + list(ptable["fine_moves"])
    assert list(straight[0]) == list(table["fine_moves"][:14])
    h, w = imread(draw_fine_moves(result, tmp_path / "pause.png")).shape[:2]
    assert h / w > 0.8  # two panels, 9 x 8.5 in (one alone is 9 x 4.5)


def test_a_worker_killed_mid_trial_has_its_trial_run_again(tmp_path, client):
    """Dask's own recovery: the nanny restarts the killed worker process, the scheduler
    gives the trial to a worker again; the killed attempt's partial file is kept."""
    import signal
    import threading
    import time

    (tmp_path / "spec.toml").write_text(SPEC.split("[variants.small]")[0]
                                        .replace("seeds = [1, 2]", "seeds = [9]"))
    folder = tmp_path / "out"
    pids = set(client.run(os.getpid).values())
    killed = []

    def kill_when_it_starts() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            if list((folder / ".incomplete").glob("*.mcap")):
                for pid in pids:
                    os.kill(pid, signal.SIGKILL)
                killed.append(True)
            time.sleep(0.02)

    watcher = threading.Thread(target=kill_when_it_starts)
    watcher.start()
    [result] = run_sweep(load_spec(tmp_path / "spec.toml"), folder, client=client)
    watcher.join()
    assert killed
    assert result.status == "done", result.cause
    assert int(result.worker.split(":")[1]) not in pids  # a restarted worker finished it
    assert open_recording(folder / "paper-seed9.mcap").message_counts[topics.STEP] == STEPS
    assert len(list((folder / ".incomplete").glob("paper-seed9-*.mcap"))) == 1

"""Faults of a sweep, on real trials, files, processes and signals: Ctrl-C and SIGTERM
to the whole process group, two sweeps into one folder, a stage another attempt
completed first, a folder holding files that do not read, an unreachable scheduler,
`sweep report` given a file."""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from softarm_cli import output
from softarm_cli.cli import app
from softarm_cli.config import dump_toml, load_config
from softarm_cli.errors import OutputError, RecordingError
from softarm_cli.record.reader import open_recording
from softarm_cli.sweep.cluster import plan, trial_list
from softarm_cli.sweep.aggregate import sweep_report
from softarm_cli.sweep.spec import load_spec
from softarm_cli.sweep.trial import INCOMPLETE, _run_stage, _same_values, pending_stages, run_trial

REPO = Path(__file__).resolve().parents[2]

runner = CliRunner()


def _spec(tmp_path, seeds=(1, 2), steps=3):
    (tmp_path / "spec.toml").write_text(
        f"seeds = {list(seeds)}\n[session]\nsteps = {steps}\nevaluate_targets = 0\n"
        '[overrides]\n"record.camera_frames" = false\n[variants.paper]\n')
    return tmp_path / "spec.toml"


def _one_line(stderr: str, prefix: str = "error: ") -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1 and lines[0].startswith(prefix), stderr
    return lines[0]


def test_a_second_sweep_into_a_held_folder_is_refused_with_the_holders_pid(tmp_path):
    spec = _spec(tmp_path)
    folder = tmp_path / "out"
    folder.mkdir()
    with output.FolderLock(folder, "a sweep folder", "wait"):
        res = runner.invoke(app, ["sweep", str(spec), "--out", str(folder)])
        assert res.exit_code == 2, res.output
        line = _one_line(res.stderr)
        assert f"pid {os.getpid()}" in line and str(folder) in line, line
        assert sorted(p.name for p in folder.iterdir()) == [".lock"]  # nothing started
    # released: the same lock can be taken again at once
    output.FolderLock(folder, "a sweep folder", "wait").release()


def test_the_lock_goes_with_a_killed_holder(tmp_path):
    code = ("import sys, time; from softarm_cli import output; "
            "output.FolderLock(sys.argv[1], 'a sweep folder', 'wait'); "
            "print('held', flush=True); time.sleep(600)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutputError, match=f"pid {holder.pid}"):
            output.FolderLock(tmp_path, "a sweep folder", "wait")
    finally:
        holder.kill()  # SIGKILL: no cleanup of its own runs
        holder.wait()
    output.FolderLock(tmp_path, "a sweep folder", "wait").release()


def test_a_stage_completed_by_another_attempt_counts_as_done(tmp_path):
    spec = load_spec(_spec(tmp_path, seeds=(1,)))
    (trial,) = spec.trials()
    folder = tmp_path / "out"
    (folder / INCOMPLETE).mkdir(parents=True)
    first = run_trial(trial, str(folder))
    assert first.status == "done", first.cause
    final = trial.recording(folder, "train")
    before = final.stat().st_mtime_ns
    # a second attempt of the same stage, as Dask's retry or another sweep would make
    warnings: list = []
    _run_stage(trial, "train", folder, warnings)
    assert any("completed by another attempt" in w for w in warnings), warnings
    assert final.stat().st_mtime_ns == before  # the first one's recording, untouched
    assert list((folder / INCOMPLETE).iterdir()) == []  # no duplicate left behind
    assert pending_stages(trial, folder) == []


def test_a_recording_whose_config_differs_only_in_comments_is_this_trials(tmp_path):
    spec = load_spec(_spec(tmp_path, seeds=(1,)))
    (trial,) = spec.trials()
    folder = tmp_path / "out"
    (folder / INCOMPLETE).mkdir(parents=True)
    assert run_trial(trial, str(folder)).status == "done"
    # the same values under reworded help (a later softarm's dump): still complete
    lines = trial.config_toml.splitlines()
    reworded = "\n".join(ln.split("#")[0].rstrip() + "  # reworded" if " # " in ln else ln
                         for ln in lines) + "\n"
    assert reworded != trial.config_toml
    assert pending_stages(dataclasses.replace(trial, config_toml=reworded), folder) == []
    # one value changed is another config: the name is taken, never overwritten
    changed = trial.config_toml.replace("seed = 1", "seed = 7", 1)
    assert changed != trial.config_toml
    with pytest.raises(RecordingError, match="another config"):
        pending_stages(dataclasses.replace(trial, config_toml=changed), folder)


def test_a_recording_of_before_a_new_setting_is_this_trials_when_it_ran_the_same():
    """A dump made before a key existed lacks its line. It is the same configuration when
    softarm reads it with the value it ran with: the key's default (table's gain), or what
    config.machinery keeps for recordings of before (table's secant: 0 then, 1 now)."""
    now = dump_toml(load_config(None, ["controller.kind=table"]))

    def without(key):
        lines = [ln for ln in now.splitlines() if not ln.startswith(f"{key} = ")]
        assert len(lines) == len(now.splitlines()) - 1, key
        return "\n".join(lines) + "\n"

    assert _same_values(without("gain"), now)  # before the gain: it ran at gain 1
    assert not _same_values(without("secant"), now)  # before the secant: it ran without
    assert _same_values(now.replace("secant = 1.0", "secant = 0.0", 1), without("secant"))
    assert not _same_values(now.replace("gain = 1.0", "gain = 1.5", 1), now)
    assert not _same_values(now.replace("[controller.settings]\n",
                                        "[controller.settings]\nnot_a_key = 1\n", 1), now)
    assert not _same_values("not = [toml", now)


def test_files_that_do_not_read_are_named_and_skipped(tmp_path):
    spec = load_spec(_spec(tmp_path, seeds=(1, 2)))
    good, bad = spec.trials()
    folder = tmp_path / "out"
    (folder / INCOMPLETE).mkdir(parents=True)
    assert run_trial(good, str(folder)).status == "done"
    # the flipped footer bit: still a complete recording, read linearly
    final = good.recording(folder, "train")
    d = bytearray(final.read_bytes())
    d[len(d) - 8 - 29 + 15] ^= 4
    final.write_bytes(d)
    # the other trial's name holds bytes that are no recording; a stray .mcap beside
    bad.recording(folder, "train").write_bytes(b"\x89MCAP0\r\n" + os.urandom(4000))
    (folder / "stray.mcap").write_bytes(b"not an mcap at all")

    result = sweep_report(folder)
    assert [(t["variant"], t["seed"]) for t in result["trials"]] == [("paper", 1)]
    skipped = " | ".join(result["warnings"])
    assert "stray.mcap" in skipped and bad.recording(folder, "train").name in skipped
    res = runner.invoke(app, ["sweep", "report", str(folder), "--json"])
    assert res.exit_code == 0 and "Traceback" not in res.stderr, res.output

    todo, settled = plan(spec, folder)  # what a rerun of the sweep would do
    assert todo == []
    by_seed = {r.seed: r for r in settled}
    assert by_seed[1].status == "skipped"  # complete: counted, not run again
    assert by_seed[2].status == "failed" and "paper-seed2.mcap" in by_seed[2].cause
    assert "\n" not in by_seed[2].cause


def test_sweep_report_of_a_file_says_it_is_a_file(tmp_path, train_run):
    rec = train_run(tmp_path / "one.mcap", 1, "record.camera_frames=false")
    res = runner.invoke(app, ["sweep", "report", str(rec)])
    assert res.exit_code == 2
    line = _one_line(res.stderr)
    assert "is a file, not a sweep folder" in line and f"softarm report {rec}" in line, line


def test_a_sweep_with_every_trial_complete_starts_no_cluster_and_says_so(tmp_path):
    """Run again over a finished folder (to see that it is complete, or after a spec's new
    rows are done): every trial skipped, exit 0, no Dask cluster started (Dask's
    as_completed without a client would raise), the recordings untouched."""
    spec = load_spec(_spec(tmp_path, seeds=(1, 2)))
    folder = tmp_path / "out"
    (folder / INCOMPLETE).mkdir(parents=True)
    for trial in spec.trials():
        assert run_trial(trial, str(folder)).status == "done"
    before = {p.name: p.stat().st_mtime_ns for p in folder.glob("*.mcap")}
    res = runner.invoke(app, ["sweep", str(tmp_path / "spec.toml"), "--out", str(folder)])
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.stderr and "dask dashboard" not in res.stderr, res.stderr
    assert res.stderr.count("skipped") == 2, res.stderr
    assert "2 of 2 trials complete" in res.stdout, res.stdout
    assert {p.name: p.stat().st_mtime_ns for p in folder.glob("*.mcap")} == before


def test_an_unreachable_scheduler_leaves_no_folder(tmp_path):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    folder = tmp_path / "out"
    res = runner.invoke(app, ["sweep", str(_spec(tmp_path)), "--out", str(folder),
                              "--scheduler", f"tcp://127.0.0.1:{port}"])
    assert res.exit_code == 2, res.output
    line = _one_line(res.stderr)
    # said at once: nothing listens there (Dask alone would retry for 10 s)
    assert "cannot reach a Dask scheduler" in line and f"nothing listens at 127.0.0.1:{port}" in line
    assert not folder.exists()


@pytest.mark.slow
def test_two_sweeps_at_once_one_runs_the_other_is_refused(softarm_exe, tmp_path):
    spec = _spec(tmp_path, seeds=(1, 2), steps=3)
    folder = tmp_path / "out"
    folder.mkdir()
    procs = [subprocess.Popen([softarm_exe, "sweep", str(spec), "--out", str(folder),
                               "--workers", "1"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(timeout=600), p.communicate()[1]) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    winner = next(i for i, (code, _) in enumerate(results) if code == 0)
    line = _one_line(results[1 - winner][1])
    assert f"pid {procs[winner].pid}" in line, line
    for t in load_spec(spec).trials():
        assert pending_stages(t, folder) == []
    assert list((folder / INCOMPLETE).iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_process_group_stops_a_sweep_in_one_line(softarm_exe, tmp_path,
                                                                  signum):
    spec = _spec(tmp_path, seeds=(1, 2, 3, 4, 5, 6), steps=25)
    folder = tmp_path / "out"
    proc = subprocess.Popen([softarm_exe, "sweep", str(spec), "--out", str(folder),
                             "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    # as a terminal does: the signal to the whole group (the workers and their nannies)
    while not (folder.is_dir() and list(folder.glob("*.mcap"))) and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, signum)
    _out, err = proc.communicate(timeout=600)
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "distributed." not in err and "WARNING" not in err, err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("stopped")]
    assert not [ln for ln in err.splitlines() if ln.startswith("error")], err
    assert ("Ctrl-C" if signum == signal.SIGINT else "SIGTERM") in line, line
    assert f"softarm sweep {spec} --out {folder}` resumes" in line, line
    trials = load_spec(spec).trials()
    done = [t for t in trials if not pending_stages(t, folder)]
    assert 1 <= len(done) < len(trials)
    assert f"{len(done)} of {len(trials)} trials complete" in line, line
    assert f"complete in {folder} ({trial_list(done)});" in line, line
    for t in done:
        assert not open_recording(t.recording(folder, "train")).truncated


def test_a_stopped_sweep_names_its_complete_trials_by_variant_and_runs_of_seeds():
    trials = load_spec(REPO / "configs" / "sweep-mlp.toml").trials()
    pick = {("mlp", 1), ("mlp", 2), ("mlp", 3), ("mlp", 4), ("mlp", 5), ("mlp-relu", 2),
            ("mlp-hidden16", 1), ("mlp-hidden16", 2), ("mlp-hidden16", 4)}
    done = [t for t in trials if (t.variant, t.seed) in pick]
    assert len(done) == 9
    assert trial_list(done) == "mlp seeds 1-5, mlp-hidden16 seeds 1-2, 4, mlp-relu seed 2"
    assert trial_list(done[-1:]) == "mlp-relu seed 2" and trial_list([]) == ""

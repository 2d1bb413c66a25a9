"""A real recording, damaged on purpose: flipped bytes in a chunk, a changed length field,
a damaged final snapshot, an empty config, a cut-off copy. Every readable part is still
read; what was skipped is named in one warning; a command fails (one line, exit 2) only
when nothing usable is left."""

from __future__ import annotations

import json
import os
import shutil
import struct
import time

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from softarm_cli.cli import app
from softarm_cli.record import topics
from softarm_cli.record.events import Observation, StepSummary
from softarm_cli.record.reader import open_recording

# one xdist worker for this module, so that its module fixture (real_run) is built once,
# not once on each worker that draws one of its tests
pytestmark = pytest.mark.xdist_group("recording-damaged")

runner = CliRunner()
STEPS = 12


@pytest.fixture(scope="module")
def real_run(tmp_path_factory, train_run):
    return train_run(tmp_path_factory.mktemp("damaged") / "base.mcap", STEPS,
                     "run.snapshot_every=4")


def _summary(path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary()


def _damage(src, dst, how: str):
    """Copy ``src`` to ``dst`` and damage it: "flip" 16 bytes in the middle of a chunk in
    the middle of the file that closes a learning step, "length" that chunk's length
    field, "final" the middle of the final snapshot attachment, "all" every chunk."""
    shutil.copyfile(src, dst)
    s = _summary(src)
    data = bytearray(dst.read_bytes())
    chunks = sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)
    # an observation's frames have a chunk of their own: damage one with a step summary
    step_channel = next(c.id for c in s.channels.values() if c.topic == topics.STEP)
    closing = [c for c in chunks if step_channel in c.message_index_offsets]
    mid = closing[len(closing) // 2]
    if how == "flip":
        at = mid.chunk_start_offset + mid.chunk_length // 2
        data[at:at + 16] = bytes(b ^ 0xFF for b in data[at:at + 16])
    elif how == "length":
        at = mid.chunk_start_offset + 1
        data[at:at + 8] = struct.pack("<Q", mid.chunk_length * 1000)
    elif how == "final":
        a = next(a for a in s.attachment_indexes if a.name.endswith("final.npz"))
        at = a.offset + a.length // 2
        data[at:at + 16] = bytes(b ^ 0xFF for b in data[at:at + 16])
    elif how == "all":
        for c in chunks:
            at = c.chunk_start_offset + c.chunk_length // 2
            data[at:at + 16] = bytes(b ^ 0xFF for b in data[at:at + 16])
    dst.write_bytes(bytes(data))
    return dst


def _steps(path) -> list[int]:
    return [s.step for s in open_recording(path).events(kinds=(StepSummary,))]


def _warnings(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.startswith("warning: ")]


def _span(missing: list[int]) -> str:
    return f"step {missing[0]}" if len(missing) == 1 else f"steps {missing[0]}-{missing[-1]}"


@pytest.mark.parametrize("how,why", [("flip", ("CRC mismatch", "does not decompress")),
                                     ("length", ("bad length field",))])
def test_a_damaged_chunk_is_skipped_and_named_by_report_replay_and_bench(
        real_run, tmp_path, how, why):
    bad = _damage(real_run, tmp_path / f"{how}.mcap", how)
    kept = _steps(bad)
    missing = sorted(set(range(STEPS)) - set(kept))
    assert missing and kept, "the damage should cost some steps, not all"
    assert missing == list(range(missing[0], missing[-1] + 1))

    res = runner.invoke(app, ["report", str(bad), "--json", "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.stderr
    (warn,) = _warnings(res.stderr)  # one warning names everything skipped
    assert "skipped 1 damaged chunk" in warn and any(w in warn for w in why), warn
    assert f"{_span(missing)}" in warn and "/softarm/step" in warn, warn
    assert json.loads(res.stdout)["windows"][0]["steps"] == len(kept)

    rrd = tmp_path / f"{how}.rrd"
    res = runner.invoke(app, ["replay", str(bad), "--save", str(rrd)])
    assert res.exit_code == 0, res.output
    assert len(_warnings(res.stderr)) == 1 and "damaged chunk" in res.stderr
    from softarm_cli.viz import paths
    from softarm_cli.viz.rrd import read_rrd
    n_obs = sum(1 for _ in open_recording(bad).events(kinds=(Observation,)))
    assert n_obs > 0
    # the default recording: H.264, replayed as VideoStream samples
    frames = read_rrd(rrd).rows(f"{paths.CAMERAS[0]}/{paths.IMAGE}", "VideoStream:sample")
    assert len(frames) == n_obs

    res = runner.invoke(app, ["bench", "replay", str(bad)])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["frames"] == 2 * n_obs and out["steps"] == len(kept)
    assert any("damaged chunk" in w for w in out["warnings"])


def test_a_damaged_final_snapshot_falls_back_for_evaluate_and_resume(real_run, tmp_path):
    bad = _damage(real_run, tmp_path / "final.mcap", "final")
    periodic = [s for s, name in open_recording(real_run).snapshots() if "final" not in name]
    res = runner.invoke(app, ["evaluate", str(bad), "--targets", "1", "--json"])
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.stderr
    assert json.loads(res.stdout)["targets"] == 1
    warns = _warnings(res.stderr)
    assert any("final network snapshot is damaged" in w and f"step {periodic[-1]}" in w
               for w in warns), warns

    out = tmp_path / "resumed.mcap"
    res = runner.invoke(app, ["train", "--resume", str(bad), "--steps", str(STEPS + 1),
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert any("damaged" in w for w in _warnings(res.stderr))
    snap = open_recording(real_run).load_snapshot(periodic[-1])
    first = int(snap.arrays["session_next_step"])
    assert _steps(out) == list(range(first, STEPS + 1))


def test_nothing_usable_left_is_one_line_and_exit_2(real_run, tmp_path):
    bad = _damage(real_run, tmp_path / "all.mcap", "all")
    res = runner.invoke(app, ["report", str(bad), "--out", str(tmp_path / "rep")])
    assert res.exit_code == 2
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1 and "no completed learning step" in errors[0]
    assert "Traceback" not in res.stderr

    # every snapshot damaged: evaluate has no network left
    shutil.copyfile(real_run, tmp_path / "nosnap.mcap")
    data = bytearray((tmp_path / "nosnap.mcap").read_bytes())
    for a in _summary(real_run).attachment_indexes:
        at = a.offset + a.length // 2
        data[at:at + 16] = bytes(b ^ 0xFF for b in data[at:at + 16])
    (tmp_path / "nosnap.mcap").write_bytes(bytes(data))
    res = runner.invoke(app, ["evaluate", str(tmp_path / "nosnap.mcap"), "--targets", "1"])
    assert res.exit_code == 2
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1 and "no intact network snapshot" in errors[0], res.stderr


def test_an_empty_recorded_config_is_refused(tmp_path, write_run, make_run):
    path = write_run(tmp_path / "noconfig.mcap", make_run(steps=2, seed=5), config="")
    for args in (["evaluate", str(path), "--targets", "1"],
                 ["train", "--resume", str(path), "--out", str(tmp_path / "r.mcap")]):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "config record" in lines[0] and "empty" in lines[0], lines
    assert not (tmp_path / "r.mcap").exists()


def test_a_cut_off_copy_warns_with_the_snapshot_step_and_may_still_be_running(real_run,
                                                                              tmp_path):
    cut = tmp_path / "cut.mcap"
    data = real_run.read_bytes()
    # cut just after the second periodic snapshot: the final one and the summary are gone
    atts = sorted(_summary(real_run).attachment_indexes, key=lambda a: a.offset)
    second = atts[1]
    cut.write_bytes(data[:second.offset + second.length + 5000])
    steps = _steps(cut)
    assert 0 < len(steps) < STEPS

    res = runner.invoke(app, ["report", str(cut), "--json", "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    assert any("may still be running" in w for w in _warnings(res.stderr)), res.stderr
    old = time.time() - 3600  # an hour untouched: a killed run, not a running one
    os.utime(cut, (old, old))
    res = runner.invoke(app, ["report", str(cut), "--json", "--out", str(tmp_path / "rep2")])
    assert not any("may still be running" in w for w in _warnings(res.stderr))
    assert any("killed" in w for w in _warnings(res.stderr)), res.stderr

    res = runner.invoke(app, ["evaluate", str(cut), "--targets", "1", "--json"])
    assert res.exit_code == 0, res.output
    snap_step = open_recording(cut).load_snapshot("last").step
    assert any("no final network snapshot" in w and f"step {snap_step}" in w
               for w in _warnings(res.stderr)), res.stderr


def test_a_damaged_chunk_in_a_cut_off_file_is_skipped_and_reading_goes_on(real_run, tmp_path):
    flipped = _damage(real_run, tmp_path / "flip.mcap", "flip")
    s = _summary(real_run)
    chunks = sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)
    last = chunks[-2]  # cut in the last chunk: no summary, the linear fallback reads it
    cut = tmp_path / "flip-cut.mcap"
    cut.write_bytes(flipped.read_bytes()[:last.chunk_start_offset + last.chunk_length + 10])
    rec = open_recording(cut)
    assert rec.truncated
    steps = [e.step for e in rec.events(kinds=(StepSummary,))]
    after = [st for st in _steps(flipped) if st > max(set(range(STEPS)) - set(_steps(flipped)))]
    assert steps and any(st in steps for st in after), "reading stopped at the damage"
    assert sum("damaged chunk" in w for w in rec.warnings) == 1, rec.warnings
    assert any("cut off" in w for w in rec.warnings)

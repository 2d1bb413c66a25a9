"""`softarm bench recording` through the CLI: every row counts what it wrote and read back
(no speed is asserted; the machine is shared)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from softarm_cli.cli import app

runner = CliRunner()
N = 10  # observations: a StepSummary every 5, so 2 of them


def test_bench_recording_reads_back_what_it_wrote():
    res = runner.invoke(app, ["bench", "recording", "--observations", str(N),
                              "--frames", "video,none", "--scenes", "scene,noise"])
    assert res.exit_code == 0, res.output
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    assert [(r["scene"], r["frames"]) for r in rows] == [
        ("scene", "video"), ("scene", "none"), ("noise", "video"), ("noise", "none")]
    assert res.stderr.count("recording 10 observations") == 4  # progress, not results
    for r in rows:
        per_frame = 2 if r["frames"] == "video" else 0
        assert r["observations"] == r["read_observations"] == N
        # per observation a command, the observation, ground truth and a move; the summaries
        assert r["read_events"] == 4 * N + N // 5
        assert r["read_small_events"] == N + N // 5
        assert r["read_frames"] == per_frame * N
        # the cut copy keeps a prefix of the observations, each whole
        assert 0 < r["truncated_observations"] <= N
        assert r["truncated_frames"] == per_frame * r["truncated_observations"]
        assert r["kb_per_observation"] * N / 1e3 == pytest.approx(r["mb"], abs=1e-3)
        assert r["write_ms_per_observation"] > 0 and r["emit_observation_ms"] > 0
    by = {(r["scene"], r["frames"]): r for r in rows}
    # noise does not compress; a run without frames is the same size whatever the scene
    assert by["noise", "video"]["mb"] > 5 * by["scene", "video"]["mb"]
    assert by["scene", "video"]["mb"] > by["scene", "none"]["mb"]
    assert by["scene", "none"]["mb"] == by["noise", "none"]["mb"]


def test_bench_recording_refuses_an_unknown_frame_storage_in_one_line():
    res = runner.invoke(app, ["bench", "recording", "--observations", "1", "--frames", "gif"])
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines() == [
        "error: --frames 'gif': expected some of video, png, none joined by commas"]
    assert res.stdout == ""

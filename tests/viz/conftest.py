"""Shared fixtures of the Rerun view tests: one short real `softarm train` (the simulated
arm, the real recorder), run once per test session, its recording and its events read
back; free TCP ports.

The run is 10 learning steps of a fresh network with the tolerance of eq. (13) held at
20 px (about 60 mm at the paper-scale workspace) from the first step (its amplitude 0) and at most 8 moves per target, so that in
those few steps some targets are met by the coarse move alone, some after fine moves
and some only at the cap, with the extra move of section III-C on the way: the view
is shown the events the session really emits, in the order it emits them.
"""

from __future__ import annotations

import socket
import subprocess

import pytest

from softarm_cli.config import config_from_toml
from softarm_cli.record import events as ev
from softarm_cli.record.reader import open_recording

STEPS = 10
TRAIN_SETTINGS = ("tolerance.amplitude_px=0", "tolerance.floor_px=20", "fine.max_moves=8",
                  "run.snapshot_every=3")


@pytest.fixture(scope="session")
def recording(tmp_path_factory, softarm_exe):
    """The MCAP file of the short real run (about 5 s of training, once)."""
    folder = tmp_path_factory.mktemp("train")
    path = folder / "run.mcap"
    cmd = [softarm_exe, "train", "--steps", str(STEPS), "--out", str(path)]
    for setting in TRAIN_SETTINGS:
        cmd += ["--set", setting]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=folder)
    assert done.returncode == 0, done.stderr
    return path


@pytest.fixture(scope="session")
def cfg(recording):
    """The run's config, as recorded."""
    return config_from_toml(open_recording(recording).config_toml)


@pytest.fixture(scope="session")
def events(recording):
    """Every event of the run, frames decoded, in the order the session emitted them."""
    out = list(open_recording(recording).events())
    # what the view tests look at must be in the run, or they would pass on nothing
    summaries = [e for e in out if isinstance(e, ev.StepSummary)]
    assert [s.step for s in summaries] == list(range(STEPS))
    assert {m.kind for m in out if isinstance(m, ev.Move)} == {"coarse", "fine", "extra"}
    assert any(s.fine_moves == 0 for s in summaries), "no target met by the coarse move"
    assert any(s.capped for s in summaries), "no target stopped at the cap"
    assert any(not s.capped and s.fine_moves > 0 for s in summaries), \
        "no target met after fine moves"
    assert any(isinstance(e, ev.NetworkSnapshot) and not e.final for e in out)
    return out


@pytest.fixture
def free_port():
    def get() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]
    return get

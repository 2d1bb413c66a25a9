"""Shared fixtures of the Rerun view tests: a synthetic event stream (viz/synthetic.py),
the same run written through the real MCAP recorder, free TCP ports."""

from __future__ import annotations

import socket

import pytest

from softarm_cli.config import dump_toml, load_config
from softarm_cli.record.writer import McapRecorder
from softarm_cli.viz.synthetic import SyntheticRun

STEPS = 10


@pytest.fixture(scope="session")
def cfg():
    return load_config(None)


@pytest.fixture(scope="session")
def events(cfg):
    """The events of a 10-step synthetic run with frames, in emit order."""
    return list(SyntheticRun(cfg, seed=3).events(STEPS))


@pytest.fixture(scope="session")
def recording(tmp_path_factory, cfg, events):
    """That run as an MCAP file written by the real recorder."""
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    with McapRecorder(path, dump_toml(cfg), {"seed": 3}) as rec:
        for e in events:
            rec.emit(e)
    return path


@pytest.fixture
def free_port():
    def get() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]
    return get

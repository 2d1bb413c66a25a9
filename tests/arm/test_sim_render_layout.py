"""The simulated cameras' thread layout follows the CPUs the arm is built on: on one
CPU both cameras render on the caller's thread, on two or more each on its own; the
frames are the same bit for bit either way (each camera has its own seeded noise)."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from softarm_cli.arm.sim import SimArm
from softarm_cli.config import load_config

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"),
                                reason="thread CPU affinity is Linux's")


def _frames_on_cpus(cpus, out: dict) -> None:
    """In a thread of its own restricted to ``cpus``: build an arm, move it, capture
    twice (the noise streams advance), and note the layout and the threads it made."""
    os.sched_setaffinity(0, cpus)  # pid 0: this thread only
    cfg = load_config(None)
    before = {t.name for t in threading.enumerate()}
    with SimArm(cfg, seed=7) as arm:
        p = np.array(cfg.arm.home_pressure_psi, dtype=float)
        p[:3] = (38.0, 24.0, 35.0)
        arm.command(p)
        arm.settle()
        out["frames"] = [arm.capture().images for _ in range(2)]
        out["layout"] = arm.render_threads
        out["threads"] = {t.name for t in threading.enumerate()} - before


def _run(cpus) -> dict:
    out: dict = {}
    t = threading.Thread(target=_frames_on_cpus, args=(cpus, out))
    t.start()
    t.join()
    assert "frames" in out, "the arm failed in its thread"
    return out


def test_one_cpu_renders_on_the_callers_thread_and_gives_the_same_frames():
    cpus = sorted(os.sched_getaffinity(0))
    single = _run({cpus[0]})
    assert single["layout"] == 0
    assert not any(name.startswith("softarm-camera") for name in single["threads"])
    if len(cpus) < 2:
        pytest.skip("one CPU here: the threaded layout cannot be built")
    threaded = _run(set(cpus))
    assert threaded["layout"] == 2
    assert any(name.startswith("softarm-camera") for name in threaded["threads"])
    for a, b in zip(single["frames"], threaded["frames"]):
        assert len(a) == len(b) == 2
        for x, y in zip(a, b):
            assert x.dtype == np.uint8 and np.array_equal(x, y)
    assert not np.array_equal(single["frames"][0][0], single["frames"][1][0])  # noise moved

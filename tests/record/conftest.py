"""Shared helpers for the recording tests: a hand-built run of events and an exact
event comparison (frames pixel-exact, floats bit-exact, tuples stay tuples)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from softarm_cli.record import events as ev

H, W = 350, 565


def _make_run(steps: int = 3, seed: int = 0, *, snapshot_every: int = 2, final: bool = True,
             frame_shape=(H, W)) -> list:
    """The events of a small training run in emit order: per step a target observation,
    a coarse move and 1-2 fine moves (each: pressure command, observation with two noise
    frames, ground truth, move), a step summary, the neural map, sometimes a periodic
    network snapshot and a note; a final snapshot at the end. t_s never decreases."""
    rng = np.random.default_rng(seed)
    out: list = []
    move = 0
    t = 0.0

    def vec(n, scale=100.0):
        return tuple(float(x) for x in rng.normal(0, scale, n))

    def observe(step, purpose, fail=False):
        nonlocal t
        t += float(rng.uniform(0.2, 1.5))
        frames = tuple(rng.integers(0, 256, frame_shape, dtype=np.uint8) for _ in range(2))
        dets = (ev.LightDetection(1, "ok", (vec(2), vec(2)), (float(rng.uniform(5, 30)),
                                                               float(rng.uniform(5, 30)))),
                ev.LightDetection(2, "missing" if fail else "merged",
                                  () if fail else (vec(2),),
                                  () if fail else (float(rng.uniform(5, 60)),)))
        u = None if fail else vec(4)
        orient = None if fail else vec(4, 1.0)
        obs = ev.Observation(step, move, t, purpose, frames, dets, u, orient,
                             settled=not fail, settle_s=float(rng.uniform(0.1, 2.0)))
        gt = ev.GroundTruthEvent(step, move, t, vec(5, 30.0), vec(5, 5.0),
                                 (vec(3), vec(3)), vec(3))
        return obs, gt

    for step in range(steps):
        obs, gt = observe(step, "target")
        out += [obs, gt, ev.Target(step, move, t, vec(3, 10.0), obs.u, obs.orientation)]
        move += 1
        n_fine = 1 + step % 2
        for i in range(1 + n_fine):
            kind = "coarse" if i == 0 else ("extra" if i == 2 else "fine")
            t += 0.001
            p = vec(5, 10.0)
            out.append(ev.PressureCommandEvent(step, move, t, p,
                                               tuple(int(x) for x in rng.integers(0, 4096, 5))))
            fail = step == 1 and i == 1  # one failed detection: None u, inf error
            obs, gt = observe(step, kind, fail=fail)
            err = math.inf if fail else float(rng.uniform(0, 20))
            out += [obs, gt, ev.Move(step, move, t, kind, i, p[:3], vec(3, 1.0), vec(4), err,
                                     float(rng.uniform(0, 30)), 2.5, err <= 2.5)]
            move += 1
        out.append(ev.StepSummary(
            step, move - 1, t, 2.5, float(rng.uniform(0, 40)), float(rng.uniform(0, 5)),
            float(rng.uniform(0, 7)), None if step == 0 else float(rng.uniform(0, 9)),
            n_fine, n_fine - 1, step == 2, math.exp(-math.sqrt(step + 1) / 30.0), 3 * step,
            math.nan if step == 1 else float(rng.uniform(0, 1)), float(rng.uniform(0, 0.1))))
        n = 6 + step
        w = rng.normal(200.0, 80.0, (n, 4))
        edges = np.array([[i, (i + 1) % n] for i in range(n)], dtype=np.int64)
        out.append(ev.NeuralMapEvent(step, move - 1, t, w, edges))
        if snapshot_every and step % snapshot_every == 0:
            out.append(ev.NetworkSnapshot(step, move - 1, t, _arrays(rng, n)))
        if step == 1:
            out.append(ev.Note(step, move - 1, t, "warning", "settle timeout: ünïcode ok"))
    if final and steps:
        out.append(ev.NetworkSnapshot(steps - 1, move - 1, t, _arrays(rng, 6 + steps - 1),
                                      final=True))
    return out


def _arrays(rng, n):
    return {"w": rng.normal(size=(n, 4)), "P": rng.normal(size=(n, 3)),
            "A": rng.normal(size=(n, 3, 4)).astype(np.float32),
            "edges": np.arange(2 * n, dtype=np.int32).reshape(n, 2),
            "rng_state": rng.integers(0, 2**63, 4, dtype=np.uint64),
            "flags": np.array([True, False])}


def _assert_same(a, b, where="event"):
    """Exact equality with types: frames/arrays by value, shape and dtype; NaN == NaN."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} != {type(b).__name__}"
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            _assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, \
            f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{where}: values differ"
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), f"{where}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            _assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), f"{where}: nan != {b}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _write_run(path, events, *, config="[plant]\njoints = 5\n", run_info=None, **kw):
    from softarm_cli.record.writer import McapRecorder
    # noise frames compared pixel for pixel: lossless PNG (test_recording_video.py has
    # the H.264 path)
    kw.setdefault("frames", "png")
    rec = McapRecorder(path, config, run_info or {"seed": 7}, **kw)
    for e in events:
        rec.emit(e)
    rec.close()
    return path


# The helpers as fixtures: test modules cannot import conftest under --import-mode=importlib.
@pytest.fixture(scope="session")
def make_run():
    return _make_run


@pytest.fixture(scope="session")
def assert_same():
    return _assert_same


@pytest.fixture(scope="session")
def write_run():
    return _write_run


@pytest.fixture(scope="module")
def run_events():
    return _make_run(steps=3, seed=1)


@pytest.fixture(scope="module")
def run_file(tmp_path_factory, run_events):
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    return _write_run(path, run_events,
                      run_info={"seed": 7, "command_line": ["softarm", "train"]})

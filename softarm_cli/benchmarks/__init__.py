"""Benchmarks behind `softarm bench`: each prints numbers and asserts nothing; none is a test.

Every module is named ``bench_<what it times>.py`` (its functions ``bench_<command>``),
so that a benchmark is never named like the module it times; its tests are
``tests/benchmarks/test_bench_<what>.py``:

- ``bench_session.py``: `softarm bench observe` and `softarm bench train` (one
  observation; learning steps of the session `softarm train` runs, by stage);
- ``bench_network.py``: the neural map's per-step calls (control/network.py);
- ``bench_replay.py``: `softarm bench replay` (viz/replay.py into an .rrd);
- ``bench_video.py``: `softarm bench overhead` and `softarm bench video` (the H.264
  recorder's cost and its settings);
- ``bench_view_memory.py``: `softarm bench view-memory` (the served Rerun viewer's RSS);
- ``bench_sweep.py``: `softarm bench sweep` (a sweep on one worker and on two).
"""

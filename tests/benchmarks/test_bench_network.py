"""`softarm_cli.benchmarks.bench_network`: per-call times of the neural map over real
learning steps."""

from __future__ import annotations

import pytest

from softarm_cli.benchmarks.bench_network import bench_network


def test_bench_network_times_every_call_of_every_step():
    out = bench_network(n_steps=20)
    calls = ("ranking", "coarse", "fine", "learn_position", "learn_jacobian", "update_topology")
    for key in calls:
        assert out[f"{key}_us"] > 0.0
    assert out["step_us"] == pytest.approx(sum(out[f"{k}_us"] for k in calls))
    assert out["n_steps"] == 20 and out["neurons"] == 200
    # it ran the learning it times: each step one position and one topology update, and
    # one Jacobian update (or a skip, for a dv below network.min_dv_px)
    c = out["counters"]
    assert c["position_updates"] == 20 and c["topology_updates"] == 20
    assert c["jacobian_updates"] + c["jacobian_skips"] == 20 and c["jacobian_updates"] > 0

"""Micro benchmark of the neural map's per-step calls (the pure controller has no clock).

It times ranking, coarse, fine, learn_position, learn_jacobian and update_topology on
the default network (200 neurons, made by ``control.neural.build_map`` as `softarm
train`'s) with synthetic inputs. ``python -m softarm_cli.benchmarks.bench_network
[n_steps]`` prints the result; the call blocks for roughly n_steps x 0.2 ms.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from softarm_cli.config import load_config
from softarm_cli.control.neural import build_map


def bench_network(n_steps: int = 2000, seed: int = 0) -> dict:
    """Mean microseconds per call over ``n_steps`` learning steps of the default network.

    Keys: ranking_us, coarse_us, fine_us, learn_position_us, learn_jacobian_us,
    update_topology_us, step_us (the sum: one coarse move, one fine move and all the
    learning of a step), plus neurons, n_steps and the network's update counters
    (``counters``: every step is one position, one topology and one Jacobian update
    or skip).
    """
    cfg = load_config(None)
    rng = np.random.default_rng(seed)
    net = build_map(cfg, rng)  # the map `softarm train` starts from
    lo, hi = np.zeros(4), np.array([565.0, 350.0, 565.0, 350.0])
    targets = rng.uniform(lo + 100, hi - 100, size=(n_steps, 4))
    offsets = rng.normal(0.0, 5.0, size=(n_steps, 2, 4))
    clock = time.perf_counter
    totals = dict.fromkeys(("ranking", "coarse", "fine", "learn_position", "learn_jacobian",
                            "update_topology"), 0.0)
    for t in range(n_steps):
        u = targets[t]
        v_i, v_j = u + offsets[t, 0], u + offsets[t, 1]
        t0 = clock()
        r = net.ranking(u)
        t1 = clock()
        p_bar = net.coarse(u, r)
        t2 = clock()
        dp = net.fine(u, v_i, r)
        t3 = clock()
        net.learn_jacobian(r, dp, v_j - v_i)
        t4 = clock()
        net.learn_position(u, v_i, p_bar, r, t)
        t5 = clock()
        net.update_topology(r)
        t6 = clock()
        for key, dt in zip(totals, (t1 - t0, t2 - t1, t3 - t2, t5 - t4, t4 - t3, t6 - t5)):
            totals[key] += dt
    out = {f"{k}_us": 1e6 * v / n_steps for k, v in totals.items()}
    out["step_us"] = sum(out.values())
    out["neurons"] = cfg.network.neurons
    out["n_steps"] = n_steps
    out["counters"] = dict(net.counters)
    return out


if __name__ == "__main__":
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    for key, value in bench_network(steps).items():
        print(f"{key:>20}: {value:.1f}" if isinstance(value, float) else f"{key:>20}: {value}")

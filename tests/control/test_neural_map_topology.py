"""Competitive Hebbian topology: edges, ages, removal; worked by hand."""

import dataclasses

import numpy as np

from softarm_cli.config import load_config
from softarm_cli.control.network import NeuralMap

NET = load_config(None).network


def line_of_four(max_age: int) -> NeuralMap:
    cfg = dataclasses.replace(NET, neurons=4, edge_max_age=max_age)
    w = [[0, 0, 0, 0], [10, 0, 0, 0], [20, 0, 0, 0], [30, 0, 0, 0]]
    return NeuralMap(cfg, w, np.zeros((4, 3)), np.zeros((4, 3, 4)))


def state(m: NeuralMap) -> dict:
    return {(int(a), int(b)): int(g) for (a, b), g in zip(m.edges(), m.edge_ages())}


def test_edges_age_with_the_winner_and_are_dropped_past_the_max_age():
    m = line_of_four(max_age=2)
    seen = []
    for x in (4, 6, 14, 16, 26, 12, 13):
        m.update_topology(m.ranking([x, 0, 0, 0]))
        seen.append(state(m))
    assert seen == [
        {(0, 1): 0},                      # x=4: 0 wins, 1 second
        {(0, 1): 0},                      # x=6: 1 wins, ages (0,1) then refreshes it
        {(0, 1): 1, (1, 2): 0},           # x=14: 1 wins, 2 second
        {(0, 1): 1, (1, 2): 0},           # x=16: 2 wins (its only edge is refreshed)
        {(0, 1): 1, (1, 2): 0, (2, 3): 0},  # x=26: 3 wins, 2 second
        {(0, 1): 2, (1, 2): 0, (2, 3): 0},  # x=12: 1 wins: (0,1) reaches the max age
        {(1, 2): 0, (2, 3): 0},           # x=13: (0,1) is older than 2 and dropped
    ]
    assert m.counters["topology_updates"] == 7


def test_fixed_grid_gets_its_neighbour_edges_only():
    # a 5 x 5 grid (spacing 10 px) in the first two image coordinates
    g = np.array([[10.0 * i, 10.0 * j, 100.0, 100.0] for i in range(5) for j in range(5)])
    cfg = dataclasses.replace(NET, neurons=25, edge_max_age=1000)
    m = NeuralMap(cfg, g, np.zeros((25, 3)), np.zeros((25, 3, 4)))
    rng = np.random.default_rng(5)
    for _ in range(4000):
        xy = rng.uniform(-5.0, 45.0, 2)
        m.update_topology(m.ranking([xy[0], xy[1], 100.0, 100.0]))
    edges = m.edges()
    lengths = np.linalg.norm(g[edges[:, 0]] - g[edges[:, 1]], axis=1)
    assert np.all(lengths <= 10.0 * np.sqrt(2) + 1e-9)  # grid and diagonal neighbours only
    have = {tuple(e) for e in edges.tolist()}
    four = {(a, b) for a in range(25) for b in range(a + 1, 25)
            if np.isclose(np.linalg.norm(g[a] - g[b]), 10.0)}
    assert four <= have  # every side of every grid cell is an edge
    assert np.all(edges[:, 0] < edges[:, 1])
    assert edges.tolist() == sorted(edges.tolist())

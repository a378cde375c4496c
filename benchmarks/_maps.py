"""Synthetic maps for the benchmarks."""

from __future__ import annotations

import math

import networkx as nx

from patrol_sim.maps import PatrolMap, map_from_dict


def random_geometric_map(nodes: int, seed: int = 0, side: float | None = None) -> PatrolMap:
    """A connected random geometric graph in a square; edge length = rounded distance.

    The radius keeps the mean degree near 8 whatever the size; the square's side scales with
    sqrt(nodes) so that edges stay a few steps long.
    """
    side = side if side is not None else 3.0 * math.sqrt(nodes)
    radius = math.sqrt(8.0 / (math.pi * nodes))
    for attempt in range(1000):  # the first connected draw from the seed
        g = nx.random_geometric_graph(nodes, radius, seed=seed * 1000 + attempt)
        if nx.is_connected(g):
            break
    else:
        raise RuntimeError("no connected random geometric graph found")
    pos = nx.get_node_attributes(g, "pos")
    data = {
        "name": f"rgg{len(g)}",
        "nodes": {i: [pos[i][0] * side, pos[i][1] * side] for i in g.nodes},
        "edges": [[u, v] for u, v in g.edges],
    }
    return map_from_dict(data, source=f"<random geometric graph n={nodes} seed={seed}>")

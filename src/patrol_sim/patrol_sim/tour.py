"""The shared closed patrol walk and the ideal equally-spaced cyclic AGI (DESIGN.md §6).

The walk is a short closed tour through every patrol node on the shortest-path metric, expanded
to action-graph moves. networkx's Christofides tour is the start; its own refinements
(simulated annealing, threshold accepting) only swap nodes and stay stuck on lattice maps (grid:
288 steps), so the tour is improved by 2-opt and Or-opt local search from that start and from a
few seeded random restarts (grid: 234, the optimum). Deterministic for a map.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
from networkx.algorithms import approximation as approx

from patrol_sim.maps import PatrolMap
from patrol_sim.metrics import DEFAULT_ENTROPY_BIN, IdlenessTracker, Metrics

_REFINE_MAX_NODES = 200  # local search is O(M^2) per sweep; larger maps keep Christofides' tour
_RESTARTS = 12


def _cycle_cost(dist, tour) -> int:
    return int(sum(dist[tour[i - 1], tour[i]] for i in range(len(tour))))


def _two_opt(dist, tour) -> bool:
    n = len(tour)
    for i in range(n - 1):
        a, b = tour[i], tour[i + 1]
        for j in range(i + 2, n if i > 0 else n - 1):
            c, e = tour[j], tour[(j + 1) % n]
            if dist[a, c] + dist[b, e] < dist[a, b] + dist[c, e]:
                tour[i + 1:j + 1] = tour[i + 1:j + 1][::-1]
                return True
    return False


def _or_opt(dist, tour) -> bool:
    """Move one segment of 1-3 nodes (either way round) to its best other place."""
    n = len(tour)
    for length in (1, 2, 3):
        if length >= n - 2:
            break
        for i in range(n):
            seg = [tour[(i + k) % n] for k in range(length)]
            before, after = tour[(i - 1) % n], tour[(i + length) % n]
            removed = dist[before, seg[0]] + dist[seg[-1], after] - dist[before, after]
            rest = [x for x in tour if x not in seg]
            best = None
            for k in range(len(rest)):
                x, y = rest[k], rest[(k + 1) % len(rest)]
                for s in (seg, seg[::-1]):
                    gain = removed - (dist[x, s[0]] + dist[s[-1], y] - dist[x, y])
                    if gain > 0 and (best is None or gain > best[0]):
                        best = (gain, k, s)
            if best is not None:
                _, k, s = best
                tour[:] = rest[:k + 1] + s + rest[k + 1:]
                return True
    return False


def _local_search(dist, tour: list[int]) -> list[int]:
    while _two_opt(dist, tour) or _or_opt(dist, tour):
        pass
    return tour


def _short_cycle(dist) -> list[int]:
    """A short Hamiltonian cycle of the metric `dist` (an n x n matrix; node order, not closed)."""
    n = len(dist)
    if n <= 3:
        return list(range(n))  # every order is the same cycle
    metric = nx.Graph()
    for a in range(n):
        for b in range(a + 1, n):
            metric.add_edge(a, b, weight=int(dist[a, b]))
    best = approx.christofides(metric, weight="weight")[:-1]
    if n > _REFINE_MAX_NODES:
        return best
    best = _local_search(dist, list(best))
    rng = np.random.default_rng(0)
    for _ in range(_RESTARTS):
        tour = _local_search(dist, [int(x) for x in rng.permutation(n)])
        if _cycle_cost(dist, tour) < _cycle_cost(dist, best):
            best = tour
    return best


def closed_walk(graph: nx.Graph, nodes) -> list[int]:
    """A short closed walk over the edges of `graph` (weighted, connected on `nodes`' component)
    through every node of `nodes`: [w0, ..., wk] with wk == w0 == min(nodes).

    The tour is found on the shortest-path metric of `graph` and expanded along its shortest
    paths, so a walk of an induced subgraph never leaves it. A single node gives [v, v]."""
    nodes = sorted(int(v) for v in nodes)
    if len(nodes) == 1:
        return [nodes[0], nodes[0]]
    lengths = {a: nx.single_source_dijkstra_path_length(graph, a, weight="weight") for a in nodes}
    dist = np.array([[lengths[a][b] for b in nodes] for a in nodes], dtype=np.int64)
    cycle = [nodes[i] for i in _short_cycle(dist)]
    # Start the walk at the lowest node so that it does not depend on the heuristic's start.
    k = cycle.index(nodes[0])
    cycle = cycle[k:] + cycle[:k] + [cycle[k]]
    walk = [cycle[0]]
    for a, b in zip(cycle, cycle[1:]):
        walk.extend(nx.dijkstra_path(graph, a, b, weight="weight")[1:])
    return walk


def patrol_walk(m: PatrolMap) -> list[int]:
    """A closed walk over action edges visiting every patrol node: [w0, …, wk] with wk == w0."""
    cached = m.__dict__.get("_patrol_walk")
    if cached is not None:
        return list(cached)
    walk = closed_walk(m.action_graph, range(m.num_patrol))
    m.__dict__["_patrol_walk"] = tuple(walk)
    return walk


def walk_length(m: PatrolMap, walk: list[int]) -> int:
    return sum(m.travel_time(a, b) for a, b in zip(walk, walk[1:]))


def ideal_revisit_interval(m: PatrolMap, robots: int) -> float:
    """R = lap / N (at least 1 step): how long N robots equally spaced on the shared walk take to
    come back to a node. The map's time scale: gat_mat's features divide idleness and travel
    times by it, the softmax baseline its temperature, and the default attack durations are R/2
    and R, so that one number means the same on every map and team."""
    return max(walk_length(m, patrol_walk(m)) / int(robots), 1.0)


def ideal_cyclic_metrics(m: PatrolMap, robots: int, steps: int,
                         bin_width: int = DEFAULT_ENTROPY_BIN) -> Metrics:
    """Metrics of `robots` robots spaced equally (in time, rounded to whole steps) on the shared
    walk, all idleness 0 at t = 0, over (0, steps]."""
    walk = patrol_walk(m)
    length = walk_length(m, walk)
    # walk time at which the walk reaches walk[i], for the points of one lap
    at = [0]
    for a, b in zip(walk, walk[1:]):
        at.append(at[-1] + m.travel_time(a, b))
    points = list(zip(walk[:-1], at[:-1]))
    visits: list[set[int]] = [set() for _ in range(m.num_patrol)]
    for j in range(robots):
        offset = round(j * length / robots)
        for v, c in points:
            # robot j is at walk time (offset + t) mod length; it is at v when that equals c
            t = (c - offset) % length
            if t == 0:
                t = length
            while t <= steps:
                visits[v].add(t)
                t += length
    tracker = IdlenessTracker(m.num_patrol, bin_width)
    for v, times in enumerate(visits):
        for t in sorted(times):
            tracker.visit(v, t)
    return tracker.metrics(steps)


def ideal_cyclic_agi(m: PatrolMap, robots: int, steps: int) -> float:
    return ideal_cyclic_metrics(m, robots, steps).agi

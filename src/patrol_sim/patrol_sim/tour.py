"""The shared closed patrol walk and the ideal equally-spaced cyclic AGI (DESIGN.md §6).

The walk is a short closed tour through every patrol node on the shortest-path metric, expanded
to action-graph moves. Up to 200 patrol nodes, networkx's Christofides tour is the start; its
own refinements (simulated annealing, threshold accepting) only swap nodes and stay stuck on
lattice maps (grid: 288 steps), so the tour is improved by 2-opt and Or-opt local search from
that start and from a few seeded random restarts (grid: 234, the optimum). Christofides' matching
grows as M^3 (85 s at 1000 nodes), so larger maps start from the double-tree tour (the preorder
of a minimum spanning tree, at most twice the optimum) improved by 2-opt alone. Both moves weigh
all their candidates with numpy and take the move a plain loop would take first, so the walk is
the same as the loops gave, at a fraction of the time. Deterministic for a map.
"""

from __future__ import annotations

import functools

import networkx as nx
import numpy as np
from networkx.algorithms import approximation as approx

from patrol_sim.maps import PatrolMap
from patrol_sim.metrics import DEFAULT_ENTROPY_BIN, IdlenessTracker, Metrics

_REFINE_MAX_NODES = 200  # larger maps: the double-tree tour and 2-opt (Christofides is O(M^3))
_RESTARTS = 12
_TWO_OPT_ROWS = 16  # rows of 2-opt gains weighed at once: the first improving move is often early


def _cycle_cost(dist, tour) -> int:
    return int(sum(dist[tour[i - 1], tour[i]] for i in range(len(tour))))


@functools.lru_cache(maxsize=8)
def _two_opt_pairs(n: int) -> np.ndarray:
    """The (i, j) pairs a 2-opt move may join, as a mask: j >= i + 2, and not the pair of the
    first and the last edge (they share a node)."""
    i, j = np.indices((n, n))
    return (j >= i + 2) & ((i > 0) | (j < n - 1))


def _two_opt(dist, tour) -> bool:
    """Apply the first improving 2-opt move, in (i, j) order: reverse tour[i+1..j] when the edges
    (t_i, t_j), (t_i+1, t_j+1) are shorter than (t_i, t_i+1), (t_j, t_j+1). The gains of a block
    of rows i are computed at once, block after block; the move taken is the one the plain double
    loop would take first."""
    n = len(tour)
    t = np.asarray(tour)
    nxt = np.roll(t, -1)
    edge = dist[t, nxt]                      # dist(t_i, t_i+1)
    pairs = _two_opt_pairs(n)
    for r0 in range(0, n, _TWO_OPT_ROWS):
        r1 = min(r0 + _TWO_OPT_ROWS, n)
        delta = dist[t[r0:r1]][:, t] + dist[nxt[r0:r1]][:, nxt] - edge[r0:r1, None] - edge[None, :]
        hits = np.flatnonzero((delta < 0) & pairs[r0:r1])
        if hits.size:
            i, j = divmod(int(hits[0]), n)
            i += r0
            tour[i + 1:j + 1] = tour[i + 1:j + 1][::-1]
            return True
    return False


def _or_opt(dist, tour) -> bool:
    """Move one segment of 1-3 nodes (either way round) to its best other place: the first
    segment (by length, then start) that gains, to the place that gains most (the first such
    place in the order of the rest of the tour, the segment's own orientation first). All
    segments of one length are weighed at once."""
    n = len(tour)
    t = np.asarray(tour)
    pos = np.arange(n)
    for length in (1, 2, 3):
        if length >= n - 2:
            break
        # row i: the segment at positions i..i+length-1 (mod n), and the rest of the tour in
        # tour order, as (x, y) = (rest[k], rest[k+1]) pairs it could go between
        inside = ((pos[None, :] - pos[:, None]) % n) < length
        rest = t[np.nonzero(~inside)[1].reshape(n, n - length)]
        x, y = rest, np.roll(rest, -1, axis=1)
        first, last = t, t[(pos + length - 1) % n]
        before, after = t[(pos - 1) % n], t[(pos + length) % n]
        removed = dist[before, first] + dist[last, after] - dist[before, after]
        base = dist[x, y]
        gains = np.stack([removed[:, None] - (dist[x, first[:, None]] + dist[last[:, None], y] - base),
                          removed[:, None] - (dist[x, last[:, None]] + dist[first[:, None], y] - base)],
                         axis=2).reshape(n, -1)
        best = gains.argmax(axis=1)
        gaining = np.flatnonzero(gains[pos, best] > 0)
        if gaining.size:
            i = int(gaining[0])
            k, reverse = divmod(int(best[i]), 2)
            seg = [tour[(i + m) % n] for m in range(length)]
            rest_i = [int(v) for v in rest[i]]
            tour[:] = rest_i[:k + 1] + (seg[::-1] if reverse else seg) + rest_i[k + 1:]
            return True
    return False


def _local_search(dist, tour: list[int]) -> list[int]:
    while _two_opt(dist, tour) or _or_opt(dist, tour):
        pass
    return tour


def _double_tree(dist) -> list[int]:
    """The preorder (children by index) from node 0 of a minimum spanning tree of the metric
    `dist` (Prim's, ties to the lowest index): a Hamiltonian cycle at most twice the optimum."""
    n = len(dist)
    parent = np.zeros(n, dtype=np.int64)
    best = dist[0].astype(np.float64)
    done = np.zeros(n, dtype=bool)
    done[0] = True
    best[0] = np.inf
    children: list[list[int]] = [[] for _ in range(n)]
    for _ in range(n - 1):
        v = int(np.argmin(best))
        children[int(parent[v])].append(v)
        done[v] = True
        best[v] = np.inf
        closer = ~done & (dist[v] < best)
        best[closer] = dist[v][closer]
        parent[closer] = v
    order, stack = [], [0]
    while stack:
        v = stack.pop()
        order.append(v)
        stack.extend(sorted(children[v], reverse=True))
    return order


def _short_cycle(dist) -> list[int]:
    """A short Hamiltonian cycle of the metric `dist` (an n x n matrix; node order, not closed)."""
    n = len(dist)
    if n <= 3:
        return list(range(n))  # every order is the same cycle
    if n > _REFINE_MAX_NODES:
        tour = _double_tree(dist)
        while _two_opt(dist, tour):
            pass
        return tour
    metric = nx.Graph()
    for a in range(n):
        for b in range(a + 1, n):
            metric.add_edge(a, b, weight=int(dist[a, b]))
    best = approx.christofides(metric, weight="weight")[:-1]
    best = _local_search(dist, list(best))
    rng = np.random.default_rng(0)
    for _ in range(_RESTARTS):
        tour = _local_search(dist, [int(x) for x in rng.permutation(n)])
        if _cycle_cost(dist, tour) < _cycle_cost(dist, best):
            best = tour
    return best


def closed_walk(graph: nx.Graph, nodes, dist: np.ndarray | None = None) -> list[int]:
    """A short closed walk over the edges of `graph` (weighted, connected on `nodes`' component)
    through every node of `nodes`: [w0, ..., wk] with wk == w0 == min(nodes).

    The tour is found on the shortest-path metric of `graph` and expanded along its shortest
    paths, so a walk of an induced subgraph never leaves it. A single node gives [v, v]. `dist`:
    that metric between the sorted `nodes`, when the caller has it (a map's `distances`)."""
    nodes = sorted(int(v) for v in nodes)
    if len(nodes) == 1:
        return [nodes[0], nodes[0]]
    if dist is None:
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
    walk = closed_walk(m.action_graph, range(m.num_patrol), m.distances)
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

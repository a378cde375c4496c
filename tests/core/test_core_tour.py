"""The tour search behind the shared patrol walk (tour.py): its numpy moves take exactly the move
the plain loops take, the double-tree start is at most twice a minimum spanning tree, and a map
above the refinement size still gets a closed walk over action edges through every node."""

from __future__ import annotations

import networkx as nx
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from patrol_sim import tour
from patrol_sim.generator import generate_map
from patrol_sim.maps import map_from_dict


# -- the moves as plain loops, from their docstrings -----------------------------------------------
def two_opt_by_loops(dist, t) -> bool:
    """The first (i, j), in order, whose two new edges are shorter than the two old ones."""
    n = len(t)
    for i in range(n - 1):
        for j in range(i + 2, n if i > 0 else n - 1):
            a, b, c, e = t[i], t[i + 1], t[j], t[(j + 1) % n]
            if dist[a][c] + dist[b][e] < dist[a][b] + dist[c][e]:
                t[i + 1:j + 1] = t[i + 1:j + 1][::-1]
                return True
    return False


def or_opt_by_loops(dist, t) -> bool:
    """The first segment (length 1-3, then start) that gains, moved to its best place: the first
    of the largest gains over the rest of the tour in order, its own orientation first."""
    n = len(t)
    for length in (1, 2, 3):
        if length >= n - 2:
            break
        for i in range(n):
            seg = [t[(i + k) % n] for k in range(length)]
            before, after = t[(i - 1) % n], t[(i + length) % n]
            removed = dist[before][seg[0]] + dist[seg[-1]][after] - dist[before][after]
            rest = [x for x in t if x not in seg]
            best = None
            for k in range(len(rest)):
                x, y = rest[k], rest[(k + 1) % len(rest)]
                for s in (seg, seg[::-1]):
                    gain = removed - (dist[x][s[0]] + dist[s[-1]][y] - dist[x][y])
                    if gain > 0 and (best is None or gain > best[0]):
                        best = (gain, k, s)
            if best is not None:
                _, k, s = best
                t[:] = rest[:k + 1] + s + rest[k + 1:]
                return True
    return False


@st.composite
def metric_and_tour(draw):
    """A small metric with many ties (integer points, Manhattan or shortest paths of a random
    graph) and a tour of it."""
    n = draw(st.integers(4, 18))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    if draw(st.booleans()):
        pts = rng.integers(0, draw(st.sampled_from([3, 10, 60])), size=(n, 2))
        dist = np.abs(pts[:, None, :] - pts[None, :, :]).sum(-1).astype(np.int64)
    else:
        g = nx.connected_watts_strogatz_graph(n, 4, 0.5, seed=seed)
        for a, b in g.edges:
            g.edges[a, b]["weight"] = int(rng.integers(1, 6))
        dist = np.array(nx.floyd_warshall_numpy(g, nodelist=range(n)), dtype=np.int64)
    return dist, [int(v) for v in rng.permutation(n)]


@settings(max_examples=300, deadline=None)
@given(metric_and_tour())
def test_each_numpy_move_is_the_move_of_the_plain_loop(case):
    dist, start = case
    plain = dist.tolist()
    for numpy_move, loop_move in ((tour._two_opt, two_opt_by_loops), (tour._or_opt, or_opt_by_loops)):
        a, b = list(start), list(start)
        assert numpy_move(dist, a) == loop_move(plain, b)
        assert a == b


@settings(max_examples=60, deadline=None)
@given(metric_and_tour())
def test_the_local_search_ends_where_the_loops_end(case):
    dist, start = case
    plain = dist.tolist()
    expected = list(start)
    while two_opt_by_loops(plain, expected) or or_opt_by_loops(plain, expected):
        pass
    assert tour._local_search(dist, list(start)) == expected


def test_two_opt_finds_a_move_past_its_first_block_of_rows():
    """This tour's first improving move starts past the first block of 16 rows (a swap of
    nodes 30 and 33 on a line): a block-by-block search must still find it, and undo it."""
    n = 40
    xs = np.arange(n)
    dist = np.abs(xs[:, None] - xs[None, :]).astype(np.int64)  # points on a line
    order = list(range(n))
    order[30], order[33] = order[33], order[30]  # 0..29, 33, 31, 32, 30, 34..39
    plain = dist.tolist()
    a, b = list(order), list(order)
    assert tour._two_opt(dist, a) and two_opt_by_loops(plain, b) and a == b
    assert a[:28] == order[:28]  # the move was past row 16
    while tour._two_opt(dist, a):
        pass
    assert tour._cycle_cost(dist, a) == 2 * (n - 1)  # the optimum: out and back along the line


@settings(max_examples=60, deadline=None)
@given(metric_and_tour())
def test_the_double_tree_tour_is_a_cycle_within_twice_a_spanning_tree(case):
    dist, _ = case
    n = len(dist)
    cycle = tour._double_tree(dist)
    complete = nx.Graph()
    complete.add_weighted_edges_from((a, b, int(dist[a, b])) for a in range(n) for b in range(a + 1, n))
    mst = nx.minimum_spanning_tree(complete).size(weight="weight")
    assert sorted(cycle) == list(range(n)) and cycle[0] == 0
    assert tour._cycle_cost(dist, cycle) <= 2 * mst


def test_a_map_above_the_refinement_size_gets_a_closed_walk_through_every_node():
    m = map_from_dict(generate_map("geometric", 150, 3))
    # two copies of the map joined by one edge: 300 patrol nodes, over the 200 of the full search
    big = nx.disjoint_union(m.action_graph, m.action_graph)
    big.add_edge(0, m.num_patrol, weight=7)
    nodes = range(big.number_of_nodes())
    assert big.number_of_nodes() > tour._REFINE_MAX_NODES
    walk = tour.closed_walk(big, nodes)
    assert walk[0] == walk[-1] == 0 and set(walk) == set(nodes)
    assert all(big.has_edge(a, b) for a, b in zip(walk, walk[1:]))
    length = sum(big.edges[a, b]["weight"] for a, b in zip(walk, walk[1:]))
    lengths = dict(nx.all_pairs_dijkstra_path_length(big))
    dist = np.array([[lengths[a][b] for b in nodes] for a in nodes], dtype=np.int64)
    assert length <= tour._cycle_cost(dist, tour._double_tree(dist))  # 2-opt never lengthens it
    assert walk == tour.closed_walk(big, nodes)  # deterministic

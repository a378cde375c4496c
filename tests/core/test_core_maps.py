"""Maps (issue 2 item 2, DESIGN.md §3): validation rules, default lengths, the action graph
through waypoints, the bundled maps, the patrolling_sim `.graph` importer and `--map PATH`."""

from __future__ import annotations

import random
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import patrol_sim.maps as maps_module
from patrol_sim.graph_import import load_graph_file
from patrol_sim.maps import MAX_LENGTH, MapError, check_team, load_map, map_from_dict

REFERENCE_GRAPHS = Path(__file__).resolve().parents[1] / "data" / "patrolling_sim_maps"
TWO_NODES = {"nodes": {0: [0, 0], 1: [3, 4]}, "edges": [[0, 1]]}


def rejected(path, *words):
    """load_map(path) must fail with one line that names the file and the problem."""
    with pytest.raises(MapError) as info:
        load_map(path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


# -- rejection rules, one test each -------------------------------------------------------------
def test_invalid_yaml(write_map):
    rejected(write_map("nodes: {0: [0, 0]\nedges: [[0, 1]\n"), "not valid YAML")


def test_not_a_mapping(write_map):
    rejected(write_map("- 1\n- 2\n"), "mapping")


@pytest.mark.parametrize("spec", [[1], [1, 2, 3], "a", [1, "b"], {"xy": [0, 0], "colour": 1},
                                  {"patrol": True}, {"xy": [0, 0], "patrol": "yes"}, [float("nan"), 0]])
def test_malformed_node(write_map, spec):
    doc = {"nodes": {0: [0, 0], 1: spec, 2: [2, 0]}, "edges": [[0, 1], [1, 2]]}
    rejected(write_map(doc), "node 1")


def test_malformed_node_id(write_map):
    rejected(write_map({"nodes": {"a": [0, 0], 1: [1, 0]}, "edges": [["a", 1]]}), "'a'")


@pytest.mark.parametrize("edge", [[0], [0, 1, 2, 3], "0-1", 5])
def test_malformed_edge(write_map, edge):
    doc = {"nodes": {0: [0, 0], 1: [1, 0], 2: [2, 0]}, "edges": [[1, 2], edge]}
    rejected(write_map(doc), "edge 1")


def test_edge_to_unknown_node(write_map):
    doc = {"nodes": {0: [0, 0], 1: [1, 0]}, "edges": [[0, 1], [1, 7]]}
    rejected(write_map(doc), "unknown node 7")


@pytest.mark.parametrize("length", [0, -3, 2.5, "4", True])
def test_length_not_positive_integer(write_map, length):
    doc = {"nodes": {0: [0, 0], 1: [1, 0]}, "edges": [[0, 1, length]]}
    rejected(write_map(doc), "length", "positive integer")


def test_self_loop(write_map):
    doc = {"nodes": {0: [0, 0], 1: [1, 0]}, "edges": [[0, 1], [1, 1, 2]]}
    rejected(write_map(doc), "self-loop")


@pytest.mark.parametrize("dup", [[0, 1, 4], [1, 0]])
def test_duplicate_edge(write_map, dup):
    doc = {"nodes": {0: [0, 0], 1: [1, 0], 2: [2, 0]}, "edges": [[0, 1], [1, 2], dup]}
    rejected(write_map(doc), "duplicate edge")


def test_disconnected_action_graph(write_map):
    doc = {"nodes": {0: [0, 0], 1: [1, 0], 2: [5, 0], 3: [6, 0]}, "edges": [[0, 1], [2, 3]]}
    rejected(write_map(doc), "disconnected")


def test_disconnected_through_waypoints(write_map):
    # Two patrol pairs joined to separate waypoint clusters: still two components.
    doc = {"nodes": {0: [0, 0], 1: [1, 0], 2: {"xy": [2, 0], "patrol": False},
                     3: [5, 0], 4: {"xy": [6, 0], "patrol": False}, 5: [7, 0]},
           "edges": [[0, 2], [2, 1], [3, 4], [4, 5]]}
    rejected(write_map(doc), "disconnected")


def test_isolated_patrol_node(write_map):
    doc = {"nodes": {0: [0, 0], 1: [1, 0], 2: [9, 9]}, "edges": [[0, 1]]}
    rejected(write_map(doc), "patrol node 2", "isolated")


def test_patrol_node_only_on_a_waypoint_stub_is_isolated(write_map):
    # 2 hangs off waypoint 3, which reaches nobody else: 2 has no action edge.
    doc = {"nodes": {0: [0, 0], 1: [1, 0], 2: [9, 9], 3: {"xy": [9, 8], "patrol": False}},
           "edges": [[0, 1], [2, 3]]}
    rejected(write_map(doc), "patrol node 2", "isolated")


def test_fewer_patrol_nodes_than_robots(write_map):
    path = write_map(TWO_NODES)
    m = load_map(path)
    check_team(m, 2)  # fits exactly
    with pytest.raises(MapError) as info:
        check_team(m, 3)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg and "fewer patrol nodes" in msg
    # a bundled map is named as it was asked for, not by its path inside the installation
    with pytest.raises(MapError, match=r"^grid: fewer patrol nodes \(25\) than robots \(26\)$"):
        check_team(load_map("grid"), 26)


def test_unknown_map_name_lists_bundled():
    with pytest.raises(MapError) as info:
        load_map("no_such_map")
    assert "no_such_map" in str(info.value) and "grid" in str(info.value)


def test_missing_map_file(tmp_path):
    rejected(tmp_path / "absent.yaml", "no such map file")


def test_not_utf8(write_map, tmp_path):
    path = tmp_path / "bin.yaml"
    path.write_bytes(b"\xff\xfe\x00nodes")
    rejected(path, "cannot read")


# -- default lengths ----------------------------------------------------------------------------
@pytest.mark.parametrize("b, expected", [([3, 4], 5), ([0.2, 0.1], 1), ([2.6, 0], 3),
                                         ([1.4, 0], 1), ([6, 8.4], 10), ([0, 0], 1)])
def test_default_length_is_rounded_euclidean_at_least_one(b, expected):
    m = map_from_dict({"nodes": {0: [0, 0], 1: b}, "edges": [[0, 1]]})
    assert m.edges == [(0, 1, expected)]
    assert m.travel_time(0, 1) == m.travel_time(1, 0) == expected


def test_default_length_of_far_apart_nodes_is_refused(write_map):
    # hypot overflows to inf: a one-line MapError, not an OverflowError from round()
    rejected(write_map({"nodes": {0: [-1e308, 0], 1: [1e308, 0]}, "edges": [[0, 1]]}), "edge 0")


def test_a_half_step_rounds_to_the_even_length():
    # Python's round, as docs/maps.md says: 2.5 -> 2 and 3.5 -> 4 (not always up)
    m = map_from_dict({"nodes": {0: [0, 0], 1: [2.5, 0], 2: [6, 0]}, "edges": [[0, 1], [1, 2]]})
    assert m.edges == [(0, 1, 2), (1, 2, 4)]


@pytest.mark.parametrize("nodes, edge, words", [
    ({0: [0, 0], 1: [1, 0]}, [0, 1, MAX_LENGTH + 1], ["length", "limit"]),
    ({0: [0, 0], 1: [1, 0]}, [0, 1, 10**23], ["length", "limit"]),
    ({0: [0, 0], 1: [1.0e20, 0]}, [0, 1], ["too far apart", "limit"]),
    ({0: [0, 0], 1: [MAX_LENGTH + 1, 0]}, [0, 1], ["too far apart"]),
    ({0: [10**400, 0], 1: [1, 0]}, [0, 1], ["node 0", "finite"]),
])
def test_lengths_past_the_limit_are_refused(write_map, nodes, edge, words):
    rejected(write_map({"nodes": nodes, "edges": [edge]}), *words)


def test_the_longest_length_is_accepted():
    m = map_from_dict({"nodes": {0: [0, 0], 1: [MAX_LENGTH, 0], 2: [0, 1]},
                       "edges": [[0, 1], [0, 2, MAX_LENGTH]]})
    assert m.travel_time(0, 1) == m.travel_time(0, 2) == MAX_LENGTH


@pytest.mark.parametrize("written", ["1e5", "1.0e5"])
def test_a_coordinate_yaml_reads_as_a_string_says_how_to_write_it(tmp_path, written):
    path = tmp_path / "e.yaml"
    path.write_text(f"nodes: {{0: [0, 0], 1: [{written}, 0]}}\nedges: [[0, 1]]\n")
    rejected(path, "node 1", "write 1.0e+5 or 100000.0")
    # and what the message says to write is read as the number
    path.write_text("nodes: {0: [0, 0], 1: [1.0e+5, 0]}\nedges: [[0, 1, 3]]\n")
    assert load_map(path).nodes[1].xy == (100000.0, 0.0)


def test_a_map_nested_too_deep_is_refused(tmp_path):
    path = tmp_path / "deep.yaml"
    path.write_text("nodes: {0: " + "[" * 3000 + "]" * 3000 + "}\nedges: []\n")
    rejected(path, "nested too deeply")


def test_explicit_length_overrides_geometry():
    m = map_from_dict({"nodes": {0: [0, 0], 1: [3, 4]}, "edges": [[0, 1, 12]]})
    assert m.travel_time(0, 1) == 12


# -- the action graph through waypoints ----------------------------------------------------------
def waypoint_map():
    """Patrol ids 20, 4, 11, 7, 30; waypoints 1, 2, 3 forming a branching network:

        20 -2- w1 -3- 4          (and a direct 20-4 corridor of 7)
                |1
               w2 -4- 11
                |2
               w3 -1- 7 -1- 30   (and a direct 11-7 corridor of 10)
    """
    wp = {"patrol": False}
    doc = {
        "name": "wp",
        "nodes": {20: [0, 0], 4: [4, 0], 11: [4, -3], 7: [4, -5], 30: [5, -5],
                  1: {"xy": [2, 0], **wp}, 2: {"xy": [2, -2], **wp}, 3: {"xy": [2, -4], **wp}},
        "edges": [[20, 1, 2], [1, 4, 3], [20, 4, 7], [1, 2, 1], [2, 11, 4], [2, 3, 2],
                  [3, 7, 1], [11, 7, 10], [7, 30, 1]],
    }
    return map_from_dict(doc)


def test_patrol_indices_follow_ascending_ids():
    m = waypoint_map()
    assert m.patrol_ids == [4, 7, 11, 20, 30]
    assert m.index_of == {4: 0, 7: 1, 11: 2, 20: 3, 30: 4}
    assert m.num_patrol == 5
    assert m.coords.tolist() == [[4, 0], [4, -5], [4, -3], [0, 0], [5, -5]]


def test_action_graph_through_branching_waypoints():
    m = waypoint_map()
    i = m.index_of
    # shortest waypoint-only corridors, worked out by hand from the docstring's drawing
    expected = {
        (20, 4): (5, (20, 1, 4)),            # via w1 (2+3) beats the direct 7
        (20, 11): (7, (20, 1, 2, 11)),       # 2+1+4
        (20, 7): (6, (20, 1, 2, 3, 7)),      # 2+1+2+1
        (4, 11): (8, (4, 1, 2, 11)),         # 3+1+4
        (4, 7): (7, (4, 1, 2, 3, 7)),        # 3+1+2+1
        (11, 7): (7, (11, 2, 3, 7)),         # 4+2+1 beats the direct 10
        (7, 30): (1, (7, 30)),
    }
    assert m.num_action_edges == len(expected) == 7
    for (a, b), (length, corridor) in expected.items():
        e = m.action_edges[(i[a], i[b])]
        assert (e.u, e.v, e.length, e.corridor) == (i[a], i[b], length, corridor)
        back = m.action_edges[(i[b], i[a])]
        assert back.length == length and back.corridor == corridor[::-1]
    # 30 is reached only through patrol node 7: 30's only neighbour is 7
    assert m.neighbours[i[30]] == [i[7]]
    assert not m.is_neighbour(i[20], i[30])
    for u in range(m.num_patrol):
        assert m.neighbours[u] == sorted(m.neighbours[u])
        assert m.travel[u] == [m.travel_time(u, v) for v in m.neighbours[u]]
    # shortest travel over action edges: 20 -> 30 = 6 + 1
    assert m.distances[i[20], i[30]] == 7
    assert m.distances[i[4], i[30]] == 8


def test_waypoint_between_two_patrol_nodes_only():
    m = map_from_dict({"nodes": {0: [0, 0], 1: {"xy": [1, 0], "patrol": False}, 2: [2, 0]},
                       "edges": [[0, 1, 2], [1, 2, 3]]})
    assert m.num_patrol == 2 and m.neighbours == [[1], [0]] and m.travel == [[5], [5]]
    assert m.action_edges[(0, 1)].corridor == (0, 1, 2)


# -- bundled maps --------------------------------------------------------------------------------
@pytest.mark.parametrize("name, nodes, patrol, action_edges, team", [
    ("strip", 24, 24, 23, 2), ("grid", 25, 25, 37, 3), ("irregular", 34, 20, 27, 4)])
def test_bundled_maps(name, nodes, patrol, action_edges, team):
    m = load_map(name)
    assert (len(m.nodes), m.num_patrol, m.num_action_edges, m.paper_robots) == (
        nodes, patrol, action_edges, team)
    assert m.name == name and m.frame_id == "map"


def test_bundled_edge_lengths():
    assert {w for _, _, w in load_map("strip").edges} == {5}
    assert {w for _, _, w in load_map("grid").edges} == {9}
    grid = load_map("grid")
    for a, b in ((1, 2), (10, 15), (12, 13)):  # the three removed lattice edges
        assert not grid.is_neighbour(grid.index_of[a], grid.index_of[b])


# -- patrolling_sim .graph import ------------------------------------------------------------------
@pytest.mark.parametrize("name, vertices, edges", [("grid", 25, 40), ("cumberland", 40, 44)])
def test_graph_samples(name, vertices, edges):
    m = load_map(REFERENCE_GRAPHS / f"{name}.graph")
    assert (m.num_patrol, m.num_action_edges, len(m.nodes)) == (vertices, edges, vertices)


def test_graph_edge_converted_by_hand():
    # grid.graph: header resolution 0.075 m/px; vertex 0 at px (19, 325) has neighbour 1 at cost
    # 76 px -> 5.7 m -> 6 steps at 1 m per step.
    m = load_graph_file(REFERENCE_GRAPHS / "grid.graph")
    assert m.nodes[0].xy == pytest.approx((19 * 0.075, 325 * 0.075))
    assert m.travel_time(m.index_of[0], m.index_of[1]) == 6
    # at 2 m per step: 2.85 -> 3
    assert load_graph_file(REFERENCE_GRAPHS / "grid.graph", metres_per_step=2.0).travel_time(0, 1) == 3


GOOD_GRAPH = """4
100 100 0.5 1.0 2.0

0
10 20
1
1 E 10

1
30 20
2
0 W 10
2 E 6

2
40 20
2
1 W 8
3 E 1

3
41 20
1
2 W 1
"""


def test_small_graph_file(tmp_path):
    path = tmp_path / "tiny.graph"
    path.write_text(GOOD_GRAPH)
    m = load_map(path)
    assert m.num_patrol == 4 and m.num_action_edges == 3 and m.name == "tiny"
    assert m.nodes[1].xy == (30 * 0.5 + 1.0, 20 * 0.5 + 2.0)
    assert m.travel_time(0, 1) == 5   # 10 px * 0.5 m/px = 5 m
    assert m.travel_time(1, 2) == 3   # the directions say 6 and 8 px: the smaller, 3 m
    assert m.travel_time(2, 3) == 1   # 0.5 m rounds below one step: at least 1


def test_a_neighbour_listed_twice_in_a_graph_file_counts_once_at_its_smaller_cost(tmp_path):
    # the field's example.graph lists some neighbours twice
    path = tmp_path / "twice.graph"
    path.write_text("2 100 100 1 0 0\n0 1 1 2 1 E 30 1 E 10\n1 2 2 1 0 W 20\n")
    m = load_map(path)
    assert m.edges == [(0, 1, 10)]


@pytest.mark.parametrize("text, words", [
    ("", ["truncated"]),
    ("3 100 100 0.5 0 0\n0 1 1 1 1 E 2\n", ["truncated"]),
    ("2 100 100 x 0 0\n", ["resolution"]),
    ("2 100 100 0.5 0 0\n0 1 1 1 1 E two\n1 2 2 1 0 W 2\n", ["cost"]),
    ("2 100 100 0.5 0 0\n0 1 1 1 1 E 2\n1 2 2 1 0 W 2\n99\n", ["unexpected data"]),
    ("2 100 100 0.5 0 0\n0 1 1 1 5 E 2\n1 2 2 1 0 W 2\n", ["unknown node 5"]),
    ("2 100 100 0.5 0 0\n0 1 1 1 1 E 2\n0 2 2 1 0 W 2\n", ["listed twice"]),
    ("2 100 100 0.5 0 0\n0 1 1 1 1 E nan\n1 2 2 1 0 W nan\n", ["cost"]),
    ("2 100 100 0.5 0 0\n0 1 1 1 1 E -4\n1 2 2 1 0 W -4\n", ["cost"]),
    ("2 100 100 0.5 0 0\n0 1 1 -1\n1 2 2 0\n", ["neighbour count"]),
    ("0 100 100 0.5 0 0\n", ["vertex count"]),
    ("3 100 100 0.5 0 0\n0 1 1 1 1 E 2\n1 2 2 1 0 W 2\n2 5 5 0\n", ["isolated"]),
    ("2 100 100 inf 0 0\n0 1 1 1 1 E 2\n1 2 2 1 0 W 2\n", ["resolution", "inf"]),
    ("2 100 100 nan 0 0\n0 1 1 1 1 E 2\n1 2 2 1 0 W 2\n", ["resolution", "nan"]),
    ("2 100 100 0.5 nan 0\n0 1 1 1 1 E 2\n1 2 2 1 0 W 2\n", ["offsets"]),
    ("2 100 100 10 0 0\n0 1 1 1 1 E 1e308\n1 2 2 1 0 W 1e308\n", ["edge 0-1", "limit"]),
    ("2 100 100 1 0 0\n0 1 1 1 1 E 1000001\n1 2 2 1 0 W 1000001\n", ["edge 0-1", "limit"]),
])
def test_malformed_graph_files(tmp_path, text, words):
    path = tmp_path / "bad.graph"
    path.write_text(text)
    rejected(path, *words)


def test_an_older_graph_file_without_offsets_is_named_as_such(tmp_path):
    # patrolling_sim's older files (its DISlabs.graph) have a four-number header: read as six,
    # the first vertex's id and x become the offsets and the error would be about a vertex
    old = "2 100 100 0.5\n0 1 1 1 1 E 2\n1 2 2 1 0 W 2\n"
    path = tmp_path / "old.graph"
    path.write_text(old)
    rejected(path, "4 numbers, not 6", "offsets")
    # with the two offset lines it reads
    path.write_text(old.replace("0.5\n", "0.5\n0\n0\n\n", 1))
    assert load_map(path).travel_time(0, 1) == 1
    # a file that is bad either way keeps the six-number reading's own error
    path.write_text("2 100 100 0.5 0 0\n0 1 1 1 1 E two\n1 2 2 1 0 W 2\n")
    rejected(path, "cost")


# -- --map PATH and bundled names from anywhere ---------------------------------------------------
def test_map_path_yaml_and_graph_on_the_cli(patrol, write_map, tmp_path):
    path = write_map({"name": "pair", "nodes": {0: [0, 0], 1: [3, 4]}, "edges": [[0, 1]]})
    r = patrol("bound", "--map", path, "--robots", "1", "--steps", "10", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    # one robot on a 2-node map: walk 0-1-0, 10 steps per lap
    assert "map pair" in r.stdout and "10 steps per lap" in r.stdout
    r = patrol("bound", "--map", REFERENCE_GRAPHS / "cumberland.graph", "--robots", "2",
               "--steps", "100", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "map cumberland" in r.stdout


def test_bundled_name_not_shadowed_by_a_folder_of_that_name(tmp_path, monkeypatch):
    (tmp_path / "grid").mkdir()  # e.g. an earlier `patrol eval --out grid`
    monkeypatch.chdir(tmp_path)
    assert load_map("grid").num_patrol == 25


def test_duplicate_node_id_is_refused_not_silently_overwritten(write_map):
    # PyYAML would keep the second entry for node 1; the map must be refused instead.
    msg = rejected(write_map("nodes:\n  0: [0, 0]\n  1: [5, 0]\n  1: [9, 0]\nedges:\n  - [0, 1]\n"),
                   "duplicate key 1")
    assert "line 4" in msg


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 30), st.integers(0, 40), st.integers(0, 2**31 - 1))
def test_distances_are_shortest_travel_times_on_both_branches(nodes, extra, seed):
    """Floyd-Warshall (small maps) and Dijkstra from every node (large maps) give every pair's
    shortest travel time over the action edges, checked pair by pair against networkx."""
    rng = random.Random(seed)
    edges = [[v, rng.randrange(v), rng.randint(1, 40)] for v in range(1, nodes)]  # a tree
    pairs = {(min(a, b), max(a, b)) for a, b, _ in edges}
    for _ in range(extra):
        a, b = rng.sample(range(nodes), 2)
        if (min(a, b), max(a, b)) not in pairs:
            pairs.add((min(a, b), max(a, b)))
            edges.append([a, b, rng.randint(1, 40)])
    spec = {"nodes": {v: [v, 0] for v in range(nodes)}, "edges": edges}
    small, large = map_from_dict(spec), map_from_dict(spec)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(maps_module, "FLOYD_WARSHALL_MAX_NODES", 0)
        by_dijkstra = large.distances
    by_floyd = small.distances
    g = nx.Graph()
    g.add_weighted_edges_from(edges)
    for a in range(nodes):
        for b in range(nodes):
            expected = nx.dijkstra_path_length(g, a, b)
            assert by_floyd[a, b] == by_dijkstra[a, b] == expected
    assert by_floyd.dtype == by_dijkstra.dtype == np.int64

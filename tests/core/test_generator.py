"""The map generator (issue 24 item 2): every family gives valid maps with exactly the asked
patrol nodes and action edges of 1..MAX_TRAVEL steps, deterministic for a seed, that survive
the YAML writer and loader; `patrol map generate` writes them and refuses bad flags."""

from __future__ import annotations

import networkx as nx
import pytest
import yaml

from patrol_sim.generator import FAMILIES, MAX_TRAVEL, GeneratorError, generate_map
from patrol_sim.maps import load_map, map_from_dict, map_to_dict, map_yaml

SIZES = (10, 23, 64, 150)
SEEDS = (0, 1, 7)


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_gives_valid_maps_of_the_asked_size(family, tmp_path):
    for nodes in SIZES:
        for seed in SEEDS:
            data = generate_map(family, nodes, seed)
            m = map_from_dict(data, source="generated")
            assert m.num_patrol == nodes, (family, nodes, seed)
            travel = [e.length for e in m.action_edges.values()]
            assert 1 <= min(travel) and max(travel) <= MAX_TRAVEL, (family, nodes, seed)
            assert all(isinstance(w, int) and w >= 1 for _, _, w in data["edges"])
            # the written file loads as every map does, into the same map
            path = tmp_path / f"{family}-{nodes}-{seed}.yaml"
            path.write_text(map_yaml(data))
            loaded = load_map(path)
            assert map_to_dict(loaded) == data
            assert loaded.neighbours == m.neighbours and loaded.travel == m.travel


@pytest.mark.parametrize("family", FAMILIES)
def test_a_seed_gives_one_map_and_other_seeds_other_maps(family):
    texts = [map_yaml(generate_map(family, 40, s)) for s in range(6)]
    assert texts[0] == map_yaml(generate_map(family, 40, 0))
    bodies = {t.split("nodes:", 1)[1] for t in texts}  # the name differs anyway: compare the rest
    assert len(bodies) == 6


def _corridors(data):
    g = nx.Graph()
    g.add_nodes_from(data["nodes"])
    g.add_edges_from((u, v, {"weight": w}) for u, v, w in data["edges"])
    return g


def _xy(data, v):
    spec = data["nodes"][v]
    return spec["xy"] if isinstance(spec, dict) else spec


def _patrol(data, v):
    return not isinstance(data["nodes"][v], dict)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_families_have_their_shapes(seed):
    # office: rooms are dead ends off door waypoints; corridors run east-west
    office = generate_map("office", 60, seed)
    g = _corridors(office)
    doors = [v for v in g if not _patrol(office, v)]
    assert doors
    for d in doors:
        rooms = [r for r in g[d] if _patrol(office, r) and _xy(office, r)[1] != _xy(office, d)[1]]
        assert 1 <= len(rooms) <= 2 and all(g.degree(r) == 1 for r in rooms)
    # grid: edges along rows or columns only
    grid = generate_map("grid", 60, seed)
    for u, v, _ in grid["edges"]:
        (x0, y0), (x1, y1) = _xy(grid, u), _xy(grid, v)
        assert x0 == x1 or y0 == y1
    # ring: one loop through every node (0-1-...-M-1-0), the other edges chords
    ring = generate_map("ring", 60, seed)
    g = _corridors(ring)
    assert all(g.has_edge(k, (k + 1) % 60) for k in range(60))
    assert g.number_of_edges() > 60
    # tree: connected without a loop
    assert nx.is_tree(_corridors(generate_map("tree", 60, seed)))
    # geometric: only points within the radius (at most 30) are joined
    geo = generate_map("geometric", 60, seed)
    assert max(w for _, _, w in geo["edges"]) <= 30
    # wing: no waypoints; 35-55 % of the nodes are rooms, dead ends off a corridor node (one
    # that is not a dead end itself); the corridors (the rest) are a tree with a few loops
    # (at most 15 % of the corridor nodes) and short: corridor steps 2-9, rooms 1-6 deep,
    # loops at most 16
    wing = generate_map("wing", 60, seed)
    g = _corridors(wing)
    assert all(_patrol(wing, v) for v in g)
    rooms = [v for v in g if g.degree(v) == 1]
    assert 0.35 * 60 - 1 <= len(rooms) <= 0.55 * 60 + 1
    assert all(g.degree(next(iter(g[r]))) >= 2 for r in rooms)
    corridor = g.subgraph(v for v in g if v not in rooms)
    assert nx.is_connected(corridor)
    loops = corridor.number_of_edges() - corridor.number_of_nodes() + 1
    assert 0 <= loops <= 0.15 * corridor.number_of_nodes() + 0.5
    assert all(1 <= g.edges[r, next(iter(g[r]))]["weight"] <= 6 for r in rooms)
    assert max(w for _, _, w in wing["edges"]) <= 16


@pytest.mark.parametrize("args", [("castle", 20, 0), ("office", 9, 0), ("grid", 151, 0),
                                  ("tree", 20, -1)])
def test_bad_requests_raise_one_line(args):
    with pytest.raises(GeneratorError) as info:
        generate_map(*args)
    assert "\n" not in str(info.value)


def test_patrol_map_generate_writes_the_map(patrol, tmp_path):
    out = tmp_path / "maps" / "office.yaml"
    proc = patrol("map", "generate", "--family", "office", "--nodes", "30", "--seed", "4",
                  "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "30 patrol nodes" in proc.stdout
    assert yaml.safe_load(out.read_text()) == generate_map("office", 30, 4)
    # and the file is a map like any other: patrol bound runs on it
    proc = patrol("bound", "--map", out, "--robots", "3")
    assert proc.returncode == 0 and "ideal cyclic AGI" in proc.stdout


@pytest.mark.parametrize("flags", [
    ["--family", "castle", "--nodes", "30"],
    ["--family", "office", "--nodes", "9"],
    ["--family", "office", "--nodes", "151"],
    ["--family", "office", "--nodes", "many"],
    ["--family", "office", "--nodes", "30", "--seed", "-1"],
    ["--nodes", "30"],
])
def test_bad_flags_exit_2_with_one_line(patrol, tmp_path, flags):
    proc = patrol("map", "generate", *flags, "--out", tmp_path / "m.yaml")
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "m.yaml").exists()


def test_out_must_be_a_yaml_file(patrol, tmp_path):
    proc = patrol("map", "generate", "--family", "tree", "--nodes", "12", "--out", tmp_path / "m.txt")
    assert proc.returncode == 2 and "--out must be a .yaml file" in proc.stderr
    assert not (tmp_path / "m.txt").exists()


@pytest.mark.parametrize("spec", ["strip", "grid", "irregular",
                                  "tests/data/patrolling_sim_maps/DIAG_labs.graph"])
def test_the_yaml_writer_round_trips_every_map(spec, tmp_path):
    """map_to_dict / map_yaml write any map (bundled, imported .graph) as a file that loads
    back to the same map."""
    from pathlib import Path

    m = load_map(Path(__file__).resolve().parents[2] / spec if spec.endswith(".graph") else spec)
    path = tmp_path / "copy.yaml"
    path.write_text(map_yaml(map_to_dict(m)))
    back = load_map(path)
    assert map_to_dict(back) == map_to_dict(m)
    assert back.neighbours == m.neighbours and back.travel == m.travel
    assert back.paper_robots == m.paper_robots and back.coords.tolist() == m.coords.tolist()

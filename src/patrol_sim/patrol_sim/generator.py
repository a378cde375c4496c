"""Generated patrol maps: families of graphs that look like buildings and sites.

`generate_map(family, nodes, seed)` returns a map document (DESIGN.md §3) with exactly `nodes`
patrol nodes, validated by `map_from_dict` like every map file, so `map_yaml` of it loads with
`load_map`. Every corridor edge carries an explicit integer length, and every action edge's
travel time lies in [1, MAX_TRAVEL] steps. The same (family, nodes, seed) gives the same
document; all randomness comes from one numpy stream seeded by them.

Families:
- `office`: straight corridors, one above the other, joined at their west ends by a stairwell
  spine (and at their east ends too when there are several). Along a corridor, door points
  alternate between waypoints with one or two rooms off them (rooms are patrol nodes) and
  corridor checkpoints (patrol nodes every 2 to 4 doors, which keep the rooms of one stretch
  from all becoming neighbours of every other room of the corridor).
- `grid`: a rectangular lattice with uneven row heights and column widths, some nodes removed
  (holes: courtyards, pillars) and some edges removed, connected.
- `ring`: a corridor loop round a rectangular block (a hospital ward, a cloister), node gaps
  uneven, with chords across the block where it is narrow enough.
- `tree`: corridors branching without loops (a warehouse, a campus path network): each node
  joins an earlier one in one of the four compass directions.
- `geometric`: a random geometric graph: points uniform in a square, joined within a radius
  (an open site); redrawn until connected.
- `wing`: a lab floor or a hospital wing, like patrolling_sim's DIAG_labs, 1r5 and cumberland:
  short corridors branching (as in `tree`, 2 to 9 steps) and closing a few loops, with rooms
  off the corridor nodes as dead ends (35 to 55 % of the patrol nodes).
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np

from patrol_sim.maps import map_from_dict

FAMILIES = ("office", "grid", "ring", "tree", "geometric", "wing")
MIN_NODES, MAX_NODES = 10, 150
MAX_TRAVEL = 40  # steps: the longest action edge of a generated map


class GeneratorError(ValueError):
    """A family, size or seed the generator does not take (one-line message)."""


def check_request(family: str, nodes: int, seed: int) -> None:
    if family not in FAMILIES:
        raise GeneratorError(f"unknown map family '{family}' (families: {', '.join(FAMILIES)})")
    if not MIN_NODES <= nodes <= MAX_NODES:
        raise GeneratorError(f"patrol nodes must be in {MIN_NODES}..{MAX_NODES}, got {nodes}")
    if seed < 0:
        raise GeneratorError(f"seed must be at least 0, got {seed}")


def generate_map(family: str, nodes: int, seed: int) -> dict:
    """A validated map document with exactly `nodes` patrol nodes."""
    check_request(family, nodes, seed)
    rng = np.random.default_rng([int(seed), int(nodes), FAMILIES.index(family), 2417])
    builder = _Builder()
    _BUILDERS[family](builder, nodes, rng)
    data = builder.document(f"{family}-{nodes}-s{seed}",
                            f"generated: patrol map generate --family {family} --nodes {nodes} "
                            f"--seed {seed}")
    m = map_from_dict(data, source=data["name"])
    if m.num_patrol != nodes:  # the builders' own contract; a bug if it fails
        raise AssertionError(f"{data['name']}: {m.num_patrol} patrol nodes, not {nodes}")
    longest = max(e.length for e in m.action_edges.values())
    if longest > MAX_TRAVEL:
        raise AssertionError(f"{data['name']}: an action edge of {longest} steps")
    return data


class _Builder:
    """Nodes with coordinates (rounded to 0.1) and corridor edges with integer lengths."""

    def __init__(self):
        self.xy: list[tuple[float, float]] = []
        self.patrol: list[bool] = []
        self.edges: list[tuple[int, int, int]] = []
        self._joined: set[tuple[int, int]] = set()

    @property
    def num_patrol(self) -> int:
        return sum(self.patrol)

    def node(self, x: float, y: float, patrol: bool = True) -> int:
        self.xy.append((round(float(x), 1), round(float(y), 1)))
        self.patrol.append(patrol)
        return len(self.xy) - 1

    def edge(self, u: int, v: int, length: float | None = None) -> None:
        """Join u and v; the length defaults to the rounded distance between them (at least 1)."""
        key = (min(u, v), max(u, v))
        if u == v or key in self._joined:
            return
        if length is None:
            (x0, y0), (x1, y1) = self.xy[u], self.xy[v]
            length = math.hypot(x1 - x0, y1 - y0)
        self._joined.add(key)
        self.edges.append((u, v, max(1, int(round(length)))))

    def document(self, name: str, description: str) -> dict:
        nodes = {i: ([x, y] if p else {"xy": [x, y], "patrol": False})
                 for i, ((x, y), p) in enumerate(zip(self.xy, self.patrol))}
        return {"name": name, "description": description, "frame_id": "map", "nodes": nodes,
                "edges": [[u, v, w] for u, v, w in self.edges]}


def _uniform_int(rng, lo: int, hi: int) -> int:
    return int(rng.integers(lo, hi + 1))


# -- office -------------------------------------------------------------------------------------
def _office(b: _Builder, nodes: int, rng) -> None:
    # rooms per corridor ~ 12..40, so bigger maps get more corridors (floors / wings)
    corridors = max(1, min(6, int(round(nodes / _uniform_int(rng, 16, 36)))))
    per_corridor = [nodes // corridors + (1 if c < nodes % corridors else 0)
                    for c in range(corridors)]
    gap = lambda: _uniform_int(rng, 3, 8)  # noqa: E731 - door spacing along a corridor
    depth = lambda: _uniform_int(rng, 2, 6)  # noqa: E731 - door point to room
    y = 0.0
    heads, tails = [], []
    for quota in per_corridor:
        every = _uniform_int(rng, 2, 4)  # a checkpoint every this many door points
        x, k, placed = 0.0, 0, 0
        prev = b.node(x, y)  # the corridor's west end: a checkpoint on the spine
        heads.append(prev)
        placed += 1
        while placed < quota:
            x += gap()
            k += 1
            if k % every == 0 or quota - placed == 1 and rng.random() < 0.5:
                cur = b.node(x, y)  # checkpoint
                placed += 1
            else:
                cur = b.node(x, y, patrol=False)  # door point
                sides = [1.0, -1.0] if quota - placed >= 2 and rng.random() < 0.7 else \
                    [float(rng.choice([1.0, -1.0]))]
                for s in sides:
                    room = b.node(x, y + s * depth())
                    b.edge(cur, room)
                    placed += 1
            b.edge(prev, cur)
            prev = cur
        tails.append(prev)
        y += _uniform_int(rng, 16, 30)  # corridor separation: rooms of neighbours never meet
    for c in range(corridors - 1):
        b.edge(heads[c], heads[c + 1])  # stairwell spine
    if corridors > 1 and rng.random() < 0.7:  # a second stairwell, between east-end checkpoints
        for c in range(corridors - 1):
            u, v = tails[c], tails[c + 1]
            (x0, y0), (x1, y1) = b.xy[u], b.xy[v]
            if b.patrol[u] and b.patrol[v] and abs(x0 - x1) + abs(y0 - y1) <= MAX_TRAVEL:
                b.edge(u, v, abs(x0 - x1) + abs(y0 - y1))


# -- grid with holes ----------------------------------------------------------------------------
def _grid(b: _Builder, nodes: int, rng) -> None:
    holes = rng.uniform(0.08, 0.25)
    cells = int(math.ceil(nodes / (1.0 - holes)))
    aspect = rng.uniform(0.6, 1.6)
    cols = max(3, int(round(math.sqrt(cells * aspect))))
    rows = max(3, int(math.ceil(cells / cols)))
    xs = np.concatenate([[0], np.cumsum(rng.integers(3, 21, cols - 1))])
    ys = np.concatenate([[0], np.cumsum(rng.integers(3, 21, rows - 1))])
    g = nx.grid_2d_graph(rows, cols)
    # remove nodes (never a cut vertex, so the lattice stays connected) until `nodes` are left
    while g.number_of_nodes() > nodes:
        cut = set(nx.articulation_points(g))
        free = sorted(v for v in g.nodes if v not in cut)
        g.remove_node(free[int(rng.integers(len(free)))])
    # and a few edges (never a bridge): walls between neighbouring rooms
    for _ in range(int(rng.integers(0, max(1, g.number_of_edges() // 10) + 1))):
        bridges = set(nx.bridges(g))
        free = sorted(e for e in g.edges if e not in bridges and (e[1], e[0]) not in bridges)
        if not free:
            break
        g.remove_edge(*free[int(rng.integers(len(free)))])
    ids = {v: b.node(xs[v[1]], ys[v[0]]) for v in sorted(g.nodes)}
    for u, v in sorted(g.edges):
        b.edge(ids[u], ids[v])


# -- ring with chords ---------------------------------------------------------------------------
def _ring(b: _Builder, nodes: int, rng) -> None:
    gaps = rng.integers(3, 13, nodes)
    perimeter = float(gaps.sum())
    width = min(perimeter / 4.0, rng.uniform(8.0, 34.0))
    length = perimeter / 2.0 - width
    at = np.concatenate([[0.0], np.cumsum(gaps[:-1])])

    def point(s: float) -> tuple[float, float]:  # arc position -> point on the block's outline
        if s < length:
            return s, 0.0
        if s < length + width:
            return length, s - length
        if s < 2 * length + width:
            return 2 * length + width - s, width
        return 0.0, perimeter - s

    ids = [b.node(*point(s)) for s in at]
    for k in range(nodes):  # the loop follows the walls: lengths are the gaps along them
        b.edge(ids[k], ids[(k + 1) % nodes], float(gaps[k]))
    xy = np.asarray(b.xy)[ids]
    pairs = [(i, j) for i in range(nodes) for j in range(i + 2, nodes)
             if (i, j) != (0, nodes - 1)
             and 2.0 <= np.hypot(*(xy[i] - xy[j])) <= MAX_TRAVEL
             and min(j - i, nodes - j + i) >= 3]  # a chord is a shortcut, not a parallel wall
    chords = max(1, int(round(nodes * rng.uniform(0.04, 0.12))))
    for k in rng.permutation(len(pairs))[:chords]:
        i, j = pairs[int(k)]
        b.edge(ids[i], ids[j])


# -- tree ---------------------------------------------------------------------------------------
_DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))


def _tree(b: _Builder, nodes: int, rng) -> None:
    _grow_corridors(b, nodes, rng, shortest=3, longest=25)


def _grow_corridors(b: _Builder, nodes: int, rng, shortest: int, longest: int):
    """A tree of `nodes` patrol nodes: each joins an earlier one in a free compass direction,
    `shortest`..`longest` steps away. Returns (node -> compass directions still open, the
    corridors as segments)."""
    ids = [b.node(0.0, 0.0)]
    free = {0: list(range(4))}  # node -> compass directions still open
    segments: list[tuple[float, float, float, float]] = []
    while len(ids) < nodes:
        open_nodes = [v for v in ids if free[v]]
        # favour recent nodes: long corridors rather than a star
        weights = np.linspace(1.0, 3.0, len(open_nodes))
        for attempt in range(30):  # a branch that would cross or touch another is redrawn
            parent = open_nodes[int(rng.choice(len(open_nodes), p=weights / weights.sum()))]
            d = free[parent][int(rng.integers(len(free[parent])))]
            step = _uniform_int(rng, shortest, longest)
            (x, y), (dx, dy) = b.xy[parent], _DIRECTIONS[d]
            seg = (x, y, x + dx * step, y + dy * step)
            if attempt == 29 or not any(_too_close(seg, other) for other in segments):
                break
        free[parent].remove(d)
        child = b.node(seg[2], seg[3])
        b.edge(parent, child, step)
        segments.append(seg)
        free[child] = [k for k in range(4) if k != (d + 2) % 4]
        ids.append(child)
    return free, segments


def _too_close(a, b, gap: float = 2.0) -> bool:
    """Whether axis-aligned segment a (starting at a node of segment b's tree) comes within
    `gap` of segment b anywhere but at a's start."""
    ax0, ay0, ax1, ay1 = a
    # a without its first `gap` steps, so that a branch may leave a node on b
    length = abs(ax1 - ax0) + abs(ay1 - ay0)
    f = min(1.0, gap / length)
    sx, sy = ax0 + (ax1 - ax0) * f, ay0 + (ay1 - ay0) * f
    bx0, by0, bx1, by1 = b
    # distance between two axis-aligned boxes (segments are degenerate boxes)
    dx = max(0.0, max(min(sx, ax1), min(bx0, bx1)) - min(max(sx, ax1), max(bx0, bx1)))
    dy = max(0.0, max(min(sy, ay1), min(by0, by1)) - min(max(sy, ay1), max(by0, by1)))
    return math.hypot(dx, dy) < gap


# -- random geometric ---------------------------------------------------------------------------
def _geometric(b: _Builder, nodes: int, rng) -> None:
    radius = rng.uniform(14.0, 30.0)
    degree = rng.uniform(3.0, 5.0)  # expected neighbours per node
    side = math.sqrt(nodes * math.pi * radius ** 2 / degree)
    for _ in range(1000):
        pts = _spread_points(rng, nodes, side, radius / 5.0)
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        g = nx.Graph()
        g.add_nodes_from(range(nodes))
        g.add_edges_from((i, j) for i in range(nodes) for j in range(i + 1, nodes)
                         if d[i, j] <= radius)
        if nx.is_connected(g):
            break
        side *= 0.98  # denser next time: small maps are seldom connected at first
    else:  # pragma: no cover - 1000 shrinking draws always connect
        raise GeneratorError("geometric: no connected draw")
    ids = [b.node(x, y) for x, y in pts]
    for i, j in sorted(g.edges):
        b.edge(ids[i], ids[j])


def _spread_points(rng, count: int, side: float, gap: float) -> np.ndarray:
    """Points uniform in a square, none within `gap` of another (dart throwing; the gap gives
    way after many misses, so a crowded square still fills)."""
    pts: list[tuple[float, float]] = []
    misses = 0
    while len(pts) < count:
        p = rng.uniform(0.0, side, 2)
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= gap for q in pts) or misses > 200:
            pts.append((float(p[0]), float(p[1])))
            misses = 0
        else:
            misses += 1
    return np.asarray(pts)


# -- wing ---------------------------------------------------------------------------------------
def _wing(b: _Builder, nodes: int, rng) -> None:
    rooms = int(round(nodes * rng.uniform(0.35, 0.55)))
    corridor = nodes - rooms
    free, segments = _grow_corridors(b, corridor, rng, shortest=2, longest=9)
    # a few loops: corridor nodes close in space but far apart along the corridors
    tree = nx.Graph((u, v) for u, v, _ in b.edges)
    hops = dict(nx.all_pairs_shortest_path_length(tree))
    xy = np.asarray(b.xy)
    pairs = [(i, j) for i in range(corridor) for j in range(i + 1, corridor)
             if hops[i][j] >= 4 and 2.0 <= np.hypot(*(xy[i] - xy[j])) <= 16.0]
    loops = int(round(corridor * rng.uniform(0.0, 0.15)))
    for k in rng.permutation(len(pairs))[:loops]:
        b.edge(*pairs[int(k)])
    # rooms: dead ends off the corridor nodes, each in an open compass direction, spread so
    # that a corridor node gets a second room only when every one has a first; a room that
    # would touch a corridor or another room is redrawn
    count = dict.fromkeys(range(corridor), 0)
    for _ in range(rooms):
        open_nodes = [v for v in range(corridor) if free[v]]
        fewest = min(count[v] for v in open_nodes)
        pool = [v for v in open_nodes if count[v] == fewest]
        for attempt in range(30):
            v = pool[int(rng.integers(len(pool)))]
            d = free[v][int(rng.integers(len(free[v])))]
            depth = _uniform_int(rng, 1, 6)
            (x, y), (dx, dy) = b.xy[v], _DIRECTIONS[d]
            seg = (x, y, x + dx * depth, y + dy * depth)
            if attempt == 29 or not any(_too_close(seg, other, gap=1.0) for other in segments):
                break
        free[v].remove(d)
        b.edge(v, b.node(seg[2], seg[3]), depth)
        segments.append(seg)
        count[v] += 1


_BUILDERS = {"office": _office, "grid": _grid, "ring": _ring, "tree": _tree,
             "geometric": _geometric, "wing": _wing}

"""Import patrolling_sim `.graph` files as patrol maps.

Format: six header numbers (vertex count, image width, image height, metres per pixel, x offset,
y offset), then per vertex: id, x px, y px, neighbour count, and per neighbour: id, compass
direction, integer cost in pixels. All vertices are patrol nodes.

Conversion rule (docs/maps.md): coordinates in metres are `px * resolution + offset`;
an edge's travel time in steps is its cost in metres divided by `metres_per_step` (default 1 m
per step), rounded to the nearest integer (a half to the even one, as Python's `round`), at least
1, at most `MAX_LENGTH`. When the two directions of an edge carry different costs, or a
vertex lists a neighbour twice (the field's own example.graph does), the smallest cost is used,
since the corridor is the same.
"""

from __future__ import annotations

import math
from pathlib import Path

from patrol_sim.maps import MAX_LENGTH, MapError, PatrolMap, map_from_dict


def load_graph_file(path: str | Path, metres_per_step: float = 1.0) -> PatrolMap:
    path = Path(path)
    try:
        tokens = path.read_text().split()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read graph file ({exc.__class__.__name__})") from None
    try:
        nodes, costs, resolution = _read_vertices(path, tokens, offsets=True)
    except MapError as error:
        # older patrolling_sim files (DISlabs.graph among them) have no offset lines, which
        # the six-number reading reports as a puzzle about some vertex; name the cause instead
        try:
            _read_vertices(path, tokens, offsets=False)
        except MapError:
            raise error from None
        raise MapError(f"{path}: the header has 4 numbers, not 6 (an older patrolling_sim file "
                       f"without the x and y offsets): add two lines with 0 after the "
                       f"resolution") from None
    edges = []
    for (u, v), c in sorted(costs.items()):
        steps = c * resolution / metres_per_step
        if not steps <= MAX_LENGTH + 0.5:  # also inf
            raise MapError(f"{path}: edge {u}-{v} takes {steps:.6g} steps, over the limit of "
                           f"{MAX_LENGTH}")
        edges.append([u, v, max(1, round(steps))])
    return map_from_dict(
        {"name": path.stem, "nodes": nodes, "edges": edges}, source=str(path), default_name=path.stem
    )


def _read_vertices(path: Path, tokens: list[str], offsets: bool):
    """The header and the vertex list: (node coordinates in metres, the smallest cost in pixels
    of each edge, the resolution); `offsets` false reads the older four-number header."""
    pos = 0

    def take(kind, what):
        nonlocal pos
        if pos >= len(tokens):
            raise MapError(f"{path}: truncated graph file (expected {what})")
        tok = tokens[pos]
        pos += 1
        try:
            return kind(tok)
        except ValueError:
            raise MapError(f"{path}: bad {what} {tok!r}") from None

    count = take(int, "vertex count")
    take(float, "image width")
    take(float, "image height")
    resolution = take(float, "resolution")
    ox = take(float, "x offset") if offsets else 0.0
    oy = take(float, "y offset") if offsets else 0.0
    if count < 1 or not 0 < resolution < math.inf:  # also NaN
        raise MapError(f"{path}: header needs a positive vertex count and resolution "
                       f"(got {count} and {resolution!r})")
    if not (math.isfinite(ox) and math.isfinite(oy)):
        raise MapError(f"{path}: header offsets must be finite numbers (got {ox!r}, {oy!r})")
    nodes = {}
    costs: dict[tuple[int, int], float] = {}
    for _ in range(count):
        vid = take(int, "vertex id")
        x = take(float, f"x of vertex {vid}")
        y = take(float, f"y of vertex {vid}")
        degree = take(int, f"neighbour count of vertex {vid}")
        if degree < 0:
            raise MapError(f"{path}: vertex {vid} has a negative neighbour count {degree}")
        if vid in nodes:
            raise MapError(f"{path}: vertex {vid} listed twice")
        nodes[vid] = [x * resolution + ox, y * resolution + oy]
        for _ in range(degree):
            nb = take(int, f"neighbour id of vertex {vid}")
            take(str, f"direction of edge {vid}-{nb}")
            cost = take(float, f"cost of edge {vid}-{nb}")
            if not math.isfinite(cost) or cost < 0:
                raise MapError(f"{path}: cost of edge {vid}-{nb} must be a non-negative number, "
                               f"got {cost!r}")
            key = (min(vid, nb), max(vid, nb))
            costs[key] = min(cost, costs.get(key, cost))
    if pos != len(tokens):
        raise MapError(f"{path}: unexpected data after the last vertex")
    return nodes, costs, resolution

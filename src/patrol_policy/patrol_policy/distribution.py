"""Distributions of maps and team sizes for training one model over many of them.

A distribution is either generated families (`patrol_sim.generator`) with a range of patrol
nodes, or a folder of map files, or one map; and a range of team sizes. Training episode i
draws its map and team from a stream seeded by (training seed, i) alone, so a resumed training
draws what an unbroken one would have.

Generated maps come from a fixed pool per family: `pool` (family, size, map seed) triples drawn
once from the training seed, each built when an episode first draws it and kept. Why a pool:
a map's time scale (the ideal revisit interval, from the shared closed walk, which features
and rewards divide by) takes a TSP search of seconds on a 150-node map, so a fresh map per
episode would cost more than the episode; with a pool each map's walk is searched once.

Team sizes: N is drawn uniformly from [robots_min, min(robots_max, M // 2)], so every robot has
at least two patrol nodes of its own on average (the zero-shot targets are on maps with at
least 2N patrol nodes).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from patrol_sim.maps import MapError, PatrolMap, check_team, load_map, map_from_dict

_STREAM_DRAW = 7919  # the episode draws' stream (apart from the engines' and the sampler's)
_STREAM_POOL = 7927


@dataclass(frozen=True)
class Draw:
    label: str  # the family, or the map file's stem: the log's per-family columns
    map: PatrolMap
    robots: int


class MapDistribution:
    def __init__(self, seed: int, robots_min: int, robots_max: int, families=(),
                 nodes_min: int = 10, nodes_max: int = 40, maps_dir: str = "", map_name: str = "",
                 pool: int = 64):
        from patrol_sim.generator import FAMILIES, MAX_NODES, MIN_NODES

        self.seed = int(seed)
        self.robots_min, self.robots_max = int(robots_min), int(max(robots_max, robots_min))
        if self.robots_min < 1:
            raise ValueError(f"robots must be at least 1 (got {robots_min})")
        self.families = tuple(families)
        sources = sum(map(bool, (self.families, maps_dir, map_name)))
        if sources != 1:
            raise ValueError("give exactly one of: map families, a maps folder, one map")
        self._cache: dict[tuple, PatrolMap] = {}
        if self.families:
            for f in self.families:
                if f not in FAMILIES:
                    raise ValueError(f"unknown map family '{f}' (families: {', '.join(FAMILIES)})")
            if len(set(self.families)) != len(self.families):
                raise ValueError(f"a family is named twice in '{','.join(self.families)}'")
            if not MIN_NODES <= nodes_min <= nodes_max <= MAX_NODES:
                raise ValueError(f"patrol nodes must be a range within {MIN_NODES}..{MAX_NODES}, "
                                 f"got {nodes_min}-{nodes_max}")
            if pool < 1:
                raise ValueError(f"map pool must be at least 1 (got {pool})")
            if nodes_min < 2 * self.robots_min:
                raise ValueError(f"the smallest maps ({nodes_min} patrol nodes) need at least 2 "
                                 f"per robot of the smallest team ({self.robots_min})")
            rng = np.random.default_rng([self.seed, _STREAM_POOL])
            self.pool = {f: [(int(rng.integers(nodes_min, nodes_max + 1)),
                              int(rng.integers(0, 2**31 - 1))) for _ in range(pool)]
                         for f in self.families}
            self.labels = self.families
        else:
            paths = [map_name] if map_name else _map_files(maps_dir)
            self.maps = [load_map(p) for p in paths]
            for p, m in zip(paths, self.maps):
                check_team(m, self.robots_min)
            if len(self.maps) == 1:
                self.labels = (self.maps[0].name,)
            else:
                self.labels = tuple(Path(p).stem for p in paths)
                if len(set(self.labels)) != len(self.labels):
                    raise ValueError(f"{maps_dir}: two map files have the same name")

    @property
    def longest_edge(self) -> int:
        from patrol_sim.generator import MAX_TRAVEL

        if self.families:
            return MAX_TRAVEL
        return max(e.length for m in self.maps for e in m.action_edges.values())

    def draw(self, episode: int) -> Draw:
        rng = np.random.default_rng([self.seed, _STREAM_DRAW, int(episode)])
        if self.families:
            family = self.families[int(rng.integers(len(self.families)))]
            k = int(rng.integers(len(self.pool[family])))
            label, m = family, self._generated(family, *self.pool[family][k])
        else:
            k = int(rng.integers(len(self.maps)))
            label, m = self.labels[k], self.maps[k]
        # at least one robot even where M // 2 is below robots_min (a folder's small map)
        top = max(self.robots_min, min(self.robots_max, m.num_patrol // 2))
        return Draw(label, m, int(rng.integers(self.robots_min, top + 1)))

    def _generated(self, family: str, nodes: int, map_seed: int) -> PatrolMap:
        from patrol_sim.generator import generate_map

        key = (family, nodes, map_seed)
        m = self._cache.get(key)
        if m is None:
            data = generate_map(family, nodes, map_seed)
            m = self._cache[key] = map_from_dict(data, source=data["name"])
        return m


def _map_files(folder: str) -> list[str]:
    d = Path(folder)
    if not d.is_dir():
        raise MapError(f"{folder}: no such maps folder")
    files = sorted(str(p) for p in d.iterdir() if p.suffix in (".yaml", ".yml", ".graph"))
    if not files:
        raise MapError(f"{folder}: no .yaml or .graph map files in it")
    return files


def parse_range(text: str, what: str) -> tuple[int, int]:
    """'A-B' or 'A' -> (A, B) of positive integers with A <= B."""
    from patrol_msgs_py.protocol import decimal_int

    lo, sep, hi = text.partition("-")
    a = decimal_int(lo)
    b = decimal_int(hi) if sep else a
    if a is None or b is None:
        raise ValueError(f"{what}: expected N or A-B with integers, got '{text}'")
    if a < 1 or b < a:
        raise ValueError(f"{what}: expected 1 <= A <= B, got '{text}'")
    return a, b


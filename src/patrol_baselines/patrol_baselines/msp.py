"""`msp`: Multilevel Subgraph Patrolling.

Source: Portugal and Rocha, "MSP algorithm: multi-robot patrolling based on territory allocation
using balanced graph partitioning" (ACM SAC 2010), and patrolling_sim's `MSP_Agent.cpp`, which
reads per-robot routes computed offline (a region per robot, a cycle through each region).

Here the partition is computed from the map and the team size, the same for every robot (each
robot derives it alone, with no messages):

1. seeds: the node farthest from all others first, then repeatedly the node farthest from the
   seeds chosen so far (shortest travel times; ties to the lower index);
2. growth: the region with the fewest nodes takes the unassigned node adjacent to it that is
   nearest its seed, until every node is assigned; regions are connected by construction;
3. balance: a node on a region's border moves to the adjacent region when that lowers the longer
   of the two regions' cycles and leaves the donor connected, until no such move is left.

Each region's cycle is a short closed walk through all its nodes inside the region
(`patrol_sim.tour.closed_walk` on the induced action subgraph). Robots are matched to regions at
their first decision by a greedy auction on the travel time to the region (every robot computes
the same matching from the robots' nodes). A robot outside its region goes along a shortest path
to its nearest node, one action edge per decision; inside, it follows its region's cycle and
never leaves it. A region of a single node (possible only when the map has fewer than about two
nodes per robot) has the cycle out to its nearest neighbour and back.

Reads the map, the robots' nodes at its first decision, and its own node; not the idleness and
not the buffer.
"""

from __future__ import annotations

import networkx as nx
import numpy as np

from patrol_sim.policy import Policy
from patrol_sim.tour import closed_walk, walk_length

from patrol_baselines._common import next_hop

_MAX_BALANCE_MOVES = 200


def greedy_auction(utility: np.ndarray) -> list[int]:
    """Sequential greedy assignment of distinct tasks: utility[r, v] of robot r for task v.
    Returns the task of each robot (-1 if none is left)."""
    u = np.array(utility, dtype=float)
    robots, tasks = u.shape
    out = [-1] * robots
    for _ in range(min(robots, tasks)):
        # argmax over the flattened array takes the first maximum: lower robot, then lower task
        r, v = divmod(int(np.argmax(u)), tasks)
        out[r] = v
        u[r, :] = -np.inf
        u[:, v] = -np.inf
    return out


def _seeds(dist: np.ndarray, parts: int) -> list[int]:
    seeds = [int(np.argmax(dist.max(axis=1)))]
    while len(seeds) < parts:
        gap = dist[seeds].min(axis=0)
        gap[seeds] = -1
        seeds.append(int(np.argmax(gap)))
    return seeds


def region_walk(m, region) -> list[int]:
    """The closed walk of a region (see the module's doc)."""
    region = sorted(region)
    if len(region) == 1:
        v = region[0]
        u = min(m.neighbours[v], key=lambda n: (m.travel_time(v, n), n))
        return [v, u, v]
    return closed_walk(m.action_graph.subgraph(region), region)


def _cost(m, region, memo: dict) -> int:
    key = frozenset(region)
    if key not in memo:
        memo[key] = walk_length(m, region_walk(m, region))
    return memo[key]


def partition(m, parts: int) -> list[list[int]]:
    """`parts` connected regions covering the patrol nodes (sorted node lists, region k grown
    from the k-th seed). Cached on the map."""
    cache = m.__dict__.setdefault("_msp_partitions", {})
    if parts in cache:
        return [list(r) for r in cache[parts]]
    dist = m.distances
    g = m.action_graph
    seeds = _seeds(dist, parts)
    owner = {s: k for k, s in enumerate(seeds)}
    regions = [{s} for s in seeds]
    while len(owner) < m.num_patrol:
        for k in sorted(range(parts), key=lambda k: (len(regions[k]), k)):
            border = {n for v in regions[k] for n in m.neighbours[v] if n not in owner}
            if border:
                v = min(border, key=lambda n: (int(dist[seeds[k], n]), n))
                owner[v] = k
                regions[k].add(v)
                break
    memo: dict = {}
    costs = [_cost(m, r, memo) for r in regions]
    for _ in range(_MAX_BALANCE_MOVES):
        best = None  # (new max of the pair, node, donor, receiver)
        for donor in sorted(range(parts), key=lambda k: -costs[k]):
            if len(regions[donor]) < 2:
                continue
            for v in sorted(regions[donor]):
                rest = regions[donor] - {v}
                if not nx.is_connected(g.subgraph(rest)):
                    continue
                for receiver in sorted({owner[n] for n in m.neighbours[v]} - {donor}):
                    old = max(costs[donor], costs[receiver])
                    new_donor = _cost(m, rest, memo)
                    new_receiver = _cost(m, regions[receiver] | {v}, memo)
                    new = max(new_donor, new_receiver)
                    if new < old and (best is None or new < best[0]):
                        best = (new, v, donor, receiver, new_donor, new_receiver)
            if best is not None:
                break  # move from the costliest region that can improve
        if best is None:
            break
        _, v, donor, receiver, c_donor, c_receiver = best
        regions[donor].remove(v)
        regions[receiver].add(v)
        owner[v] = receiver
        costs[donor], costs[receiver] = c_donor, c_receiver
    cache[parts] = tuple(tuple(sorted(r)) for r in regions)
    return [sorted(r) for r in regions]


class MSPPolicy(Policy):
    name = "msp"
    params = {}

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.region: list[int] | None = None
        self.walk: list[int] = []
        self._pos = None  # index into the walk of the node this robot is at

    def _assign(self, obs) -> None:
        regions = partition(self.map, self.num_robots)
        dist = self.map.distances
        cost = np.array([[min(int(dist[obs.robot_node[r], v]) for v in reg) for reg in regions]
                         for r in range(self.num_robots)], dtype=float)
        k = greedy_auction(-cost)[self.robot_id]
        self.region = regions[k]
        self.walk = region_walk(self.map, self.region)

    def decide(self, obs, buffer):
        if self.region is None:
            self._assign(obs)
        node = obs.robot_node[self.robot_id]
        walk = self.walk
        if node not in walk:
            # not in its region yet: towards the region's nearest node
            dist = self.map.distances[node]
            entry = min(self.region, key=lambda v: (int(dist[v]), v))
            return next_hop(self.map, node, entry)
        if self._pos is None or walk[self._pos] != node:
            self._pos = walk.index(node)
        self._pos = (self._pos + 1) % (len(walk) - 1)
        return walk[self._pos]

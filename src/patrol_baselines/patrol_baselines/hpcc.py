"""`hpcc`: Heuristic Pathfinder Conscientious Cognitive agent.

Source: Portugal and Rocha, "MSP algorithm: multi-robot patrolling based on territory allocation
using balanced graph partitioning" (SAC 2010) and "Multi-robot patrolling algorithms: examining
performance and scalability" (Advanced Robotics 2013); patrolling_sim's `algorithms.cpp`
(`heuristic_pathfinder_conscientious_cognitive`, `dijkstra_mcost`), whose rule this follows.

Reads the robot's own idleness of every node (`_common.OwnVisits`: patrolling_sim's
conscientious cognitive agent updates its table only at its own arrivals, the nodes of its path
included, and ignores the others' visit messages) and the map's shortest travel times; not the
shared idleness, not the buffer.

- Goal: over every patrol node but the robot's own, the largest normalised idleness I / max I
  (over all nodes; 0 when all are 0) plus normalised nearness (D - d) / D, d the shortest travel
  time from here and D the largest; ties uniformly at random.
- Path ("pathfinder"): the cheapest path to the goal where the arc u -> v costs
  (max I - I(v)) / max I + (w_uv - w_min) / (w_max - w_min) (each term 0 when its range is 0),
  so it prefers idle nodes and short edges. Among equally cheap paths it takes the one of least
  travel time (a tie-break patrolling_sim leaves to the order of its tables).
- The decision model moves one action edge per decision: the goal and path are kept in the
  instance, the robot takes the next edge of its path at each decision, and plans again when it
  has reached the goal (or is found off its path, e.g. after a live policy switch).
- Interference (`interference`, default true): patrolling_sim's robots sense each other and back
  off when close (see `_common.interfering_moves`); its visit messages carry no goals. With it, a robot whose next edge another robot is taking
  from the same node now plans again and takes the best goal whose pathfinder path starts on
  another edge (keeping its choice if every path starts on a taken edge).
"""

from __future__ import annotations

import networkx as nx

from patrol_sim.policy import Param, Policy

from patrol_baselines._common import (INTERFERENCE_DOC, OwnVisits, interfering_moves, pick_best,
                                      pick_best_avoiding)

# Weight of the travel time in the path cost: small enough never to overturn a difference in
# the pathfinder's own costs (each arc costs at most 2, a path has < M arcs), large enough to
# order exact ties.
_TIE_WEIGHT = 1e-7


def goal_scores(idleness, distances_from_here, here: int) -> list[float]:
    """patrolling_sim's HPCC decision value of every node (0 for the robot's own node)."""
    top_idle = float(max(idleness))
    top_dist = float(max(distances_from_here))
    out = []
    for v, (i, d) in enumerate(zip(idleness, distances_from_here)):
        if v == here:
            out.append(0.0)
            continue
        out.append((float(i) / top_idle if top_idle > 0 else 0.0) + (top_dist - float(d)) / top_dist)
    return out


def pathfinder_graph(m, idleness) -> nx.DiGraph:
    """The action graph with HPCC's idleness-and-length arc costs."""
    top_idle = float(max(idleness))
    lengths = [w for row in m.travel for w in row]
    w_min, w_max = min(lengths), max(lengths)
    g = nx.DiGraph()
    for u, nbrs in enumerate(m.neighbours):
        for v, w in zip(nbrs, m.travel[u]):
            idle_term = (top_idle - float(idleness[v])) / top_idle if top_idle > 0 else 0.0
            len_term = (w - w_min) / (w_max - w_min) if w_max > w_min else 0.0
            g.add_edge(u, v, cost=idle_term + len_term + _TIE_WEIGHT * w)
    return g


def pathfinder_path(m, idleness, source: int, goal: int) -> list[int]:
    """The cheapest path from source to goal under HPCC's idleness-and-length arc costs."""
    return nx.dijkstra_path(pathfinder_graph(m, idleness), source, goal, weight="cost")


class HPCCPolicy(Policy):
    name = "hpcc"
    params = {"interference": Param(bool, True, INTERFERENCE_DOC)}

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.goal = None
        self.path: list[int] = []  # the planned path, from the node where it was planned
        self.own = OwnVisits(self.map.num_patrol)

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        self.own.arrive(node, obs.t)
        if self.goal is None or node == self.goal or node not in self.path[:-1]:
            idle = self.own.idleness(obs.t).tolist()
            scores = goal_scores(idle, self.map.distances[node].tolist(), node)
            cand = [v for v in range(self.map.num_patrol) if v != node]
            self.goal = pick_best(cand, [scores[v] for v in cand], self.rng)
            self.path = pathfinder_path(self.map, idle, node, self.goal)
        step = self.path[self.path.index(node) + 1]
        if self.p.interference:
            blocked = interfering_moves(obs, buffer, self.robot_id, node)
            if step in blocked:
                step = self._replan_avoiding(obs, node, blocked)
        return step

    def _replan_avoiding(self, obs, node: int, blocked: set[int]) -> int:
        """The best goal whose pathfinder path leaves `node` by an edge not in `blocked`."""
        idle = self.own.idleness(obs.t).tolist()
        scores = goal_scores(idle, self.map.distances[node].tolist(), node)
        _, paths = nx.single_source_dijkstra(pathfinder_graph(self.map, idle), node, weight="cost")
        cand = [v for v in range(self.map.num_patrol) if v != node]
        taken = {v for v in cand if paths[v][1] in blocked}
        self.goal = pick_best_avoiding(cand, [scores[v] for v in cand], self.rng, taken)
        self.path = paths[self.goal]
        return self.path[1]

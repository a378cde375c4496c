"""`hpcc`: Heuristic Pathfinder Conscientious Cognitive agent.

Source: Portugal and Rocha, "MSP algorithm: multi-robot patrolling based on territory allocation
using balanced graph partitioning" (SAC 2010) and "Multi-robot patrolling algorithms: examining
performance and scalability" (Advanced Robotics 2013); patrolling_sim's `algorithms.cpp`
(`heuristic_pathfinder_conscientious_cognitive`, `dijkstra_mcost`), whose rule this follows.

Reads the shared idleness of every node (patrolling_sim's HPCC robots share their arrivals) and
the map's shortest travel times; not the buffer.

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
"""

from __future__ import annotations

import networkx as nx

from patrol_sim.policy import Policy

from patrol_baselines._common import pick_best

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


def pathfinder_path(m, idleness, source: int, goal: int) -> list[int]:
    """The cheapest path from source to goal under HPCC's idleness-and-length arc costs."""
    top_idle = float(max(idleness))
    lengths = [w for row in m.travel for w in row]
    w_min, w_max = min(lengths), max(lengths)
    g = nx.DiGraph()
    for u, nbrs in enumerate(m.neighbours):
        for v, w in zip(nbrs, m.travel[u]):
            idle_term = (top_idle - float(idleness[v])) / top_idle if top_idle > 0 else 0.0
            len_term = (w - w_min) / (w_max - w_min) if w_max > w_min else 0.0
            g.add_edge(u, v, cost=idle_term + len_term + _TIE_WEIGHT * w)
    return nx.dijkstra_path(g, source, goal, weight="cost")


class HPCCPolicy(Policy):
    name = "hpcc"
    params = {}

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.goal = None
        self.path: list[int] = []  # the planned path, from the node where it was planned

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        if self.goal is None or node == self.goal or node not in self.path[:-1]:
            idle = obs.idleness.tolist()
            scores = goal_scores(idle, self.map.distances[node].tolist(), node)
            cand = [v for v in range(self.map.num_patrol) if v != node]
            self.goal = pick_best(cand, [scores[v] for v in cand], self.rng)
            self.path = pathfinder_path(self.map, idle, node, self.goal)
        return self.path[self.path.index(node) + 1]

"""Helpers shared by the classic strategies."""

from __future__ import annotations

import numpy as np

from patrol_sim.policy import Buffer

# patrolling_sim's PatrolAgent::init marks each robot's start node as visited at 0.1 s ("avoids
# getting back at the initial vertex"), so at the first decisions it loses every tie against the
# nodes the robot has not seen.
START_VISIT = 0.1


def unclaimed(neighbours: list[int], buffer: Buffer, robot_id: int, with_claimed: bool = False):
    """Neighbours that no other robot in the buffer is heading to; all of them if none is left.
    With `with_claimed`: (those, the set of nodes the other robots head to)."""
    claimed = {g for r, g in buffer if r != robot_id}
    free = [v for v in neighbours if v not in claimed] or list(neighbours)
    return (free, claimed) if with_claimed else free


class OwnVisits:
    """One robot's record of its own visits: all the idleness patrolling_sim's conscientious
    agents (cr, hcr, hpcc) know. They keep no record of other robots' arrivals: PatrolAgent's
    `update_idleness` runs only when the robot itself reaches a node. Every node counts as seen
    at t = 0, the start node at START_VISIT."""

    def __init__(self, num_nodes: int):
        self.last_visit = np.zeros(num_nodes, dtype=np.float64)

    def arrive(self, node: int, t: int) -> None:
        self.last_visit[node] = max(float(t), START_VISIT)

    def idleness(self, t: int) -> np.ndarray:
        return t - self.last_visit

    def idleness_of(self, t: int, nodes: list[int]) -> list[float]:
        """The own idleness of a few nodes (a decision's candidates), as Python floats."""
        last = self.last_visit
        return [t - float(last[v]) for v in nodes]


def pick_best(cand: list[int], scores, rng) -> int:
    """The candidate of highest score; exact ties broken uniformly at random (as patrolling_sim's
    strategies do), drawing from the robot's stream only when there is a tie."""
    top = max(scores)
    ties = [c for c, s in zip(cand, scores) if s == top]
    if len(ties) == 1:
        return ties[0]
    return ties[int(rng.integers(len(ties)))]


def first_moves(m, node: int, goal: int) -> list[int]:
    """Every first move of a shortest action-graph path from `node` to `goal` (goal != node), in
    neighbour index order."""
    dist = m.distances
    cost = {n: m.travel_time(node, n) + int(dist[n, goal]) for n in m.neighbours[node]}
    best = min(cost.values())
    return sorted(n for n, c in cost.items() if c == best)


def next_hop(m, node: int, goal: int) -> int:
    """The first move of a shortest action-graph path from `node` to `goal` (goal != node); ties
    go to the lowest neighbour index, so every robot and every run agree."""
    return first_moves(m, node, goal)[0]


# patrolling_sim's interference: a robot that comes within INTERFERENCE_DISTANCE of another one
# (PatrolAgent::check_interference) stops and sends its goal again (do_interference_behavior), so
# two physical robots never travel as one. The decision model has no waiting, so the analogue is
# the place where two robots would be on top of each other: the same action edge, the same
# direction, at the same time. A robot whose choice would put it there takes its next-best choice.
INTERFERENCE_DOC = ("avoid an action edge another robot takes from the same node at the same "
                    "time (patrolling_sim's interference handling); false: the pure rule")


def interfering_moves(obs, buffer, robot_id: int, node: int) -> set[int]:
    """Neighbours of `node` that another robot is moving to from `node` now: one that left it and
    is still on that edge, or one at `node` that decided earlier in this round (the buffer)."""
    out = set()
    for r, (at, target) in enumerate(zip(obs.robot_node, obs.robot_target)):
        if r != robot_id and at == node and target >= 0:
            out.add(int(target))
    for r, target in buffer:
        if r != robot_id and obs.robot_node[r] == node:
            out.add(int(target))
    return out


def pick_best_avoiding(cand: list[int], scores, rng, blocked: set[int]) -> int:
    """`pick_best` over the candidates not in `blocked`; over all of them if every one is."""
    free = [(c, s) for c, s in zip(cand, scores) if c not in blocked]
    if not free or len(free) == len(cand):
        return pick_best(cand, scores, rng)
    return pick_best([c for c, _ in free], [s for _, s in free], rng)

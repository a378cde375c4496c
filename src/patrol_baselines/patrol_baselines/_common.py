"""Helpers shared by the classic strategies."""

from __future__ import annotations

from patrol_sim.policy import Buffer


def unclaimed(neighbours: list[int], buffer: Buffer, robot_id: int) -> list[int]:
    """Neighbours that no other robot in the buffer is heading to; all of them if none is left."""
    claimed = {g for r, g in buffer if r != robot_id}
    free = [v for v in neighbours if v not in claimed]
    return free or list(neighbours)


def pick_best(cand: list[int], scores, rng) -> int:
    """The candidate of highest score; exact ties broken uniformly at random (as patrolling_sim's
    strategies do), drawing from the robot's stream only when there is a tie."""
    top = max(scores)
    ties = [c for c, s in zip(cand, scores) if s == top]
    if len(ties) == 1:
        return ties[0]
    return ties[int(rng.integers(len(ties)))]


def next_hop(m, node: int, goal: int) -> int:
    """The first move of a shortest action-graph path from `node` to `goal` (goal != node); ties
    go to the lowest neighbour index, so every robot and every run agree."""
    dist = m.distances
    return min(m.neighbours[node], key=lambda n: (m.travel_time(node, n) + int(dist[n, goal]), n))

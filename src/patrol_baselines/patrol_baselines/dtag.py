"""`dtag`: Dynamic Task Assignment, greedy.

Source: Farinelli, Iocchi and Nardi, "Distributed on-line dynamic task assignment for multi-robot
patrolling" (Autonomous Robots 2017), and patrolling_sim's `DTAGreedy_Agent.cpp` with its
parameter file `params/DTA/DTAGreedy.params` (profile `grid`: theta_idleness 1.0,
theta_navigation -0.5, theta_distance_from_origin -2.0, the defaults here).

A task is a patrol node; a robot's utility for node v is

    U = theta_idleness * I(v) + theta_navigation * cost + theta_origin * |xy(v) - xy(origin)|,

I(v) the shared idleness, with 0 at every node another robot is heading to, cost the shortest
travel time from the robot's node to v, origin the node where the robot started.

Reads the shared idleness, the map's travel times and coordinates, and the action buffer; with
`interference` (below) also where the other robots are and go.

As patrolling_sim's `DTAGreedy_Agent::compute_next_vertex`: at its node the robot takes the node
of highest utility but its own (the first of equal ones, in node order). The coordination is the
reference's: a robot announces its target with idleness 0 (`send_results` sends `ms = 0` for
it), so the others value it as just visited, and a robot that learns another one heads to its
own goal chooses again. In the decision model the announced targets are the action buffer (the
next node of every travelling robot and of those that decided earlier in the round). The robot
keeps its goal in the instance, moves one action edge per decision along a shortest path, and
chooses again when it reaches the goal or when another robot in the buffer is heading to it.
Its origin is its node at this instance's first decision (the start node when the run starts
with this policy).

Interference (`interference`, default true): patrolling_sim's robots sense each other and back
off when close (see `_common.interfering_moves`). With it, a robot whose next edge another robot
is taking from the same node now takes another first move of a shortest path to the same goal
if one is free (the lowest neighbour index among them); if none is, it chooses again, the goal
of highest utility (the same rule: announced targets at idleness 0, its own node excluded)
among those with a free shortest first move, and takes that move. Where no goal has one (every
way out is taken) it keeps its choice. `interference=false` is the pure rule.
"""

from __future__ import annotations

import numpy as np

from patrol_sim.policy import Param, Policy

from patrol_baselines._common import INTERFERENCE_DOC, first_moves, interfering_moves, next_hop


class DTAGreedyPolicy(Policy):
    name = "dtag"
    params = {
        "theta_idleness": Param(float, 1.0, "weight of the node's idleness"),
        "theta_navigation": Param(float, -0.5, "weight of the travel time to the node"),
        "theta_origin": Param(float, -2.0, "weight of the node's distance from the robot's start"),
        "interference": Param(bool, True, INTERFERENCE_DOC),
    }

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.goal = None
        self.origin = None  # coordinates of the robot's node at its first decision

    def utilities(self, obs, claimed: set[int]) -> np.ndarray:
        """(M,) utility of every node for this robot at its node; `claimed`: the nodes other
        robots head to, which count as just visited."""
        m, p = self.map, self.p
        node = obs.robot_node[self.robot_id]
        idle = obs.idleness.astype(float)
        idle[sorted(claimed)] = 0.0
        odist = np.linalg.norm(m.coords - self.origin[None, :], axis=1)
        return (p.theta_idleness * idle + p.theta_navigation * m.distances[node].astype(float)
                + p.theta_origin * odist)

    def goal_utilities(self, obs, claimed: set[int], node: int) -> np.ndarray:
        """`utilities` with the robot's own node excluded (-inf): what it chooses its goal from."""
        u = self.utilities(obs, claimed)
        u[node] = -np.inf
        return u

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        if self.origin is None:
            self.origin = self.map.coords[node].astype(float)
        claimed = {g for r, g in buffer if r != self.robot_id}
        if self.goal is None or node == self.goal or self.goal in claimed:
            # the first maximum, as the reference's strict '>'
            self.goal = int(np.argmax(self.goal_utilities(obs, claimed, node)))
        if not self.p.interference:
            return next_hop(self.map, node, self.goal)
        blocked = interfering_moves(obs, buffer, self.robot_id, node)
        free = [n for n in first_moves(self.map, node, self.goal) if n not in blocked]
        if free:
            return free[0]
        return self._choose_avoiding(obs, claimed, node, blocked)

    def _choose_avoiding(self, obs, claimed: set[int], node: int, blocked: set[int]) -> int:
        """The goal of highest utility with a shortest first move not in `blocked` (the first in
        node order among equal ones), and that move; the current goal's move if there is none."""
        u = self.goal_utilities(obs, claimed, node)
        for goal in np.argsort(-u, kind="stable"):  # decreasing utility, ties in node order
            if u[goal] == -np.inf:
                break
            free = [n for n in first_moves(self.map, node, int(goal)) if n not in blocked]
            if free:
                self.goal = int(goal)
                return free[0]
        return next_hop(self.map, node, self.goal)  # every way out is taken: it keeps its choice

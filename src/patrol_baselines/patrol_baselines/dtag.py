"""`dtag`: Dynamic Task Assignment, greedy.

Source: Farinelli, Iocchi and Nardi, "Distributed on-line dynamic task assignment for multi-robot
patrolling" (Autonomous Robots 2017), and patrolling_sim's `DTAGreedy_Agent.cpp` with its
parameter file `params/DTA/DTAGreedy.params` (profile `grid`: theta_idleness 1.0,
theta_navigation -0.5, theta_distance_from_origin -2.0, the defaults here).

A task is a patrol node; a robot's utility for node v is

    U = theta_idleness * I(v) + theta_navigation * cost + theta_origin * |xy(v) - xy(origin)|,

I(v) the shared idleness, with 0 at every node another robot is heading to, cost the shortest
travel time from the robot's node to v, origin the node where the robot started.

Reads the shared idleness, the map's travel times and coordinates, and the action buffer.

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
"""

from __future__ import annotations

import numpy as np

from patrol_sim.policy import Param, Policy

from patrol_baselines._common import next_hop


class DTAGreedyPolicy(Policy):
    name = "dtag"
    params = {
        "theta_idleness": Param(float, 1.0, "weight of the node's idleness"),
        "theta_navigation": Param(float, -0.5, "weight of the travel time to the node"),
        "theta_origin": Param(float, -2.0, "weight of the node's distance from the robot's start"),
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

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        if self.origin is None:
            self.origin = self.map.coords[node].astype(float)
        claimed = {g for r, g in buffer if r != self.robot_id}
        if self.goal is None or node == self.goal or self.goal in claimed:
            u = self.utilities(obs, claimed)
            u[node] = -np.inf
            self.goal = int(np.argmax(u))  # the first maximum, as the reference's strict '>'
        return next_hop(self.map, node, self.goal)

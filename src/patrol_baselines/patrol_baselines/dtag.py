"""`dtag`: Dynamic Task Assignment, greedy.

Source: Farinelli, Iocchi and Nardi, "Distributed on-line dynamic task assignment for multi-robot
patrolling" (Autonomous Robots 2017), and patrolling_sim's `DTAGreedy_Agent.cpp` with its
parameter file `params/DTA/DTAGreedy.params` (profile `grid`: theta_idleness 1.0,
theta_navigation -0.5, theta_distance_from_origin -2.0, the defaults here).

A task is a patrol node; a robot's utility for node v is

    U = theta_idleness * I(v) + theta_navigation * cost + theta_origin * |xy(v) - xy(origin)|,

I(v) the shared idleness, cost the travel time from where the robot will next be free (its node,
or its target plus the steps it still needs) to v, origin the node where the robot started.

Reads the shared idleness, every robot's node / target / remaining time (from the observation),
the map's travel times and coordinates, and the action buffer (to detect a conflict).

patrolling_sim's robots each take their best task and, when two find they are heading to the same
node, one of them chooses again. Without messages, the same outcome is reached here by a greedy
auction that every robot can compute from the shared observation: repeatedly the (robot, task)
pair of highest utility among the robots and tasks still free is fixed (ties to the lower robot,
then the lower node), which gives every robot a distinct task; a robot takes its own. It keeps
that goal in the instance, moves one action edge per decision along a shortest path, and runs the
auction again when it reaches the goal or when another robot in the buffer is heading to its goal
(patrolling_sim's conflict rule). Origins are the robots' nodes at this instance's first decision
(the start nodes when the run starts with this policy).
"""

from __future__ import annotations

import numpy as np

from patrol_sim.policy import Param, Policy

from patrol_baselines._common import next_hop


def greedy_auction(utility: np.ndarray, forbidden: np.ndarray | None = None) -> list[int]:
    """Sequential greedy assignment of distinct tasks: utility[r, v] of robot r for task v;
    forbidden[r, v] True where r may not take v. Returns task per robot (-1 if none is left)."""
    u = np.array(utility, dtype=float)
    robots, tasks = u.shape
    if forbidden is not None:
        u[np.asarray(forbidden, dtype=bool)] = -np.inf
    out = [-1] * robots
    for _ in range(min(robots, tasks)):
        if not np.isfinite(u).any():
            break
        # argmax over the flattened array takes the first maximum: lower robot, then lower node
        r, v = divmod(int(np.argmax(u)), tasks)
        out[r] = v
        u[r, :] = -np.inf
        u[:, v] = -np.inf
    return out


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
        self.origins = None  # (N, 2) coordinates of every robot's origin

    def utilities(self, obs) -> tuple[np.ndarray, np.ndarray]:
        """(N, M) utility of every robot for every node, and where each robot may not go (the
        node it will next be free at: a task must be a move)."""
        m, p = self.map, self.p
        free_at = np.array([obs.robot_node[r] if obs.robot_remaining[r] == 0 else obs.robot_target[r]
                            for r in range(self.num_robots)])
        delay = np.array([obs.robot_remaining[r] for r in range(self.num_robots)], dtype=float)
        cost = m.distances[free_at].astype(float) + delay[:, None]
        odist = np.linalg.norm(m.coords[None, :, :] - self.origins[:, None, :], axis=2)
        u = (p.theta_idleness * obs.idleness.astype(float)[None, :] + p.theta_navigation * cost
             + p.theta_origin * odist)
        forbidden = np.zeros_like(u, dtype=bool)
        forbidden[np.arange(self.num_robots), free_at] = True
        return u, forbidden

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        if self.origins is None:
            self.origins = self.map.coords[list(obs.robot_node)]
        claimed = {g for r, g in buffer if r != self.robot_id}
        if self.goal is None or node == self.goal or self.goal in claimed:
            u, forbidden = self.utilities(obs)
            # a node another robot is already heading to is not a task for this one
            forbidden[self.robot_id, sorted(claimed)] = True
            goal = greedy_auction(u, forbidden)[self.robot_id]
            if goal < 0:  # every task went to others (M close to N): take its own best
                mine = np.where(forbidden[self.robot_id], -np.inf, u[self.robot_id])
                if not np.isfinite(mine).any():  # all claimed: a shared goal beats none
                    mine = u[self.robot_id].copy()
                mine[node] = -np.inf
                goal = int(np.argmax(mine))
            self.goal = goal
        return next_hop(self.map, node, self.goal)

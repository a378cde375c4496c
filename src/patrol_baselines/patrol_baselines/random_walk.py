"""`random`: a uniformly random neighbour (the least predictable, least efficient baseline)."""

from __future__ import annotations

from patrol_sim.policy import Policy


class RandomPolicy(Policy):
    name = "random"
    params = {}

    def decide(self, obs, buffer):
        nbrs = self.map.neighbours[obs.robot_node[self.robot_id]]
        return nbrs[int(self.rng.integers(len(nbrs)))]

"""`greedy`: head for the neighbour that has waited longest (DESIGN.md §6)."""

from __future__ import annotations

from patrol_sim.policy import Policy

from patrol_baselines._common import unclaimed


class GreedyPolicy(Policy):
    name = "greedy"
    params = {}

    def decide(self, obs, buffer):
        cand = unclaimed(self.map.neighbours[obs.robot_node[self.robot_id]], buffer, self.robot_id)
        last = obs.last_visit
        oldest = min(int(last[v]) for v in cand)  # largest idleness = earliest last visit
        ties = [v for v in cand if last[v] == oldest]
        if len(ties) == 1:
            return ties[0]
        return ties[int(self.rng.integers(len(ties)))]

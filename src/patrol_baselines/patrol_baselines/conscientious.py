"""`cr` and `hcr`: the conscientious reactive agents of patrolling_sim.

Sources: Machado, Ramalho, Zucker and Drogoul, "Multi-agent patrolling: an empirical analysis of
alternative architectures" (MABS 2002) for Conscientious Reactive; Portugal and Rocha, "MSP
algorithm: multi-robot patrolling based on territory allocation using balanced graph
partitioning" (SAC 2010) and "Multi-robot patrolling algorithms: examining performance and
scalability" (Advanced Robotics 2013) for the heuristic variant; patrolling_sim's
`Conscientious_Reactive_Agent.cpp` and `algorithms.cpp` (`conscientious_reactive`,
`heuristic_conscientious_reactive`), whose decision rules these follow.

Both move to an adjacent node, one action edge per decision, as the simulator's decision model
asks. Both are conscientious: the idleness they read is the robot's own (`_common.OwnVisits`),
the time since *it* last visited each node, because patrolling_sim's agents of this family
update their idleness table only at their own arrivals and ignore the others' visit messages.
Neither reads intentions. Both have patrolling_sim's interference handling (`interference`,
default true; see `_common.interfering_moves`), which is about robots, not idleness: it reads
where the other robots are and go, and a neighbour another robot is moving to from this node now
is skipped for the next best (kept if it is the only one). `interference=false` is the pure rule.
"""

from __future__ import annotations

from patrol_sim.policy import Param, Policy

from patrol_baselines._common import (INTERFERENCE_DOC, OwnVisits, interfering_moves,
                                      pick_best_avoiding)


class ConscientiousReactivePolicy(Policy):
    """`cr`: go to the neighbour this robot itself visited longest ago.

    Reads the robot's own memory (`OwnVisits`: every node counts as seen at t = 0, its start
    node a little later, so it does not walk straight back there), kept in the instance and
    updated at each of its decisions from `obs.t` and its own node. The shared idleness and the
    buffer's intentions are not read; with `interference` (default) it reads where the other
    robots are and go, and skips a neighbour another robot is moving to from this node now.
    Ties are broken uniformly at random from the robot's stream.
    """

    name = "cr"
    params = {"interference": Param(bool, True, INTERFERENCE_DOC)}

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.own = OwnVisits(self.map.num_patrol)

    def scores(self, obs, node: int, cand: list[int]) -> list[float]:
        """The value of each neighbour: its own idleness."""
        return self.own.idleness_of(obs.t, cand)

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        self.own.arrive(node, obs.t)  # it is here now: its own visit
        cand = self.map.neighbours[node]
        blocked = interfering_moves(obs, buffer, self.robot_id, node) if self.p.interference else set()
        return pick_best_avoiding(cand, self.scores(obs, node, cand), self.rng, blocked)


def hcr_scores(idleness: list[float], lengths: list[int]) -> list[float]:
    """patrolling_sim's heuristic decision value per neighbour: normalised idleness I / max I
    (0 when every neighbour's idleness is 0) plus normalised nearness (d_max - d) / d_max."""
    top_idle = max(idleness)
    top_len = max(lengths)
    return [(i / top_idle if top_idle > 0 else 0.0) + (top_len - d) / top_len
            for i, d in zip(idleness, lengths)]


class HeuristicConscientiousReactivePolicy(ConscientiousReactivePolicy):
    """`hcr`: trade a neighbour's idleness against the length of the edge to it.

    Reads the robot's own idleness (`OwnVisits`, as `cr`) and the action-edge lengths; not the
    shared idleness, not the buffer's intentions. Picks the neighbour of largest `hcr_scores`
    (idleness over the neighbours' largest plus nearness over the longest edge); ties uniformly
    at random. Interference handling as `cr`'s.
    """

    name = "hcr"

    def scores(self, obs, node: int, cand: list[int]) -> list[float]:
        return hcr_scores(self.own.idleness_of(obs.t, cand), self.map.travel[node])

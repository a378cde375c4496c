"""`gbs` and `sebs`: the Bayesian decision strategies of Portugal and Rocha.

Sources: Portugal and Rocha, "Distributed multi-robot patrol: a scalable and fault-tolerant
framework" (Robotics and Autonomous Systems 2013) for the Greedy Bayesian Strategy and State
Exchange Bayesian Strategy; patrolling_sim's `algorithms.cpp` (`greedy_bayesian_strategy`,
`state_exchange_bayesian_strategy`) and `GBS_Agent.cpp` / `SEBS_Agent.cpp`, whose rules and
default constants (G1 = 0.1, G2 = 100, minimum edge weight 1) these follow. patrolling_sim
tunes G2 per map and team size; here it is a parameter.

The gain of moving to neighbour v is g = I(v) / max(w, edge_min), I(v) its shared idleness and w
the edge's travel time. The posterior of moving there is

    P(move | g) = G1 * exp(ln(1 / G1) / G2 * g)   for g < G2,   1 otherwise,

(G1 at zero gain, rising to 1 at G2). The robot goes to the neighbour of largest posterior;
ties uniformly at random. One action edge per decision. `gbs` reads no intentions (its visit
messages carry only the sender and the node reached) but has patrolling_sim's interference
handling (`interference`, default true; see `_common.interfering_moves`). `sebs` needs none: its
intention sharing already splits robots that meet.
"""

from __future__ import annotations

import math

from patrol_sim.policy import Param, Policy, PolicyError

from patrol_baselines._common import INTERFERENCE_DOC, interfering_moves, pick_best_avoiding


def gbs_posterior(gain: float, g1: float, g2: float) -> float:
    if gain >= g2:
        return 1.0
    return g1 * math.exp(math.log(1.0 / g1) / g2 * gain)


def sebs_state_factor(count: int, robots: int) -> float:
    """SEBS's likelihood of the system state when `count` other robots intend to go to the node:
    2^(N - count) / (2^N - 1) (1 when none does)."""
    if count <= 0:
        return 1.0
    return 2.0 ** (robots - count) / (2.0 ** robots - 1.0)


_BAYES_PARAMS = {
    "g1": Param(float, 0.1, "posterior at zero gain", lambda x: 0.0 < x < 1.0, "in (0, 1)"),
    "g2": Param(float, 100.0, "gain at which the posterior reaches 1", lambda x: x > 0, "positive"),
    "edge_min": Param(float, 1.0, "smallest edge weight used in the gain", lambda x: x > 0,
                      "positive"),
}


class GBSPolicy(Policy):
    """`gbs`: reads the shared idleness and the edge lengths; with `interference` (default) also
    where the other robots are and go: a neighbour another robot is moving to from this node now
    is skipped for the next best (kept if it is the only one). No intentions."""

    name = "gbs"
    params = {**_BAYES_PARAMS, "interference": Param(bool, True, INTERFERENCE_DOC)}

    @classmethod
    def validate_params(cls, params: dict) -> dict:
        # each value can be fine alone while the posterior's rate ln(1/G1) / G2 overflows, and
        # an infinite rate times a zero gain is NaN, which no argmax can order
        out = super().validate_params(params)
        if not math.isfinite(math.log(1.0 / out["g1"]) / out["g2"]):
            raise PolicyError(f"policy '{cls.name}': ln(1/g1) / g2 overflows (g1 = {out['g1']!r}, "
                              f"g2 = {out['g2']!r}): take a larger g1 or g2")
        return out

    def posteriors(self, obs, buffer, cand) -> list[float]:
        node = obs.robot_node[self.robot_id]
        idle = obs.idleness
        p = self.p
        return [gbs_posterior(float(idle[v]) / max(float(self.map.travel_time(node, v)), p.edge_min),
                              p.g1, p.g2) for v in cand]

    def decide(self, obs, buffer):
        node = obs.robot_node[self.robot_id]
        cand = self.map.neighbours[node]
        avoid = self.p.get("interference", False)
        blocked = interfering_moves(obs, buffer, self.robot_id, node) if avoid else set()
        return pick_best_avoiding(cand, self.posteriors(obs, buffer, cand), self.rng, blocked)


class SEBSPolicy(GBSPolicy):
    """`sebs`: GBS times the state likelihood of the other robots' intentions.

    Reads the shared idleness, the edge lengths and the action buffer: the buffer holds the
    targets of the robots travelling and of those that decided before this one in the round,
    which is the intention sharing of patrolling_sim's SEBS messages. A neighbour that `count`
    other robots intend to reach has its posterior multiplied by `sebs_state_factor`.
    """

    name = "sebs"
    params = _BAYES_PARAMS

    def posteriors(self, obs, buffer, cand) -> list[float]:
        base = super().posteriors(obs, buffer, cand)
        intents = [g for r, g in buffer if r != self.robot_id]
        return [b * sebs_state_factor(intents.count(v), self.num_robots) for b, v in zip(base, cand)]

"""`cbls`: Concurrent Bayesian Learning Strategy (Portugal & Rocha, Autonomous Robots 2016).

As patrolling_sim's reference implementation intends it (DESIGN.md §6): a prior from a one-step
look-ahead of idleness, a likelihood from the robot's own pseudo-counts over directed arcs, the
argmax of their product, and an online reward on arrival that favours the least visited
candidate. patrolling_sim's tie test uses `||` for `&&`, which makes visits and degree
irrelevant; here ties are broken as the paper says.
"""

from __future__ import annotations

import math

from patrol_sim.policy import Param, Policy

from patrol_baselines._common import unclaimed


def _positive(x):
    return x > 0


class CBLSPolicy(Policy):
    name = "cbls"
    params = {
        "lookahead_weight": Param(float, 0.25, "weight of the best neighbour's idleness in the prior "
                                  "(own idleness gets 1 - this)", lambda x: 0.0 <= x <= 1.0, "in [0, 1]"),
        "initial_count": Param(float, 1.0, "initial pseudo-count of every arc", _positive, "positive"),
        "min_count": Param(float, 0.5, "lower clip of the pseudo-counts", _positive, "positive"),
        "max_count": Param(float, 2.0, "upper clip of the pseudo-counts", _positive, "positive"),
        "learning_rate": Param(float, 1.0, "scale of the reward (1 - normalised entropy)",
                               lambda x: x >= 0, "non-negative"),
        "zero_idleness": Param(float, 1e-9, "idleness sum below which the prior is uniform",
                               lambda x: x >= 0, "non-negative"),
    }

    @classmethod
    def validate_params(cls, params: dict) -> dict:
        # The clip range is checked here, not in __init__, so that `patrol eval` refuses it
        # before any run starts or any output folder is made.
        out = super().validate_params(params)
        if not out["min_count"] <= out["initial_count"] <= out["max_count"]:
            from patrol_sim.policy import PolicyError

            raise PolicyError("policy 'cbls': need min_count <= initial_count <= max_count")
        return out

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        m = self.map
        self.counts = {
            (u, v): self.p.initial_count for u in range(m.num_patrol) for v in m.neighbours[u]
        }
        self._count_total = sum(self.counts.values())
        self._pending = None  # (node, candidates, normalised entropy) of the last decision

    def _learn(self, obs) -> None:
        u, cand, h_norm = self._pending
        self._pending = None
        if len(cand) < 2:
            return
        idle = obs.idleness.tolist()  # python ints: numpy scalars are slow in this small loop
        degree = [len(self.map.neighbours[c]) for c in cand]
        ratio = [obs.visit_counts[c] / d for c, d in zip(cand, degree)]
        # smallest visits/degree, ties to higher idleness; largest, ties to lower idleness
        best = min(range(len(cand)), key=lambda i: (ratio[i], -idle[cand[i]]))
        worst = max(range(len(cand)), key=lambda i: (ratio[i], -idle[cand[i]]))
        if best == worst:
            return
        reward = self.p.learning_rate * (1.0 - h_norm)
        for i, sign in ((best, 1.0), (worst, -1.0)):
            key = (u, cand[i])
            old = self.counts[key]
            new = min(self.p.max_count, max(self.p.min_count, old + sign * reward))
            self.counts[key] = new
            self._count_total += new - old

    def decide(self, obs, buffer):
        if self._pending is not None:
            self._learn(obs)
        u = obs.robot_node[self.robot_id]
        nbrs = self.map.neighbours
        cand = unclaimed(nbrs[u], buffer, self.robot_id)
        idle = obs.idleness.tolist()
        w = self.p.lookahead_weight
        scores = [(1.0 - w) * idle[c] + w * max(idle[n] for n in nbrs[c]) for c in cand]
        total = sum(scores)
        if total <= self.p.zero_idleness:
            prior = [1.0 / len(cand)] * len(cand)
        else:
            prior = [s / total for s in scores]
        post = [p * self.counts[(u, c)] / self._count_total for p, c in zip(prior, cand)]
        z = sum(post)
        post = [x / z for x in post]
        top = max(post)
        ties = [i for i, x in enumerate(post) if x >= top - 1e-12]
        pick = ties[0] if len(ties) == 1 else ties[int(self.rng.integers(len(ties)))]
        h_norm = 1.0
        if len(cand) > 1:
            h = -sum(x * math.log(x) for x in post if x > 0)
            h_norm = h / math.log(len(cand))
        self._pending = (u, cand, h_norm)
        return cand[pick]

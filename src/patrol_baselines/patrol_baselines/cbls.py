"""`cbls`: Concurrent Bayesian Learning Strategy (Portugal & Rocha, Autonomous Robots 2016).

As patrolling_sim's reference implementation intends it (DESIGN.md §6, `learning_algorithm` and
`update_likelihood_new` in its algorithms.cpp): a prior from a one-step look-ahead of *average*
idleness, a likelihood from the robot's own pseudo-counts over directed arcs, the argmax of their
product, and an online reward on arrival that favours the least visited candidate.

A node's average idleness is the mean of its intervals so far, the open one included, as the
reference's `cur_avg_idleness`: with k visits by time t (the first interval counts from t = 0)
they add up to t, so it is t / (k + 1). The look-ahead of a candidate c is 0.75 · avg(c) +
0.25 · the largest avg(n) over c's neighbours n that no other robot is heading to; as in the
reference, a dead end (one neighbour), or a candidate whose look-ahead finds only ~0, takes its
own avg alone, and the look-ahead ignores no neighbour when every candidate was claimed. Ties of
the posterior go to the nearest candidate (the reference's "choose closer vertex"), then
uniformly at random. patrolling_sim's tie test in the reward uses `||` for `&&`, which makes
visits and degree irrelevant; here ties are broken as the paper says.
"""

from __future__ import annotations

import math

from patrol_sim.policy import Param, Policy

from patrol_baselines._common import unclaimed


PRIORS = ("average", "current")


def _positive(x):
    return x > 0


class CBLSPolicy(Policy):
    name = "cbls"
    params = {
        "prior": Param(str, "average", "the idleness the prior looks ahead over: average (the "
                       "reference's) or current (each node's idleness now)",
                       lambda v: v in PRIORS, " or ".join(PRIORS)),
        "lookahead_weight": Param(float, 0.25, "weight of the best neighbour's average idleness in "
                                  "the prior (own average idleness gets 1 - this)",
                                  lambda x: 0.0 <= x <= 1.0, "in [0, 1]"),
        "initial_count": Param(float, 1.0, "initial pseudo-count of every arc", _positive, "positive"),
        "min_count": Param(float, 0.5, "lower clip of the pseudo-counts", _positive, "positive"),
        "max_count": Param(float, 2.0, "upper clip of the pseudo-counts", _positive, "positive"),
        "learning_rate": Param(float, 1.0, "scale of the reward (1 - normalised entropy)",
                               lambda x: x >= 0, "non-negative"),
        "zero_idleness": Param(float, 1e-9, "average idleness at or below which the look-ahead, "
                               "or the prior's sum, counts as 0 (the prior is then uniform)",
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
        # read once: a decision is a few microseconds, and the parameter lookups were a fifth
        self._average = self.p.prior == "average"
        self._weight, self._zero = self.p.lookahead_weight, self.p.zero_idleness
        self._rate = self.p.learning_rate
        self._clip = (self.p.min_count, self.p.max_count)
        self._degree = [len(n) for n in m.neighbours]

    def _learn(self, obs) -> None:
        u, cand, h_norm = self._pending
        self._pending = None
        if len(cand) < 2:
            return
        t, last, visits, degree = obs.t, obs.last_visit, obs.visit_counts, self._degree
        # (visits/degree, -idleness) per candidate: the least visited per arc, ties to the
        # longest waiting, is rewarded; the most visited, ties to the shortest waiting, punished
        keys = [(visits[c] / degree[c], int(last[c]) - t) for c in cand]
        best = min(range(len(cand)), key=keys.__getitem__)
        worst = max(range(len(cand)), key=keys.__getitem__)
        if best == worst:
            return
        low, high = self._clip
        reward = self._rate * (1.0 - h_norm)
        counts = self.counts
        for i, sign in ((best, 1.0), (worst, -1.0)):
            key = (u, cand[i])
            old = counts[key]
            new = min(high, max(low, old + sign * reward))
            counts[key] = new
            self._count_total += new - old

    def decide(self, obs, buffer):
        if self._pending is not None:
            self._learn(obs)
        u = obs.robot_node[self.robot_id]
        nbrs = self.map.neighbours
        cand, claimed = unclaimed(nbrs[u], buffer, self.robot_id, with_claimed=True)
        # every neighbour claimed: all are candidates, and the look-ahead skips none (the reference)
        skip = () if cand[0] in claimed else claimed
        w, zero = self._weight, self._zero
        own_weight = 1.0 - w
        scores = []
        if self._average:
            # avg = t / (visits + 1) falls as visits grow, so the largest avg around a candidate
            # is that of its least visited neighbour: compare the integer counts, divide once
            t, visits = obs.t, obs.visit_counts
            for c in cand:
                own = t / (visits[c] + 1)
                around = [visits[n] for n in nbrs[c] if n not in skip]
                if not around or len(nbrs[c]) == 1:
                    scores.append(own)
                    continue
                best = t / (min(around) + 1)
                scores.append(own if best <= zero else own_weight * own + w * best)
        else:
            idle = obs.idleness.tolist()
            for c in cand:
                best = max([idle[n] for n in nbrs[c] if n not in skip], default=0.0)
                dead_end = len(nbrs[c]) == 1
                scores.append(idle[c] if dead_end or best <= zero else own_weight * idle[c] + w * best)
        total = sum(scores)
        if total <= zero:
            prior = [1.0 / len(cand)] * len(cand)
        else:
            prior = [s / total for s in scores]
        post = [p * self.counts[(u, c)] / self._count_total for p, c in zip(prior, cand)]
        z = sum(post)
        post = [x / z for x in post]
        top = max(post)
        ties = [i for i, x in enumerate(post) if x >= top - 1e-12]
        if len(ties) > 1:  # the nearest of them, then at random
            times = [self.map.travel_time(u, cand[i]) for i in ties]
            nearest = min(times)
            ties = [i for i, w in zip(ties, times) if w == nearest]
        pick = ties[0] if len(ties) == 1 else ties[int(self.rng.integers(len(ties)))]
        h_norm = 1.0
        if len(cand) > 1:
            h = -sum(x * math.log(x) for x in post if x > 0)
            h_norm = h / math.log(len(cand))
        self._pending = (u, cand, h_norm)
        return cand[pick]

"""`softmax`: an unclaimed neighbour drawn with probability ∝ exp(I(v) / (temperature · R)).

R is the map's ideal revisit interval lap / N (`patrol_sim.tour.ideal_revisit_interval`, the
time scale gat_mat's features use), so one temperature means the same on every map and team:
at temperature 0.05 an idleness lead of 5 % of R (5.75 steps on strip with 2 robots, R = 115)
weighs e times more. Candidates are the neighbours no other robot in the action buffer is
heading to, all of them when every one is claimed (as greedy). As the temperature falls the
draw becomes greedy's argmax; as it grows, a uniform random walk over the candidates. A
one-parameter trade-off between efficiency and unpredictability to measure learned policies
against.
"""

from __future__ import annotations

import math

import numpy as np

from patrol_sim.policy import Param, Policy
from patrol_sim.tour import ideal_revisit_interval

from patrol_baselines._common import unclaimed

DEFAULT_TEMPERATURE = 0.05


def softmax_probabilities(idleness, revisit_interval: float, temperature: float) -> np.ndarray:
    """P(v) ∝ exp(I(v) / (temperature · R)) over the given idleness values (float64; the
    largest exponent is subtracted first, so any temperature > 0 stays finite)."""
    idle = np.asarray(idleness, dtype=np.float64)
    with np.errstate(over="ignore"):
        z = idle / (temperature * revisit_interval)
        if not np.isfinite(z).all():
            # a temperature so small that I / (temperature · R) overflows: its limit, the argmax
            # (ties shared evenly), from differences that are 0 at the largest and -inf elsewhere
            z = (idle - idle.max()) / temperature / revisit_interval
    e = np.exp(z - z.max())
    return e / e.sum()


class SoftmaxPolicy(Policy):
    name = "softmax"
    params = {
        "temperature": Param(float, DEFAULT_TEMPERATURE,
                             "in units of the ideal revisit interval lap / N: lower = more "
                             "efficient (greedy in the limit), higher = less predictable",
                             lambda v: v > 0 and math.isfinite(v), "a positive number"),
    }

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.revisit_interval = ideal_revisit_interval(self.map, self.num_robots)

    def probabilities(self, obs, buffer) -> tuple[list[int], np.ndarray]:
        """The candidates and the probability of each."""
        cand = unclaimed(self.map.neighbours[obs.robot_node[self.robot_id]], buffer, self.robot_id)
        idle = obs.idleness[cand]
        return cand, softmax_probabilities(idle, self.revisit_interval, self.p.temperature)

    def decide(self, obs, buffer):
        cand, probs = self.probabilities(obs, buffer)
        cum = np.cumsum(probs)
        k = int(np.searchsorted(cum, self.rng.random() * cum[-1], side="right"))
        return cand[min(k, len(cand) - 1)]

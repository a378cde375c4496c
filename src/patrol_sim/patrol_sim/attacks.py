"""Capture probabilities against an intruder who attacks one node for d steps (docs/attacks.md).

The one implementation of the attack metrics, for `patrol eval` and the metrics node alike.
Everything follows from each patrol node's visit times 0 = τ_0 < τ_1 < … < τ_k ≤ T, which are
the cumulative sums of its recorded intervals (DESIGN.md §5: the first interval counts from
t = 0, the open one at T is not recorded). An attack of duration d at v starting at step s
covers (s, s + d] and is caught iff some τ_j, j ≥ 1, lies in it.

- Random-start attacker: P_v(d) = the fraction of s ∈ {0, …, T − d} whose window is caught;
  `random` = its mean over the patrol nodes, `random_worst` = its minimum. With d > T no window
  fits in the horizon: both are None.
- Timing attacker: plan (v, k) waits until k steps have passed since v's last visit, then
  attacks. A closed interval Δ_j is an opportunity when Δ_j > k and a success when Δ_j > k + d.
  It learns on the intervals with τ_j ≤ ⌊T/2⌋ and is scored on those with τ_{j−1} ≥ ⌊T/2⌋ (an
  interval across ⌊T/2⌋ is in neither). Among the plans with k = 0 … (longest learning interval
  at v) and at least MIN_LEARNING_OPPORTUNITIES learning opportunities it picks the highest
  learning success fraction; ties go to more opportunities, then smaller k, then smaller v.
  `timing` = 1 − successes / opportunities of that plan on the scoring half; None when no plan
  qualifies or the chosen one has no scoring opportunity.

Cost: the random attacker is a sum over intervals; the timing attacker evaluates the plans
(v, k) where its counts change, all nodes at once by binary search in the sorted learning
intervals: O(n log n) per duration for n intervals, without a Python loop over nodes or waits.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from patrol_sim.integers import is_integer

MIN_LEARNING_OPPORTUNITIES = 5
ATTACK_KEYS = ("random", "random_worst", "timing")


@dataclass(frozen=True)
class TimingPlan:
    """The timing attacker's chosen plan and its counts on both halves of the run."""

    node: int
    wait: int
    learning_successes: int
    learning_opportunities: int
    scoring_successes: int
    scoring_opportunities: int


@dataclass(frozen=True)
class AttackFigures:
    """Capture probabilities against attacks of one duration (None where undefined)."""

    duration: int
    random: float | None
    random_worst: float | None
    timing: float | None
    per_node_random: tuple[float, ...] | None  # P_v(d) per patrol node
    plan: TimingPlan | None  # the timing attacker's choice (None when no plan qualifies)

    def as_dict(self) -> dict:
        return {"random": self.random, "random_worst": self.random_worst, "timing": self.timing}


# The longest attack duration: a ROS integer parameter (int64) carries it to the metrics node.
MAX_DURATION = 2**63 - 1


def duration_items(durations) -> list:
    """The given durations as a list, refusing what is not a collection of them: a bare number
    (not iterable) and a string (whose characters would pass for digits)."""
    if not isinstance(durations, (str, bytes)):
        try:
            return list(durations)
        except TypeError:
            pass
    raise ValueError(f"attack durations must be a list of integers >= 1 (got {durations!r})")


def check_durations(durations) -> list[int]:
    """Attack durations as a sorted list of distinct integers ≥ 1 (ValueError otherwise)."""
    out = []
    for d in duration_items(durations):
        if not is_integer(d) or d < 1:
            raise ValueError(f"attack durations must be integers >= 1 (got {d!r})")
        if d > MAX_DURATION:
            raise ValueError(f"attack duration {d} is over the limit of {MAX_DURATION} (2^63 - 1)")
        if int(d) in out:
            raise ValueError(f"attack duration {int(d)} given twice")
        out.append(int(d))
    if not out:
        raise ValueError("at least one attack duration is needed")
    return sorted(out)


def default_durations(ideal_interval: float) -> list[int]:
    """The default rule: d = R/2 and d = R, each rounded half up and at least 1, where R is the
    map's ideal revisit interval (`patrol_sim.tour.ideal_revisit_interval`: shared walk length
    over team size). Against the equally spaced ideal team, a random-start attack of R/2 is
    caught about half the time and one of R about always."""
    return sorted({max(1, math.floor(ideal_interval * f + 0.5)) for f in (0.5, 1.0)})


def map_default_durations(patrol_map, robots: int) -> list[int]:
    from patrol_sim.tour import ideal_revisit_interval

    return default_durations(ideal_revisit_interval(patrol_map, robots))


def _flatten(intervals, steps: int):
    """All nodes' intervals as flat arrays: interval, node, visit time at its end."""
    if not is_integer(steps) or steps < 1:
        raise ValueError(f"steps must be a positive integer (got {steps!r})")
    shape = "intervals must be one list of positive integers per patrol node"
    try:
        m = len(intervals)
        lens = np.fromiter((len(iv) for iv in intervals), dtype=np.int64, count=m)
        flat = np.array(list(itertools.chain.from_iterable(intervals)))
    except (TypeError, ValueError):  # a node's entry is no list, or the lists nest unevenly
        raise ValueError(shape) from None
    if m < 1:
        raise ValueError("no patrol nodes")
    if flat.ndim != 1:  # a node's list holds lists
        raise ValueError(shape)
    if flat.size and (flat.dtype.kind not in "iu" or flat.min() < 1):
        raise ValueError("intervals must be positive integers")
    if flat.size and int(flat.max()) > steps:
        # checked before the int64 cast, which would wrap a uint64 beyond 2^63 - 1 to < 0
        v = int(np.repeat(np.arange(m), lens)[np.argmax(flat)])
        raise ValueError(f"node {v} has an interval of {int(flat.max())}, past the horizon {steps}")
    flat = flat.astype(np.int64)
    node = np.repeat(np.arange(m), lens)
    first = np.concatenate([[0], np.cumsum(lens)[:-1]])
    csum = np.cumsum(flat)
    before = np.concatenate([[0], csum])[first]  # everything of the nodes before this one
    end = csum - np.repeat(before, lens)          # τ_j: the node's own running sum
    last = np.zeros(m, dtype=np.int64)  # τ_k per node (0 when never visited)
    has = lens > 0
    last[has] = end[first[has] + lens[has] - 1]
    if last.max() > steps:
        v = int(np.argmax(last))
        raise ValueError(f"node {v}'s intervals add up to {int(last[v])}, past the horizon {steps}")
    return m, flat, node, end, last


def _random_capture(m, flat, node, last, steps: int, d: int) -> np.ndarray | None:
    """P_v(d) for every node. Window (s, s + d] escapes iff s ≥ τ_{j−1} and s + d < τ_j for
    consecutive visits, or s ≥ τ_k and s ≤ T − d after the last one: a gap g leaves max(0, g − d)
    escaping starts, the final one counting T + 1 − τ_k."""
    windows = steps - d + 1
    if windows < 1:
        return None
    escaped = np.bincount(node, weights=np.maximum(flat - d, 0), minlength=m).astype(np.int64)
    escaped += np.maximum(steps + 1 - last - d, 0)
    return (windows - escaped) / windows  # caught / windows, one correctly rounded division


def _choose_plan(m, flat, node, learn, d: int):
    """The timing attacker's plan from the learning intervals: (v, k, successes, opportunities)
    or None. opportunities(v, k) = #{Δ > k} changes only where k passes a Δ, successes
    #{Δ > k + d} only where k passes Δ − d; between those points both are constant and the tie
    rule prefers the smallest k, so the candidates k = 0, Δ_i, Δ_i − d (≥ 0) of each node decide
    exactly what every k = 0 … (longest learning interval) would."""
    lf, ln = flat[learn], node[learn]
    if lf.size == 0:
        return None
    block = int(lf.max()) + d + 2  # node v's keys lie in [v·block, (v+1)·block)
    keys = np.sort(ln * block + lf)
    block_end = np.searchsorted(keys, (np.arange(m) + 1) * block)
    present = np.unique(ln)
    cand = np.concatenate([ln * block + lf, ln * block + (lf - d), present * block])
    cand = np.unique(cand[np.concatenate([np.ones(lf.size, bool), lf >= d,
                                          np.ones(present.size, bool)])])
    cv, ck = cand // block, cand % block
    end = block_end[cv]
    opps = end - np.searchsorted(keys, cand, side="right")
    succ = end - np.searchsorted(keys, cand + d, side="right")
    ok = opps >= MIN_LEARNING_OPPORTUNITIES
    if not ok.any():
        return None
    cv, ck, opps, succ = cv[ok], ck[ok], opps[ok], succ[ok]
    # succ / opps in floating point orders the fractions exactly: equal fractions are the same
    # correctly rounded double, and distinct ones with denominators ≤ T differ by ≥ 1/T², far
    # above the rounding error.
    frac = succ / opps
    best = frac == frac.max()
    best &= opps == opps[best].max()
    idx = np.flatnonzero(best)
    i = idx[np.lexsort((cv[idx], ck[idx]))[0]]  # smallest k, then smallest v
    return int(cv[i]), int(ck[i]), int(succ[i]), int(opps[i])


def attack_figures(intervals, steps: int, durations) -> dict[int, AttackFigures]:
    """Both attackers' capture probabilities for each duration, from per-node interval lists
    (as in `runs.jsonl`) and the horizon T."""
    durations = check_durations(durations)
    m, flat, node, end, last = _flatten(intervals, steps)
    half = steps // 2
    learn = end <= half            # the interval ends in the first half
    score = end - flat >= half     # it starts in the second half
    sf, sn = flat[score], node[score]
    out = {}
    for d in durations:
        p = _random_capture(m, flat, node, last, steps, d)
        # Every interval is at most T, so each d > T plans and scores as T + 1 does; the int64
        # keys of the plan search would overflow on a far larger d.
        d_plan = min(d, steps + 1)
        chosen = _choose_plan(m, flat, node, learn, d_plan)
        plan, timing = None, None
        if chosen is not None:
            v, k, ls, lo = chosen
            at_v = sf[sn == v]
            so, ss = int(np.sum(at_v > k)), int(np.sum(at_v > k + d_plan))
            plan = TimingPlan(v, k, ls, lo, ss, so)
            timing = (so - ss) / so if so else None  # 1 − ss/so, rounded once
        out[d] = AttackFigures(
            duration=d,
            random=None if p is None else float(p.mean()),
            random_worst=None if p is None else float(p.min()),
            timing=timing,
            per_node_random=None if p is None else tuple(float(x) for x in p),
            plan=plan,
        )
    return out


def attacks_record(intervals, steps: int, durations) -> dict:
    """The `attacks` value of a runs.jsonl line: {"20": {"random", "random_worst", "timing"}}."""
    return {str(d): f.as_dict() for d, f in attack_figures(intervals, steps, durations).items()}

"""Patrol metrics (DESIGN.md §5): the one implementation used by the engine, the evaluation and
the metrics node.

Everything follows from the visits. Between two visits of a node at times a and a + Δ its
idleness after step 4 runs 1, 2, …, Δ−1, 0, so a recorded interval Δ adds Δ(Δ−1)/2 to
Σ_t IGI(t)·M; the open interval of length L at T adds L(L+1)/2. That closed form lets the
engine skip the steps where nothing happens and still give the exact AGI.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from patrol_sim.integers import is_integer

DEFAULT_ENTROPY_BIN = 10


@dataclass(frozen=True)
class Metrics:
    steps: int
    agi: float
    entropy: float
    worst_idleness: int
    mean_interval: float | None
    visits_per_node: list[int]

    def as_dict(self) -> dict:
        return {
            "agi": self.agi,
            "entropy": self.entropy,
            "worst_idleness": self.worst_idleness,
            "mean_interval": self.mean_interval,
            "visits_per_node": self.visits_per_node,
        }


def node_entropy(intervals, bin_width: int = DEFAULT_ENTROPY_BIN) -> float:
    """H(v) = −Σ_b p_b ln p_b over bins ⌊Δ / bin_width⌋; 0 with fewer than two intervals."""
    if len(intervals) < 2:
        return 0.0
    counts = Counter(d // bin_width for d in intervals)
    return _entropy_of_counts(counts.values(), len(intervals))


def _entropy_of_counts(counts, total: int) -> float:
    h = 0.0
    for c in counts:
        p = c / total
        h -= p * math.log(p)
    return h + 0.0  # no -0.0


def check_bin_width(bin_width) -> int:
    if not is_integer(bin_width) or bin_width < 1:
        raise ValueError(f"entropy bin width must be a positive integer (got {bin_width!r})")
    return int(bin_width)


class IdlenessTracker:
    """Visits of M patrol nodes and the metrics they imply at any time t.

    `visit(v, t)` records a visit (one per node and step, however many robots arrive); the
    running sums make `metrics(t)` cost O(M + bins), so a live metrics stream is cheap.
    """

    def __init__(self, num_nodes: int, bin_width: int = DEFAULT_ENTROPY_BIN):
        self.num_nodes = num_nodes
        self.bin_width = check_bin_width(bin_width)
        self.last_visit = np.zeros(num_nodes, dtype=np.int64)
        self._last = [0] * num_nodes  # python ints: the hot path avoids numpy scalars
        self.intervals: list[list[int]] = [[] for _ in range(num_nodes)]
        self._bins: list[Counter] = [Counter() for _ in range(num_nodes)]
        self._completed_area = 0  # Σ Δ(Δ−1)/2 over recorded intervals
        self._max_interval = 0
        self.t = 0

    def visit(self, v: int, t: int) -> int:
        """Record a visit of node v at time t ≥ 1; returns the interval. Repeated calls for the
        same node and step are one visit."""
        last = self._last[v]
        if t == last and t > 0:
            return 0
        if t <= last:
            raise ValueError(f"visit of node {v} at t={t} is not after its last visit {last}")
        d = t - last
        self._last[v] = t
        self.last_visit[v] = t
        self.intervals[v].append(d)
        self._bins[v][d // self.bin_width] += 1
        self._completed_area += d * (d - 1) // 2
        if d > self._max_interval:
            self._max_interval = d
        if t > self.t:
            self.t = t
        return d

    def node_entropy(self, v: int) -> float:
        """H(v) of the intervals recorded so far (the term of node v in H_G)."""
        n = len(self.intervals[v])
        return _entropy_of_counts(self._bins[v].values(), n) if n >= 2 else 0.0

    def idleness(self, t: int) -> np.ndarray:
        return t - self.last_visit

    def igi(self, t: int) -> float:
        return float(np.mean(t - self.last_visit))

    def metrics(self, t: int) -> Metrics:
        """Metrics of the run over (0, t] (t at or after the last recorded visit)."""
        if t < self.t:
            raise ValueError(f"metrics at t={t} before the last recorded visit t={self.t}")
        open_idle = t - self.last_visit
        open_area = int(np.sum(open_idle * (open_idle + 1) // 2))
        agi = (self._completed_area + open_area) / (self.num_nodes * t) if t > 0 else 0.0
        entropy = 0.0
        for v in range(self.num_nodes):
            entropy += self.node_entropy(v)
        worst = max(self._max_interval, int(open_idle.max()) if self.num_nodes else 0)
        total = sum(len(iv) for iv in self.intervals)
        mean_interval = (
            sum(sum(iv) for iv in self.intervals) / total if total else None
        )
        return Metrics(
            steps=t,
            agi=agi,
            entropy=entropy,
            worst_idleness=worst,
            mean_interval=mean_interval,
            visits_per_node=[len(iv) for iv in self.intervals],
        )


def metrics_from_intervals(intervals, steps: int, bin_width: int = DEFAULT_ENTROPY_BIN) -> Metrics:
    """Metrics of a finished run from its per-node interval lists (as in `runs.jsonl`)."""
    if not is_integer(steps) or steps < 1:
        raise ValueError(f"steps must be a positive integer (got {steps!r})")
    if not intervals:
        raise ValueError("no patrol nodes")
    if any(not is_integer(d) or d < 1
           for ivs in intervals for d in ivs):
        raise ValueError("intervals must be positive integers")
    tracker = IdlenessTracker(len(intervals), bin_width)
    for v, ivs in enumerate(intervals):
        t = 0
        for d in ivs:
            t += d
            tracker.visit(v, t)
    return tracker.metrics(steps)

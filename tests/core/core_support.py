"""Helpers of the core tests: small maps, scripted/recording policies and a naive reference
simulator that follows DESIGN.md §4 and §5 literally (every step, every node).

The reference is deliberately slow and simple: it shares no code with the engine or the metrics
module. The only things it borrows are the *sources of randomness* (start nodes, decision order
and per-robot policy streams come from the seed as DESIGN.md §4 says; which generator draws them
is an implementation choice the reference must match to compare trajectories).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path
from dataclasses import dataclass, field

import numpy as np

from patrol_sim.maps import map_from_dict
from patrol_sim.policy import Observation, Policy


PATROL = Path(sys.executable).parent / "patrol"  # the venv's installed console script


def run_patrol(*args, cwd=None, timeout=120):
    """Run the installed `patrol` command in a real subprocess."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return subprocess.run([str(PATROL), *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def path_map(lengths, name="path"):
    """Patrol nodes 0..k on a line, edge i joins i and i+1 with lengths[i]."""
    nodes = {i: [float(i), 0.0] for i in range(len(lengths) + 1)}
    edges = [[i, i + 1, w] for i, w in enumerate(lengths)]
    return map_from_dict({"name": name, "nodes": nodes, "edges": edges})


def ring_map(lengths, name="ring"):
    n = len(lengths)
    nodes = {i: [math.cos(2 * math.pi * i / n), math.sin(2 * math.pi * i / n)] for i in range(n)}
    edges = [[i, (i + 1) % n, w] for i, w in enumerate(lengths)]
    return map_from_dict({"name": name, "nodes": nodes, "edges": edges})


class ScriptPolicy(Policy):
    """Goes to the targets of a fixed script, one per decision, and records what it saw."""

    name = "script"
    params = {}

    def __init__(self, patrol_map, robot_id, num_robots, rng, script=()):
        super().__init__(patrol_map, robot_id, num_robots, rng)
        self.script = list(script)
        self.seen = []  # (t, robot_node, buffer copy) per decision

    def decide(self, obs, buffer):
        self.seen.append((obs.t, obs.robot_node[self.robot_id], list(buffer)))
        return self.script[len(self.seen) - 1]


def scripted(patrol_map, scripts):
    n = len(scripts)
    return [ScriptPolicy(patrol_map, r, n, np.random.default_rng(0), script=s)
            for r, s in enumerate(scripts)]


class Recorder(Policy):
    """Wraps another policy instance; logs (t, robot, buffer) of every call in a shared list."""

    name = "recorder"
    params = {}

    def __init__(self, inner: Policy, log: list):
        self.inner = inner
        self.robot_id = inner.robot_id
        self.map = inner.map
        self.log = log

    def decide(self, obs, buffer):
        target = self.inner.decide(obs, buffer)
        self.log.append((obs.t, self.robot_id, list(buffer), target))
        return target


# -- naive reference simulator ------------------------------------------------------------------
@dataclass
class NaiveResult:
    intervals: list
    agi: float
    entropy: float
    worst_idleness: int
    mean_interval: float | None
    visits_per_node: list
    visits: list = field(default_factory=list)
    decisions: int = 0


def naive_entropy(intervals, bin_width):
    total = 0.0
    for ivs in intervals:
        if len(ivs) < 2:
            continue
        counts = Counter(d // bin_width for d in ivs)
        total += -sum((c / len(ivs)) * math.log(c / len(ivs)) for c in counts.values())
    return total


def naive_run(m, policies, steps, start_nodes, order_fn, bin_width=10) -> NaiveResult:
    """Step t-1 -> t exactly as DESIGN.md §4 lists it. `order_fn(deciding)` arranges a round's
    deciding robots (sorted ids, or the seed's permutation)."""
    M, N = m.num_patrol, len(policies)
    idle = [0] * M                 # I(v)
    intervals = [[] for _ in range(M)]
    node = list(start_nodes)
    target = [-1] * N
    remaining = [0] * N
    visit_counts = [0] * M
    igi = []
    worst = 0
    visits = []
    decisions = 0

    def travel(u, v):
        # the action graph by brute force: the length list the map publishes for u
        k = m.neighbours[u].index(v)  # ValueError: not a neighbour
        return m.travel[u][k]

    def decision_round(t, deciding):
        nonlocal decisions
        obs = Observation.from_idleness(t, idle, node, target, remaining, visit_counts, m)
        buffer = [(r, target[r]) for r in range(N) if target[r] >= 0]
        for r in order_fn(deciding):
            g = int(policies[r].decide(obs, list(buffer)))
            remaining[r] = travel(node[r], g)
            target[r] = g
            buffer.append((r, g))
            decisions += 1

    decision_round(0, list(range(N)))
    for t in range(1, steps + 1):
        # 1. robots advance; those whose remaining time reaches 0 arrive
        arrived = []
        for r in range(N):
            if target[r] >= 0:
                remaining[r] -= 1
                if remaining[r] == 0:
                    node[r] = target[r]
                    target[r] = -1
                    arrived.append(r)
                    visits.append([t, r, node[r]])
        # 2. every idleness grows
        for v in range(M):
            idle[v] += 1
            worst = max(worst, idle[v])
        # 3. nodes with arrivals: record the interval, reset
        for v in sorted({node[r] for r in arrived}):
            intervals[v].append(idle[v])
            idle[v] = 0
            visit_counts[v] += 1
        # 4. IGI
        igi.append(sum(idle) / M)
        # 5. the arrived robots decide (not at T: those moves would never happen)
        if arrived and t < steps:
            decision_round(t, arrived)
    all_iv = [d for ivs in intervals for d in ivs]
    return NaiveResult(
        intervals=intervals,
        agi=sum(igi) / steps,
        entropy=naive_entropy(intervals, bin_width),
        worst_idleness=worst,
        mean_interval=(sum(all_iv) / len(all_iv)) if all_iv else None,
        visits_per_node=[len(iv) for iv in intervals],
        visits=visits,
        decisions=decisions,
    )

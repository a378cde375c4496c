"""Learning rewards computed from the engine's jumps: the one implementation shared by the
gat_mat trainer (patrol_policy.vec_env) and the PettingZoo environment (patrol_env).

The semi-MDP reward of a robot is the discounted sum of r(t) = -IGI(t) over the steps between
two of its decisions; the engine jumps over quiet steps, so each jump's sum is taken in closed
form. The optional H_G reward credits each visit's change of its node's entropy term H(v)
(`IdlenessTracker.node_entropy`, the metrics module's own term) to the robots that made it.
"""

from __future__ import annotations

import numpy as np


def discounted_igi_sum(idle_before: np.ndarray, idle_after: np.ndarray, delta: int,
                       gamma: float) -> float:
    """Σ_{k=1..Δ} γ^{k-1} IGI(t0 + k) for a jump of Δ steps with no visit before its last step,
    from the idleness vectors before the jump and at its end (after the resets)."""
    return discounted_igi_sum_of_totals(float(idle_before.sum()), float(idle_after.sum()),
                                        idle_before.shape[0], delta, gamma)


def discounted_igi_sum_of_totals(total_before: float, total_after: float, num_nodes: int,
                                 delta: int, gamma: float) -> float:
    """The same from the idleness totals Σ_v I(v) before and after the jump.

    With a = mean idleness at t0, IGI(t0 + k) = a + k for k < Δ; at the last step the visited
    nodes drop from I0 + Δ to 0, which the total after the resets shows:
    IGI(t0 + Δ) = a + Δ - reset, reset = (Σ(I0 + Δ) - Σ I1) / M.
    """
    M = num_nodes
    a = total_before / M
    reset = (total_before + M * delta - total_after) / M
    if gamma == 1.0:
        s0, s1 = float(delta), delta * (delta + 1) / 2.0
    else:
        gd = gamma ** delta
        s0 = (1.0 - gd) / (1.0 - gamma)
        s1 = (1.0 - (delta + 1) * gd + delta * gd * gamma) / (1.0 - gamma) ** 2
    return a * s0 + s1 - gamma ** (delta - 1) * reset


def visited_nodes(engine, arrived) -> dict[int, list[int]]:
    """The nodes visited at the engine's current step -> the robots that arrived there (one
    visit per node and step, however many robots arrive)."""
    by_node: dict[int, list[int]] = {}
    for r in arrived:
        v = int(engine.robot_node[r])
        if engine.tracker.last_visit[v] == engine.t:
            by_node.setdefault(v, []).append(int(r))
    return by_node


def entropy_gains(engine, arrived, node_h: np.ndarray, scale: float) -> dict[int, float]:
    """robot -> scale · ΔH(v) for the visits of this step (robots arriving together share it);
    `node_h` holds H(v) as of the previous visits and is brought up to date. Over an episode the
    gains add up to scale · H_G."""
    gains: dict[int, float] = {}
    for v, robots in visited_nodes(engine, arrived).items():
        h = engine.tracker.node_entropy(v)
        gain = (h - node_h[v]) * scale / len(robots)
        node_h[v] = h
        for r in robots:
            gains[r] = gain
    return gains

"""How much H_G can any policy reach on a map whose action edges all have one length?

Used for the grid target of the learned strategy (docs/experiments.md, "Why grid is hard"): it
estimates the largest mean H_G that *any* policy can reach at a given mean AGI, from three facts
of the semantics (DESIGN.md §4–5):

1. With every action edge L steps long and every robot deciding at t = 0, robots arrive only at
   t = L, 2L, ...: the team makes at most N·⌊T/L⌋ visits, every interval is a multiple of L,
   and n = N·⌊T/L⌋ / M visits per node on average.
2. IGI is taken after the reset, so a node's interval Δ adds Δ(Δ−1)/2 to Σ_t I(v):
   AGI ≥ (1/(M·T)) Σ_v Σ_i Δ_i(Δ_i − 1)/2. With n intervals summing to about T at a node, this
   fixes the node's second moment E[Δ²] for a given AGI.
3. On a bipartite graph (grid) a robot alternates colours at every arrival. If every robot
   started on one colour, a node is only visited at even or only at odd multiples of L, so every
   interval (bar the first) is an even multiple of L.

Given the mean and second moment of Δ, the entropy of Δ is at most that of the maximum-entropy
distribution on the allowed multiples of L, p_k ∝ exp(a·k + b·k²), and the entropy of Δ's
10-step bins is at most the entropy of Δ. The script spreads the AGI budget over the nodes
equally (spreading it unequally or giving nodes unequal visit rates scored lower in every split
tried) and over the two kinds of start (one colour or two) as well as possible, and prints the
resulting ceiling on mean H_G. It is an estimate, not a proof: the per-node visit counts are
taken equal and the graph's own constraints on where robots can be are ignored, so a real
policy stays below it.

    python experiments/entropy_limit.py --map grid --robots 3 --steps 5000 --agi 43.49
"""

from __future__ import annotations

import networkx as nx
import numpy as np

from patrol_sim.cli import CLIError, Parser, run_reporting
from patrol_sim.commands import load_team_map, positive_int
from patrol_sim.engine import Engine

from patrol_policy.commands import positive_float


def max_entropy(mean: float, second: float, support: np.ndarray) -> float:
    """Largest entropy (nats) of a distribution on `support` with the given first two moments."""
    p = max_entropy_distribution(mean, second, support)
    nz = p[p > 0]
    return float(-(nz * np.log(nz)).sum())


def max_entropy_distribution(mean: float, second: float, support: np.ndarray) -> np.ndarray:
    """p on `support` with the given first two moments and the largest entropy, p ∝ exp(a·x + b·x²).

    θ = (a, b) minimises the convex dual log Σ exp(θ·φ(x)) − θ·(mean, second); Newton's steps
    are halved until the dual falls, so they converge from any start."""
    x = support / mean  # scaled so that Newton's steps are well conditioned
    feats = np.stack([x, x ** 2])
    target = np.array([1.0, second / mean ** 2])

    def dual(theta):
        s = theta @ feats
        top = s.max()
        return top + np.log(np.exp(s - top).sum()) - theta @ target, s

    # Start from the Gaussian with these moments, ln p = (x − 1)² / (−2 var): from zero, a narrow
    # distribution (a spread of a few percent) takes many steps to reach.
    var = target[1] - 1.0
    theta = np.array([1.0 / var, -0.5 / var]) if var > 0 else np.zeros(2)
    value, s = dual(theta)
    for _ in range(200):
        p = np.exp(s - s.max())
        p /= p.sum()
        moments = feats @ p
        grad = moments - target
        if np.abs(grad).max() < 1e-10:
            return p
        cov = (feats * p) @ feats.T - np.outer(moments, moments)
        step = np.linalg.solve(cov + 1e-12 * np.eye(2), grad)
        for _ in range(60):
            new_value, new_s = dual(theta - step)
            if new_value <= value + 1e-12:  # near the optimum the dual moves less than rounding
                break
            step = step / 2
        theta, value, s = theta - step, new_value, new_s
    raise ValueError(f"no distribution on the support has mean {mean} and E[Δ²] {second}")


def node_entropy_limit(agi: float, interval_mean: float, visits: float, steps: int,
                       support: np.ndarray) -> float:
    second = 2.0 * steps * agi / visits + interval_mean  # from AGI = n·(E[Δ²] − E[Δ]) / (2T)
    if second <= interval_mean ** 2:
        return 0.0
    return max_entropy(interval_mean, second, support)


def main() -> int:
    ap = Parser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", default="grid", help="bundled map name or a .yaml/.graph path")
    ap.add_argument("--robots", type=positive_int, default=3)
    ap.add_argument("--steps", type=positive_int, default=5000)
    ap.add_argument("--agi", type=positive_float, nargs="+", default=[43.49])
    ap.add_argument("--seeds", type=positive_int, default=50, help="reproduce seeds 0..seeds-1")
    args = ap.parse_args()

    m = load_team_map(args)
    lengths = {e.length for e in m.action_edges.values()}
    if len(lengths) != 1:
        raise CLIError(f"map '{args.map}' has action edges of {len(lengths)} lengths")
    (L,) = lengths
    M, N, T = m.num_patrol, args.robots, args.steps
    if T < L:  # no robot arrives anywhere: no intervals to bound
        raise CLIError(f"--steps {T} is shorter than the map's edges ({L} steps)")
    visits = N * (T // L) / M
    interval_mean = T / visits
    graph = nx.Graph([(u, v) for (u, v) in m.action_edges])
    colour = nx.bipartite.color(graph) if nx.is_bipartite(graph) else None
    one_colour = 0
    if colour is not None:
        for seed in range(args.seeds):
            starts = Engine(m, N, seed=seed, steps=T).start_nodes
            one_colour += len({colour[s] for s in starts}) == 1
    k = np.arange(1, 40 * int(np.ceil(interval_mean / L)))
    all_k, even_k = L * k, L * k[k % 2 == 0]
    print(f"{args.map}: M={M}, N={N}, T={T}, edges {L} steps, {visits:.1f} visits per node, "
          f"mean interval {interval_mean:.2f}; one-colour starts in seeds 0..{args.seeds - 1}: "
          f"{one_colour}")
    share = one_colour / args.seeds
    for agi in args.agi:
        best = (-1.0, None)
        # AGI budget of one-colour runs, a; the others get what keeps the mean at `agi`.
        lowest = interval_mean / 2
        for a in np.linspace(lowest, agi if share == 0 else min(2 * agi, (agi - (1 - share) * lowest) / share), 400):
            b = (agi - share * a) / (1 - share) if share < 1 else agi
            if b < lowest or (share > 0 and a < lowest):
                continue
            h = share * node_entropy_limit(a, interval_mean, visits, T, even_k) if share else 0.0
            h += (1 - share) * node_entropy_limit(b, interval_mean, visits, T, all_k)
            if h > best[0]:
                best = (h, (a, b))
        if best[1] is None:  # every split leaves a part below the least AGI of these visits
            print(f"  mean AGI {agi:.2f}: below the least these visits allow ({lowest:.2f})")
            continue
        h, (a, b) = best
        print(f"  mean AGI {agi:.2f}: H_G at most {M * h:.1f} "
              f"(one-colour runs at AGI {a:.2f}, the others at {b:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_reporting(main, "entropy_limit.py"))

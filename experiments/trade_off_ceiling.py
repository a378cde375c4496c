"""The most H_G any policy could reach at a given AGI, if it visited every node as often as given runs do.

For the cumberland / 4 fine-tuning target (docs/experiments.md): does a point with less AGI than
greedy's and more H_G than cbls's exist at all? This script turns DESIGN.md §5 and the map's
dead ends into a ceiling, in the manner of entropy_limit.py but for maps whose edges have many
lengths:

1. An interval Δ adds Δ(Δ − 1)/2 to Σ_t I(v), so with n_v intervals at node v
   AGI ≈ (1/M) Σ_v n_v (E[Δ_v²] − E[Δ_v]) / (2T) (the open interval at T is left out; the
   script measures how much of each policy's AGI that leaves out, and adds it back).
2. A dead end d (a patrol node with one neighbour c, e steps away) is left the way it was
   entered: every visit of d ends an interval of c of at most 2e steps (shorter when another
   robot passes c meanwhile, and then its visit ends one too). Those forced intervals are
   fixed. For the ceiling they are taken 2e long in the AGI (which leaves the other intervals
   the least time to cover, so the most room to vary) and spread evenly over the bins 0 … ⌊2e/10⌋
   in the entropy.
3. Taking n_v, the dead ends' visits and the mean interval from the runs, the AGI fixes a
   weighted sum of the second moments of the free intervals (the others), and node v's term of
   H_G is at most H(f) + f·H(forced) + (1 − f)·H*_v (grouping; f the forced share), H*_v the
   10-step-bin entropy of the maximum-entropy distribution on the integers 1, 2, … with the free
   intervals' mean and second moment.
4. Maximising Σ_v of that under the AGI is separable: for a multiplier λ every node takes the
   second moment that maximises its term − λ · its AGI; sweeping λ traces the ceiling.

H_G is a plug-in estimate from n_v intervals per node, which falls short of the entropy of the
distribution they come from by about (K − 1) / (2 n_v), K the bins they fill (Miller–Madow). The
script prints the ceiling with that shortfall too: what independent draws from the best
distributions would score. Only a policy that fills each node's bins evenly on purpose gets more.

It is an estimate, not a proof: the visit counts are the runs' own (a policy that visited some
nodes more often and others less would have another ceiling), and every coupling of the nodes
but the dead ends' (a late robot is late at its next node too) is ignored, so a real policy
stays below it.

    python experiments/trade_off_ceiling.py --map-file cumberland.graph runs.jsonl --agi 42.12
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import parsed_items, positive_int
from patrol_sim.metrics import DEFAULT_ENTROPY_BIN

from patrol_policy.commands import positive_float

from colour_split import add_map_files, label, map_loader
from entropy_limit import max_entropy_distribution
from script_support import read_run_lines

SPREADS = np.concatenate([[0.0], np.geomspace(0.02, 0.95, 48)])  # σ / mean; above 1 no maximum on 1, 2, …


def entropy_of(q: np.ndarray) -> float:
    q = q[q > 1e-15]
    return float(-(q * np.log(q)).sum())


def node_ceiling(n: float, mean: float, forced: dict[int, float], bin_width: int):
    """One node with n intervals of mean `mean`, of which forced[length] are forced to that
    length: (AGI sums Σ Δ(Δ − 1) / 2 per run, entropy ceiling, the same less the plug-in
    shortfall of n draws), one entry per spread of the free intervals."""
    k = sum(forced.values())
    forced_sum = sum(length * c for length, c in forced.items())
    forced_cost = sum(length * (length - 1) / 2 * c for length, c in forced.items())
    free = n - k
    forced_bins = max(forced) // bin_width + 1 if forced else 1
    q_forced = np.full(forced_bins, 1.0 / forced_bins)
    if free < 1 or n * mean - forced_sum < free:  # every interval is forced (or nearly)
        return np.array([forced_cost]), np.array([entropy_of(q_forced)]), np.array([entropy_of(q_forced)])
    free_mean = (n * mean - forced_sum) / free
    f = k / n
    support = np.arange(1, int(np.ceil(free_mean * (1 + 12 * SPREADS[-1]))) + 1, dtype=float)
    bins = (support // bin_width).astype(int)
    frac = free_mean - np.floor(free_mean)
    costs, entropy, sampled = [], [], []
    for spread in SPREADS:
        if 0.0 < (spread * free_mean) ** 2 <= frac * (1 - frac) + 1e-9:
            continue  # narrower than any distribution on the integers with this mean
        second = free_mean ** 2 * (1 + spread ** 2)
        if spread == 0.0:
            q_free = np.zeros(int(free_mean) // bin_width + 1)
            q_free[-1] = 1.0
        else:
            q_free = np.bincount(bins, weights=max_entropy_distribution(free_mean, second, support))
        h = (entropy_of(np.array([f, 1 - f])) + f * entropy_of(q_forced) + (1 - f) * entropy_of(q_free))
        width = max(len(q_forced), len(q_free))
        q_mix = f * np.pad(q_forced, (0, width - len(q_forced))) + (1 - f) * np.pad(q_free, (0, width - len(q_free)))
        filled = float((1 - np.clip(1 - q_mix, 0, 1) ** n).sum())  # expected bins that n draws fill
        costs.append(forced_cost + free * (second - free_mean) / 2)
        entropy.append(h)
        sampled.append(max(0.0, h - (filled - 1) / (2 * n)))
    return np.array(costs), np.array(entropy), np.array(sampled)


def ceiling(nodes, M: int, steps: int):
    """(AGI from the intervals, ceiling H_G, ceiling H_G less the plug-in shortfall) along the
    trade-off, lowest AGI first, for the nodes' node_ceiling tables."""
    scale = 1.0 / (M * steps)
    points = []
    for lam in np.geomspace(1e-4, 1e4, 600):
        agi = h = hs = 0.0
        for costs, entropy, sampled in nodes:
            i = int(np.argmax(entropy - lam * scale * costs))
            agi += scale * costs[i]
            h += entropy[i]
            hs += sampled[i]
        points.append((agi, h, hs))
    points.sort()
    agi, h, hs = (np.array(x) for x in zip(*points))
    return agi, np.maximum.accumulate(h), np.maximum.accumulate(hs)


def dead_ends(m) -> dict[int, list[int]]:
    """c -> the dead ends (patrol nodes with one neighbour) whose neighbour is c."""
    out: dict[int, list[int]] = defaultdict(list)
    for d, nbrs in enumerate(m.neighbours):
        if len(nbrs) == 1:
            out[nbrs[0]].append(d)
    return out


def node_tables(m, runs: list[dict], bin_width: int):
    """Every node's node_ceiling table from the runs' visit counts and mean intervals, and the
    mean share of intervals the dead ends force."""
    counts = np.array([[len(iv) for iv in r["intervals"]] for r in runs], dtype=float).mean(axis=0)
    means = [float(np.mean([d for r in runs for d in r["intervals"][v]])) for v in range(m.num_patrol)]
    ends = dead_ends(m)
    tables, forced_total = [], 0.0
    for v in range(m.num_patrol):
        forced: dict[int, float] = defaultdict(float)
        for d in ends.get(v, []):
            forced[2 * m.travel[d][0]] += counts[d]
        forced_total += sum(forced.values())
        tables.append(node_ceiling(counts[v], means[v], dict(forced), bin_width))
    return tables, forced_total / counts.sum()


def interval_agi(intervals: list[list[int]], steps: int) -> float:
    return sum(d * (d - 1) / 2 for iv in intervals for d in iv) / (len(intervals) * steps)


def main() -> int:
    ap = Parser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="runs.jsonl files with per-run intervals")
    ap.add_argument("--agi", type=parsed_items(positive_float), default=[],
                    help="also print the ceiling at these mean AGI values, e.g. 42.12,45")
    ap.add_argument("--bin", type=positive_int, default=DEFAULT_ENTROPY_BIN,
                    help="entropy bin width")
    add_map_files(ap)
    args = ap.parse_args()
    load = map_loader(args.map_file)
    groups: dict[tuple[str, int, int], list[dict]] = defaultdict(list)
    for path in args.runs:
        for run in read_run_lines(path, ("intervals", "map", "robots", "steps", "policy", "agi",
                                         "entropy")):
            groups[(run["map"], run["robots"], run["steps"], label(run))].append(run)
    print("| map / N | policy | runs | AGI | H_G | AGI left out (open intervals) | forced share "
          "| ceiling at its AGI (less the shortfall) | "
          + " | ".join(f"ceiling at AGI {a:g}" for a in args.agi) + " |")
    print("|---" * (8 + len(args.agi)) + "|")
    for (name, robots, steps, policy), runs in groups.items():
        m = load(name)
        tables, forced_share = node_tables(m, runs, args.bin)
        agi = float(np.mean([r["agi"] for r in runs]))
        entropy = float(np.mean([r["entropy"] for r in runs]))
        left_out = agi - float(np.mean([interval_agi(r["intervals"], steps) for r in runs]))
        curve_agi, curve_h, curve_hs = ceiling(tables, m.num_patrol, steps)
        curve_agi = curve_agi + left_out

        def at(a: float) -> str:
            if a < curve_agi[0]:
                return f"none below {curve_agi[0]:.2f}"
            return f"{np.interp(a, curve_agi, curve_h):.1f} ({np.interp(a, curve_agi, curve_hs):.1f})"

        print(f"| {name} / {robots} | {policy} | {len(runs)} | {agi:.2f} | {entropy:.2f} | "
              f"{left_out:.2f} | {forced_share:.3f} | {at(agi)} | " + " | ".join(at(a) for a in args.agi) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_reporting(main, "trade_off_ceiling.py"))

"""Where a policy's AGI goes: how often it visits each node, and how evenly.

A node v whose intervals have mean μ(v) and variance σ(v)² spends on average
(μ(v) + σ(v)² / μ(v)) / 2 steps idle (time-weighted: a long interval counts for as long as it
lasts), so over the nodes AGI splits (up to the first and the open last interval of each node and
half a step of discrete time) into

- the rate term, the mean over nodes of μ(v) / 2: how often each node is visited;
- the spread term, the mean of σ(v)² / (2 μ(v)): what varied intervals cost (and what H_G
  needs: a node's entropy grows with ln σ(v)).

For a fixed number of visits (on grid N · ⌊T / 9⌋, whatever the policy does) the rate term is
smallest when every node gets the same share; "equal shares" is its value then (half the
harmonic mean of the μ(v)), so rate term − equal shares is the AGI a policy loses to visiting
some nodes more often than others. The script prints both terms per policy label and start
group (as `colour_split.py` / `interval_shape.py` group them), and the mean interval per node
degree in the action graph:

    python experiments/visit_rates.py results/reproduce/grid_runs.jsonl

It reads runs.jsonl files with per-run `intervals` (`patrol eval`, `patrol reproduce`,
`batched_eval.py`). As in `interval_shape.py`, the first interval of a node (from t = 0) is
left out; nodes with fewer than two intervals are skipped.
"""

from __future__ import annotations

import sys
from collections import defaultdict

import numpy as np

from patrol_sim.cli import Parser, run_reporting

from colour_split import add_map_files, label, map_loader, runs_by_start


def run_terms(intervals: list[list[int]], degrees: list[int]) -> tuple[float, float, float, dict]:
    """(rate term, spread term, equal shares, {degree: [μ(v), ...]}) of one run."""
    means, spreads, by_degree = [], [], defaultdict(list)
    for iv, degree in zip(intervals, degrees):
        x = np.asarray(iv[1:], dtype=np.float64)
        if len(x) < 2:
            continue
        mu = x.mean()
        means.append(mu)
        spreads.append(x.var() / (2 * mu))
        by_degree[degree].append(mu)
    means = np.asarray(means)
    equal = len(means) / np.sum(1 / means) / 2
    return float(means.mean() / 2), float(np.mean(spreads)), float(equal), by_degree


def main() -> None:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="runs.jsonl files with per-run intervals")
    add_map_files(ap)
    args = ap.parse_args()
    load_map = map_loader(args.map_file)
    degrees_of: dict[str, list[int]] = {}
    terms: dict[tuple[str, str], list] = defaultdict(list)
    per_degree: dict[tuple[str, str], dict] = defaultdict(lambda: defaultdict(list))
    for run, group in runs_by_start(args.runs, need_intervals=True, load=load_map,
                                    fields=("policy", "agi")):
        if run["map"] not in degrees_of:
            degrees_of[run["map"]] = [len(n) for n in load_map(run["map"]).neighbours]
        rate, spread, equal, by_degree = run_terms(run["intervals"], degrees_of[run["map"]])
        key = (f"{run['map']} {label(run)}", group)
        terms[key].append((run["agi"], rate, spread, equal))
        for degree, mus in by_degree.items():
            per_degree[key][degree].extend(mus)
    print(f"{'map policy':50s} {'starts':>10s} {'runs':>5s} {'AGI':>6s} {'rate':>6s} "
          f"{'spread':>6s} {'equal shares':>12s}  mean interval by node degree")
    for key in sorted(terms):
        agi, rate, spread, equal = np.array(terms[key]).mean(axis=0)
        degree_cells = "  ".join(f"{d}: {np.mean(mus):5.1f}"
                                 for d, mus in sorted(per_degree[key].items()))
        print(f"{key[0]:50s} {key[1]:>10s} {len(terms[key]):5d} {agi:6.2f} {rate:6.2f} "
              f"{spread:6.2f} {equal:12.2f}  {degree_cells}")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "visit_rates.py"))

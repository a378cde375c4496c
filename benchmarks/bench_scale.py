"""How one greedy run scales with T, patrol nodes and robots: 1,000 nodes, 50 robots, T =
10,000 in at most 10 s.

    .venv/bin/python benchmarks/bench_scale.py [--repeat 3]

Random geometric graphs (mean degree about 8, edges of a few steps). Prints wall seconds per run
(best of --repeat; the simulation, without attack figures), decisions, and microseconds per
decision: the event-driven engine's cost follows the number of decisions, not T × nodes. And,
once per map, the seconds of its shared patrol walk (`patrol_sim.tour.patrol_walk`): a
one-off cost per map and process of the default attack durations (`patrol eval`, the metrics
node, the PettingZoo environment) and of gat_mat's features, set beside that map's first run.
"""

from __future__ import annotations

import argparse
import sys
import time

from _maps import random_geometric_map

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.tour import patrol_walk


def timed_run(m, robots, steps, repeat, spec):
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = run_one(m, robots, spec, seed=0, steps=steps, attacks=False)
        best = min(best, time.perf_counter() - t0)
    return best, result


def main() -> None:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=positive_int, default=3)
    ap.add_argument("--policy", default="greedy")
    args = ap.parse_args()
    spec = resolve_policies([args.policy])[0]
    maps, walk_seconds = {}, {}

    def get_map(n):
        if n not in maps:
            maps[n] = random_geometric_map(n, seed=1)
            t0 = time.perf_counter()
            patrol_walk(maps[n])
            walk_seconds[n] = time.perf_counter() - t0
        return maps[n]

    print(f"policy {spec.label}; wall seconds per run (best of {args.repeat}); walk: seconds of the "
          f"map's patrol walk, once per map")
    print(f"{'nodes':>6} {'robots':>6} {'T':>7} {'seconds':>8} {'decisions':>10} {'us/decision':>12} "
          f"{'walk s':>7}")
    rows = [(1000, 50, 10_000)]
    rows += [(1000, 50, t) for t in (2_500, 5_000, 20_000)]
    rows += [(n, 50, 10_000) for n in (250, 500, 2_000)]
    rows += [(1000, r, 10_000) for r in (10, 25, 100)]
    for n, robots, steps in rows:
        new = n not in maps
        m = get_map(n)
        secs, res = timed_run(m, robots, steps, args.repeat, spec)
        walk = f"{walk_seconds[n]:>7.2f}" if new else f"{'':>7}"
        print(f"{m.num_patrol:>6} {robots:>6} {steps:>7} {secs:>8.3f} {res.decisions:>10} "
              f"{1e6 * secs / res.decisions:>12.2f} {walk}", flush=True)
    print("target: 1000 nodes, 50 robots, T = 10000 in at most 10 s (first row)")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_scale.py"))

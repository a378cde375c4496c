"""Batch evaluation over worker processes (`--jobs`): wall time of one `evaluate` batch with
jobs = 1 and with jobs = J, alternating in one process, and a check that both give the same runs.

    .venv/bin/python benchmarks/bench_jobs.py [--jobs 2] [--repeat 2] [--map grid --robots 3]
        [--policy gat_mat:model=universal] [--runs 8] [--steps 3000]

The workers are spawned afresh for every batch, so the figure includes their start-up (imports,
loading the model): what `patrol eval --jobs J` pays.
"""

from __future__ import annotations

import argparse
import sys
import time

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.evaluation import evaluate, resolve_policies
from patrol_sim.maps import load_map


def main() -> None:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", default="grid")
    ap.add_argument("--robots", type=positive_int, default=3)
    ap.add_argument("--policy", default="gat_mat:model=universal")
    ap.add_argument("--runs", type=positive_int, default=8)
    ap.add_argument("--steps", type=positive_int, default=3000)
    ap.add_argument("--jobs", type=positive_int, default=2)
    ap.add_argument("--repeat", type=positive_int, default=2)
    args = ap.parse_args()
    m = load_map(args.map)
    specs = resolve_policies([args.policy])
    seconds = {1: [], args.jobs: []}
    records = {}
    for _ in range(args.repeat):
        for jobs in (1, args.jobs):
            t0 = time.perf_counter()
            results = evaluate(m, args.robots, specs, args.runs, args.steps, seed=0, jobs=jobs,
                               attacks=False)
            seconds[jobs].append(time.perf_counter() - t0)
            records[jobs] = [r.record() for r in results[specs[0].label]]
    assert records[1] == records[args.jobs], "jobs changed the runs"
    one, many = min(seconds[1]), min(seconds[args.jobs])
    print(f"{args.map}, {args.robots} robots, {args.policy}, {args.runs} runs x T = {args.steps} "
          f"(best of {args.repeat}, alternating)")
    print(f"jobs 1: {one:.2f} s   jobs {args.jobs}: {many:.2f} s   speed-up {one / many:.2f}x   "
          "(the same runs)")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_jobs.py"))

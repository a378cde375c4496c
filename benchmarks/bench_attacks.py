"""Cost of the attack metrics (issue 22) next to the run they describe: on each paper map and for
each classic strategy, R runs of T = 5000 steps; the time of the runs themselves (engine and
policies, no attack figures) and the time of `attacks_record` on their intervals at the map's
default durations, both measured in this process.

    .venv/bin/python benchmarks/bench_attacks.py [--runs 10] [--steps 5000] [--repeat 3]

The ratio attack time / run time is the figure (target: well under 1).
"""

from __future__ import annotations

import argparse
import sys
import time

from patrol_sim.attacks import attacks_record, map_default_durations
from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.engine import Engine, run_episode
from patrol_sim.evaluation import resolve_policies
from patrol_sim.maps import load_map

PAPER_MAPS = (("strip", 2), ("grid", 3), ("irregular", 4))
POLICIES = ("greedy", "cbls", "random", "cyclic")


def main() -> None:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=positive_int, default=10)
    ap.add_argument("--steps", type=positive_int, default=5000)
    ap.add_argument("--repeat", type=positive_int, default=3,
                    help="attack timing: best of this many")
    args = ap.parse_args()
    print(f"{args.runs} runs of T = {args.steps} per row; attack time best of {args.repeat}")
    print(f"{'map':<10} {'policy':<7} {'durations':<10} {'run ms':>8} {'attack ms':>10} {'ratio':>7}")
    total_run = total_attack = 0.0
    for map_name, robots in PAPER_MAPS:
        m = load_map(map_name)
        durations = map_default_durations(m, robots)
        for policy in POLICIES:
            spec = resolve_policies([policy])[0]
            run_s, intervals = 0.0, []
            for seed in range(args.runs):
                t0 = time.perf_counter()
                engine = Engine(m, robots, seed=seed, steps=args.steps)
                result = run_episode(engine, spec.build(m, robots, seed), spec.name, spec.params)
                run_s += time.perf_counter() - t0
                intervals.append(result.intervals)
            attack_s = float("inf")
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                for iv in intervals:
                    attacks_record(iv, args.steps, durations)
                attack_s = min(attack_s, time.perf_counter() - t0)
            total_run += run_s
            total_attack += attack_s
            print(f"{map_name:<10} {policy:<7} {','.join(map(str, durations)):<10} "
                  f"{1e3 * run_s / args.runs:8.2f} {1e3 * attack_s / args.runs:10.3f} "
                  f"{attack_s / run_s:7.3f}")
    print(f"all rows: attack time / run time = {total_attack / total_run:.3f}")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_attacks.py"))

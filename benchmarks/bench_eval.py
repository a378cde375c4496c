"""Evaluation speed (issue 2): 50-run, T = 5000 batches of greedy and CBLS on grid with 3 robots
(targets: at most 2 s and 5 s wall), and one 1000-step CBLS run on strip with 2 robots.

    .venv/bin/python benchmarks/bench_eval.py [--repeat 3]

A batch is what `patrol eval` computes: the runs and their attack figures at the map's default
durations (the map's patrol walk, which sets them, is computed once before the timing). "vs
ref" divides fixed figures of the paper's reference code, measured once on the development
machine when the targets were set (4.5 s per greedy grid run at T = 5000, 0.6 s per 1000-step
CBLS strip run), so it moves with the machine's speed of the day. "vs step" is in the same
process: one run driven one step at a time (`Engine.step`, the real-time mode) against the same
run jumping from event to event (`Engine.advance`), both without attack figures.
"""

from __future__ import annotations

import argparse
import sys
import time

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.engine import Engine, decide_round
from patrol_sim.evaluation import evaluate, resolve_policies, run_one
from patrol_sim.maps import load_map
from patrol_sim.tour import patrol_walk

REFERENCE_SECONDS_PER_RUN = {("grid", "greedy", 5000): 4.5, ("strip", "cbls", 1000): 0.6}


def best_of(repeat, fn):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def stepwise_run(m, robots, spec, seed, steps):
    """The same run, advancing one step at a time (what a naive simulator pays for)."""
    engine = Engine(m, robots, seed=seed, steps=steps)
    policies = spec.build(m, robots, seed)
    decide_round(engine, policies)
    while not engine.done:
        engine.step()
        if not engine.done:
            decide_round(engine, policies)
    return engine.metrics()


def main() -> None:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=positive_int, default=3)
    args = ap.parse_args()
    print(f"wall seconds, best of {args.repeat}")
    print(f"{'case':<34} {'seconds':>8} {'per run':>8} {'target':>7} {'vs ref':>7} {'event run':>9} "
          f"{'vs step':>8}")
    cases = [("grid", 3, "greedy", 50, 5000, 2.0), ("grid", 3, "cbls", 50, 5000, 5.0),
             ("grid", 3, "random", 50, 5000, None), ("strip", 2, "cbls", 1, 1000, None),
             ("irregular", 4, "greedy", 50, 5000, None)]
    for map_name, robots, policy, runs, steps, target in cases:
        m = load_map(map_name)
        patrol_walk(m)  # once per map: the default attack durations' time scale
        spec = resolve_policies([policy])[0]
        secs, results = best_of(args.repeat, lambda: evaluate(m, robots, [spec], runs, steps, 0))
        event_secs, event = best_of(args.repeat, lambda: run_one(m, robots, spec, 0, steps, attacks=False))
        step_secs, step_metrics = best_of(1, lambda: stepwise_run(m, robots, spec, 0, steps))
        first = results[spec.label][0].metrics
        assert abs(step_metrics.agi - first.agi) < 1e-9, "step mode and event mode disagree"
        assert event.metrics.agi == first.agi
        per_run = secs / runs
        ref = REFERENCE_SECONDS_PER_RUN.get((map_name, policy, steps))
        print(f"{f'{map_name} N={robots} {policy} {runs}x T={steps}':<34} {secs:>8.3f} "
              f"{per_run:>8.4f} {target if target else '-':>7} "
              f"{f'{ref / per_run:.0f}x' if ref else '-':>7} {event_secs:>9.4f} "
              f"{step_secs / event_secs:>7.1f}x", flush=True)


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_eval.py"))

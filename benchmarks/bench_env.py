"""PettingZoo environment speed (issue 23): env steps per second on grid with 3 robots, and
the engine's own loop (`evaluation.run_one`) with the same policy in the same process; target:
the env's cost per decision at most 3x the engine's.

    .venv/bin/python benchmarks/bench_env.py [--runs 10] [--steps 5000] [--repeat 9] [--policy greedy]
        [--compare-with OLD_ENV_PY]

Both loops run the same greedy instances (built as `patrol eval` builds them) on the same seeds
and must give the same AGI. The env loop is what a learner's rollout does: `env.last()` (which
builds the agent's observation dict), the plugin's decision from `policy_inputs()`, `step()`.
"Env overhead" is the env loop's cost minus the engine loop's, per decision. Costs are this
process's CPU time (`time.process_time`), so that other work on a shared machine disturbs
them less; passes alternate between the loops and the medians are reported, with the range of
the per-pass ratios.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import patrol_env
from patrol_sim.cli import CLIError, Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.maps import load_map


def env_module(path: str):
    """The module of an env.py file given by path (another version of patrol_env's)."""
    spec = importlib.util.spec_from_file_location("compared_env", path)
    if spec is None or not Path(path).is_file():
        raise CLIError(f"--compare-with {path}: no such file")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def engine_loop(m, robots, spec, seeds, steps):
    t0 = time.process_time()
    agi, decisions = [], 0
    for s in seeds:
        r = run_one(m, robots, spec, s, steps)
        agi.append(r.metrics.agi)
        decisions += r.decisions
    return time.process_time() - t0, decisions, agi


def env_loop(env, spec, seeds):
    raw = env.unwrapped
    t0 = time.process_time()
    agi, decisions = [], 0
    for s in seeds:
        env.reset(seed=s)
        plugins = spec.build(raw.map, raw.num_robots, s)
        for agent in env.agent_iter():
            obs, reward, term, trunc, info = env.last()
            if term or trunc:
                env.step(None)
                continue
            o, buffer = raw.policy_inputs()
            env.step(raw.action_of(agent, plugins[raw._robot_of[agent]].decide(o, buffer)))
            decisions += 1
        agi.append(raw.result.metrics.agi)
    return time.process_time() - t0, decisions, agi


def main() -> None:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", default="grid")
    ap.add_argument("--robots", type=positive_int, default=3)
    ap.add_argument("--policy", default="greedy")
    ap.add_argument("--runs", type=positive_int, default=10)
    ap.add_argument("--steps", type=positive_int, default=5000)
    ap.add_argument("--repeat", type=positive_int, default=9,
                    help="alternating passes; medians reported")
    ap.add_argument("--compare-with", metavar="ENV_PY", default=None,
                    help="also time the PatrolEnv of another env.py in the same passes, e.g. "
                         "an older one: git show REV:src/patrol_env/patrol_env/env.py > old.py")
    args = ap.parse_args()
    m = load_map(args.map)
    spec = resolve_policies([args.policy])[0]
    seeds = list(range(args.runs))
    envs = {"patrol_env.env()": patrol_env.env(map=m, robots=args.robots, steps=args.steps)}
    if args.compare_with:
        other = env_module(args.compare_with).PatrolEnv
        envs[Path(args.compare_with).name] = other(map=m, robots=args.robots, steps=args.steps)
    per_dec = {"engine (run_one)": []} | {k: [] for k in envs}
    ratios = {k: [] for k in envs}
    for _ in range(args.repeat):  # alternate, so load changes hit every loop alike
        secs, n, agi_ref = engine_loop(m, args.robots, spec, seeds, args.steps)
        eng = secs / n
        per_dec["engine (run_one)"].append(eng)
        for name, env in envs.items():
            secs, n_env, agi = env_loop(env, spec, seeds)
            assert n_env == n and agi == agi_ref, f"{name} and the engine disagree"
            per_dec[name].append(secs / n_env)
            ratios[name].append(secs / n_env / eng)
    print(f"{args.map}, {args.robots} robots, {args.policy}, {args.runs} runs x T = {args.steps}: "
          f"{n} decisions per pass; medians of {args.repeat} alternating passes")
    print(f"{'loop':<20} {'us/decision':>12} {'decisions/s':>12} {'x engine':>9} {'env overhead':>13}")
    eng = statistics.median(per_dec["engine (run_one)"])
    for name, values in per_dec.items():
        cost = statistics.median(values)
        ratio = f"{statistics.median(ratios[name]):.2f}" if name in ratios else "1.00"
        spread = (f" ({min(ratios[name]):.2f}-{max(ratios[name]):.2f})" if name in ratios else "")
        overhead = f"{(cost - eng) * 1e6:.1f} us" if name in ratios else "-"
        print(f"{name:<20} {cost * 1e6:>12.1f} {1 / cost:>12.0f} {ratio:>9}{spread} {overhead:>8}")
    if args.compare_with:  # the two envs' costs, pass by pass
        mine, other = (per_dec[k] for k in envs)
        print(f"patrol_env.env() / {Path(args.compare_with).name}: "
              f"{statistics.median(a / b for a, b in zip(mine, other)):.3f} (median of the passes)")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_env.py"))

"""A diagnostic, deciding nothing: where in time does a policy's AGI differ from greedy's? From
the visit records of `patrol eval --trace` (runs.jsonl), each run's mean idleness over
(0, SPLIT] and over (SPLIT, T] for two policies on the same seeds, and their ratio.

    patrol eval --map cumberland.graph --robots 2 --steps 5000 --seed 900000 --runs 6 \
        --policy greedy --policy gat_mat:model=universal --trace --out trace
    python experiments/universal/two_robot_dead_ends/steady_state.py trace/runs.jsonl \
        --policy gat_mat --baseline greedy --split 1000
"""
from __future__ import annotations

import json
import sys

from patrol_sim.cli import CLIError, Parser, run_reporting
from patrol_sim.commands import positive_int


def idleness_sum(intervals: list[int], steps: int, t0: int, t1: int) -> int:
    """Σ of one node's idleness over the steps t0+1 … t1 (as IGI counts it, docs/metrics.md),
    from its recorded intervals (the first counted from t = 0) and the open one up to `steps`:
    at a step s after a visit at a the idleness is s − a, and 0 at the step of the next visit,
    which records it and resets it."""
    total, begun = 0, 0
    for d in [*intervals, None]:
        last = steps if d is None else begun + d - 1  # the last step with idleness above 0
        lo, hi = max(begun, t0), min(last, t1)
        if hi > lo:  # Σ_{s = lo+1}^{hi} (s − begun)
            total += ((hi - begun) * (hi - begun + 1) - (lo - begun) * (lo - begun + 1)) // 2
        if d is not None:
            begun += d
    return total


def mean_idleness(run: dict, t0: int, t1: int) -> float:
    nodes = run["intervals"]
    return sum(idleness_sum(iv, run["steps"], t0, t1) for iv in nodes) / (t1 - t0) / len(nodes)


def main(argv=None) -> int:
    parser = Parser(prog="steady_state.py", description=__doc__.splitlines()[0])
    parser.add_argument("runs", help="runs.jsonl of patrol eval --trace")
    parser.add_argument("--policy", required=True, help="the policy's name in the file")
    parser.add_argument("--baseline", default="greedy")
    parser.add_argument("--split", type=positive_int, default=1000)
    args = parser.parse_args(argv)

    def go():
        by = {}
        with open(args.runs) as f:
            for line in f:
                row = json.loads(line)
                if "intervals" not in row:
                    raise CLIError(f"{args.runs}: a run without visit records (use --trace)")
                runs = by.setdefault(row["policy"], {})
                if runs and next(iter(runs.values()))["params"] != row["params"]:
                    raise CLIError(f"{args.runs}: policy '{row['policy']}' with two settings; "
                                   f"give a file with one of each")
                runs[row["seed"]] = row
        for name in (args.policy, args.baseline):
            if name not in by:
                raise CLIError(f"{args.runs}: no runs of policy '{name}'")
        for seed in sorted(set(by[args.policy]) & set(by[args.baseline])):
            mine, base = by[args.policy][seed], by[args.baseline][seed]
            steps = mine["steps"]
            if args.split >= steps:
                raise CLIError(f"--split {args.split} is not inside the runs' horizon T = {steps}")
            ratios = [mean_idleness(mine, a, b) / mean_idleness(base, a, b)
                      for a, b in ((0, steps), (0, args.split), (args.split, steps))]
            print(f"seed {seed}: AGI / {args.baseline}'s {ratios[0]:.3f} (the file's "
                  f"{mine['agi'] / base['agi']:.3f}); over (0, {args.split}] {ratios[1]:.3f}, "
                  f"over ({args.split}, {steps}] {ratios[2]:.3f}")
        return 0

    return run_reporting(go, "steady_state.py")


if __name__ == "__main__":
    sys.exit(main())

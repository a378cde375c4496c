"""Mean AGI of the field's strategies against random's on the same seeds (issue 22): every map of
the strategy tests (the three paper maps and patrolling_sim's .graph maps) at N = 2 and 4, and the
paper maps with their paper teams (grid N = 3).

    .venv/bin/python benchmarks/bench_strategies_agi.py [--runs 10] [--steps 5000]
        [--policy hcr --policy hcr:interference=false ...] [--packs]

Each row: the map, N, random's mean AGI ± standard error over seeds 0..runs-1 (at least 2 runs),
and for each policy its mean ± standard error and the ratio to random's (the strategy tests ask
<= 0.85).

With `--packs` it measures instead how often robots move as a pack, on grid and irregular at
N = 4: the share of moves, out of nodes of degree 4 or more (where each of the four robots has
a way of its own), that leave a node for a neighbour while another robot is on that edge the
same way, having left at the same step or earlier (docs/strategies.md, "Interference").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.engine import Engine, run_episode
from patrol_sim.evaluation import resolve_policies
from patrol_sim.maps import load_map

GRAPH_DIR = Path(__file__).resolve().parents[1] / "tests" / "data" / "patrolling_sim_maps"
CASES = ([("strip", 2), ("strip", 4), ("grid", 2), ("grid", 3), ("grid", 4), ("irregular", 2),
          ("irregular", 4)]
         + [(str(p), n) for p in sorted(GRAPH_DIR.glob("*.graph")) for n in (2, 4)])
DEFAULT = ("hcr", "hcr:interference=false", "hpcc", "hpcc:interference=false", "gbs",
           "gbs:interference=false", "cr", "cr:interference=false", "sebs", "dtag",
           "dtag:interference=false", "msp", "markov:variant=laziness_free", "markov")


def mean_agi(m, robots, spec, runs, steps) -> tuple[float, float]:
    agis = [run_episode(Engine(m, robots, seed=s, steps=steps), spec.build(m, robots, s),
                        spec.name, spec.params).metrics.agi for s in range(runs)]
    return float(np.mean(agis)), float(np.std(agis, ddof=1) / np.sqrt(len(agis)))


PACK_CASES = (("grid", 4), ("irregular", 4))


def pack_moves(m, robots, spec, seed, steps) -> tuple[int, int]:
    """(moves onto an edge another robot is taking the same way, moves), at degree >= 4 nodes."""
    res = run_episode(Engine(m, robots, seed=seed, steps=steps, trace=True),
                      spec.build(m, robots, seed), spec.name, spec.params)
    legs = {}  # (from, to) -> [(departure, arrival, robot)]
    for r in range(robots):
        node, left = res.start_nodes[r], 0
        for arrival, rr, v in res.visits:
            if rr == r:
                legs.setdefault((node, v), []).append((left, arrival, r))
                node, left = v, arrival
    together = moves = 0
    for (a, _), occ in legs.items():
        if len(m.neighbours[a]) < 4:
            continue
        for dep, _, r in occ:
            moves += 1
            together += any(r2 != r and d2 <= dep < a2 for d2, a2, r2 in occ)
    return together, moves


def packs(specs, runs, steps) -> None:
    print(f"moves onto an edge another robot takes the same way, at nodes of degree >= 4; seeds "
          f"0..{runs - 1}, T = {steps}")
    print("| map | N | " + " | ".join(s.label for s in specs) + " |")
    print("|---|---|" + "---|" * len(specs))
    for map_name, robots in PACK_CASES:
        m = load_map(map_name)
        cells = []
        for spec in specs:
            counts = [pack_moves(m, robots, spec, s, steps) for s in range(runs)]
            together, moves = (sum(c[i] for c in counts) for i in (0, 1))
            cells.append(f"{100 * together / max(moves, 1):.1f} % of {moves}")
        print(f"| {map_name} | {robots} | " + " | ".join(cells) + " |", flush=True)


def main() -> None:
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=positive_int, default=10)
    ap.add_argument("--steps", type=positive_int, default=5000)
    ap.add_argument("--policy", action="append", help="NAME[:k=v,...] (repeatable)")
    ap.add_argument("--packs", action="store_true",
                    help="measure moves made as a pack instead of AGI (grid and irregular, N = 4)")
    args = ap.parse_args()
    if args.runs < 2 and not args.packs:  # the pack shares are counts: one run will do
        ap.error(f"argument --runs: a standard error needs at least 2 runs, got {args.runs}")
    specs = resolve_policies(args.policy or list(DEFAULT))
    if args.packs:
        packs([*resolve_policies(["random"]), *specs], args.runs, args.steps)
        return
    random_spec = resolve_policies(["random"])[0]
    print(f"mean AGI ± s.e. over seeds 0..{args.runs - 1}, T = {args.steps}; (ratio to random)")
    print("| map | N | random | " + " | ".join(s.label for s in specs) + " |")
    print("|---|---|---|" + "---|" * len(specs))
    for map_name, robots in CASES:
        m = load_map(map_name)
        base, base_se = mean_agi(m, robots, random_spec, args.runs, args.steps)
        cells = []
        for spec in specs:
            agi, se = mean_agi(m, robots, spec, args.runs, args.steps)
            cells.append(f"{agi:.1f} ± {se:.1f} ({agi / base:.2f})")
        label = Path(map_name).name if map_name.endswith(".graph") else map_name
        print(f"| {label} | {robots} | {base:.1f} ± {base_se:.1f} | " + " | ".join(cells) + " |",
              flush=True)


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_strategies_agi.py"))

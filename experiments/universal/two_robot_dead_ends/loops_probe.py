"""A diagnostic, deciding nothing: does a wing map with many loops reproduce cumberland / 2's
zero-shot miss? For each map seed given, the wing family at NODES patrol nodes with 2 robots,
greedy and the bundled universal model (10 runs, T = 3000, seeds 60000+), and the model's AGI
over greedy's and its H_G minus greedy's.

    python experiments/universal/two_robot_dead_ends/loops_probe.py --nodes 40 \
        --seeds 20170,20231,20308,20325,20333,20345,20358,20367
"""
from __future__ import annotations

import statistics
import sys

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.evaluation import evaluate, resolve_policies
from patrol_sim.generator import generate_map
from patrol_sim.maps import map_from_dict


def main(argv=None) -> int:
    parser = Parser(prog="loops_probe.py", description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=positive_int, default=40)
    parser.add_argument("--seeds", required=True, help="comma-separated wing map seeds")
    args = parser.parse_args(argv)

    def go():
        greedy, model = specs = resolve_policies(["greedy", "gat_mat:model=universal"])
        for seed in (int(s) for s in args.seeds.split(",")):
            m = map_from_dict(generate_map("wing", args.nodes, seed))
            loops = sum(len(n) for n in m.neighbours) // 2 - m.num_patrol + 1
            runs = evaluate(m, 2, specs, 10, 3000, 60000, jobs=2)
            mean = lambda spec, key: statistics.fmean(getattr(r.metrics, key)
                                                       for r in runs[spec.label])
            print(f"wing-{args.nodes} map seed {seed}, {loops} loops: AGI / greedy's "
                  f"{mean(model, 'agi') / mean(greedy, 'agi'):.3f}, H_G − greedy's "
                  f"{mean(model, 'entropy') - mean(greedy, 'entropy'):+.2f}", flush=True)
        return 0

    return run_reporting(go, "loops_probe.py")


if __name__ == "__main__":
    sys.exit(main())

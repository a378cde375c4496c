"""Are a policy's revisit intervals as even as they could be, node by node?

H_G is the plug-in entropy of each node's binned intervals in one run (about 66 of them per
grid node at T = 5000). For every run and node this script compares three numbers:

- H, the node's term of H_G (`patrol_sim.metrics.node_entropy`);
- H + (K − 1) / (2n), the Miller–Madow estimate of the entropy of the distribution the
  intervals came from, K the bins they occupy: what H would be if the intervals were
  independent draws and the sample were infinite;
- H*, the binned entropy of the maximum-entropy distribution with the same mean and second
  moment (so the same share of AGI) on the same lattice (multiples of the intervals' gcd).

H* − H splits into shape and sampling. If Miller–Madow ≈ H*, the intervals look like
independent draws from the best distribution for their AGI: the shape is right and the rest of
the gap is the plug-in bias of n draws, which only a policy that fills each node's bins evenly
on purpose (stratifies) can recover. If Miller–Madow ≥ H*, the policy already stratifies.

    python experiments/interval_shape.py results/reproduce/grid_runs.jsonl

reads runs.jsonl files with per-run `intervals` (`patrol eval`, `patrol reproduce`,
`batched_eval.py`) and prints the per-node means per policy label, for runs whose robots start
on one colour of a bipartite map and the others separately. The first interval of a node (from
t = 0) is left out: it is not on the lattice of the later ones.
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict

import numpy as np

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.metrics import DEFAULT_ENTROPY_BIN, node_entropy

from colour_split import add_map_files, label, map_loader, runs_by_start
from entropy_limit import max_entropy_distribution


def binned_max_entropy(intervals: np.ndarray, bin_width: int) -> float:
    step = math.gcd(*(int(d) for d in intervals))
    mean, second = float(intervals.mean()), float((intervals.astype(float) ** 2).mean())
    if second - mean ** 2 < 1e-9:
        return 0.0
    support = step * np.arange(1, int(np.ceil(12 * intervals.max() / step)) + 1)
    p = max_entropy_distribution(mean, second, support)
    q = np.bincount(support // bin_width, weights=p)
    q = q[q > 0]
    return float(-(q * np.log(q)).sum())


def node_numbers(intervals: list[int], bin_width: int) -> tuple[float, float, float] | None:
    iv = np.asarray(intervals[1:], dtype=np.int64)
    if len(iv) < 2:
        return None
    h = node_entropy(iv.tolist(), bin_width)
    occupied = len(set((iv // bin_width).tolist()))
    return h, h + (occupied - 1) / (2 * len(iv)), binned_max_entropy(iv, bin_width)


def main() -> None:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="runs.jsonl files with per-run intervals")
    ap.add_argument("--bin", type=positive_int, default=DEFAULT_ENTROPY_BIN,
                    help="entropy bin width")
    add_map_files(ap)
    args = ap.parse_args()
    rows: dict[tuple[str, str], list] = defaultdict(list)
    for run, group in runs_by_start(args.runs, need_intervals=True, load=map_loader(args.map_file)):
        for iv in run["intervals"]:
            numbers = node_numbers(iv, args.bin)
            if numbers is not None:
                rows[(f"{run['map']} {label(run)}", group)].append(numbers)
    print(f"{'map policy':50s} {'starts':>10s} {'nodes':>6s} {'H':>6s} {'Miller-Madow':>13s} "
          f"{'H* (same moments)':>18s}")
    for (name, group), r in sorted(rows.items()):
        h, mm, best = np.array(r).mean(axis=0)
        print(f"{name:50s} {group:>10s} {len(r):6d} {h:6.3f} {mm:13.3f} {best:18.3f}")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "interval_shape.py"))

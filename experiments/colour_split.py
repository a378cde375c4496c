"""Split evaluation runs on a bipartite map by the colour of their start nodes.

On a bipartite action graph whose edges all take the same time (grid), a robot changes colour at
every arrival. When all robots start on one colour, every node is only visited at even (or only
at odd) multiples of the edge time, so every revisit interval is an even multiple and H_G is
much lower for any policy (docs/experiments.md, "Why grid is hard"). How many of a batch's
seeds start that way therefore moves a batch's mean H_G: 13 of the 50 reproduce seeds on grid,
7 of the 40 held-out seeds 1000–1039, against about 22 % expected.

    python experiments/colour_split.py --map grid --robots 3 results/reproduce/grid_runs.jsonl

prints, per policy label, mean AGI and H_G over the one-colour runs, the mixed runs, and the
mean re-weighted to the expected share of one-colour starts (uniform distinct start nodes, as
`patrol_sim.engine.draw_start_nodes` draws them).
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from math import comb
from pathlib import Path

import networkx as nx
import numpy as np

from patrol_sim.cli import CLIError, Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.maps import load_map

from script_support import read_run_lines


class NotBipartite(CLIError):
    pass


def colour_sides(m) -> list[set[int]]:
    g = nx.Graph()
    g.add_nodes_from(range(m.num_patrol))
    g.add_edges_from((u, v) for u, nbrs in enumerate(m.neighbours) for v in nbrs)
    if not nx.is_bipartite(g):
        raise NotBipartite(f"map {m.name}: the action graph is not bipartite, nothing to split")
    colour = nx.bipartite.color(g)
    return [{v for v, c in colour.items() if c == side} for side in (0, 1)]


def one_colour_share(sides, robots: int) -> float:
    total = sum(len(s) for s in sides)
    return sum(comb(len(s), robots) for s in sides) / comb(total, robots)


def label(run: dict) -> str:
    """The policy and the parameters that tell its runs apart; gat_mat records its unset ones
    ("" and 0: the model's own defaults) too, which are left out, and a model file by its name."""
    params = ",".join(f"{k}={Path(v).name if k == 'model' else v}"
                      for k, v in sorted(run.get("params", {}).items())
                      if k in ("model", "temperature", "hg_weight", "targets") and v not in ("", 0, 0.0))
    return f"{run['policy']}:{params}" if params else run["policy"]


def add_map_files(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--map-file", action="append", default=[], metavar="PATH",
                    help="a .yaml/.graph map the runs name but that is not bundled "
                         "(e.g. cumberland.graph); repeat for more")


def map_loader(map_files):
    """name -> Map: a map file given with --map-file whose map has that name, else a bundled map."""
    files = {m.name: m for m in (load_map(path) for path in map_files)}
    return lambda name: files[name] if name in files else load_map(name)


def runs_by_start(paths, need_intervals: bool = False, load=load_map, fields=("policy",)):
    """Every run of the runs.jsonl files with its start group: "one colour" when all robots
    start on one colour of a bipartite map, "mixed" when not, "all" on other maps. `load`
    finds a map by the name a run records (`map_loader` for maps given as files); a run that
    lacks one of `fields` (the caller's) is refused."""
    sides_of: dict[str, list | None] = {}
    fields = (("intervals",) if need_intervals else ()) + ("map", "start_nodes", *fields)
    for path in paths:
        for run in read_run_lines(path, fields):
            name = run["map"]
            if name not in sides_of:
                try:
                    sides_of[name] = colour_sides(load(name))
                except NotBipartite:  # no colour split
                    sides_of[name] = None
            sides = sides_of[name]
            start = set(run["start_nodes"])
            yield run, ("one colour" if sides and any(start <= s for s in sides) else
                        "mixed" if sides else "all")


def main() -> None:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", required=True, help="bundled map name or a .yaml/.graph path")
    ap.add_argument("--robots", type=positive_int, required=True)
    ap.add_argument("runs", nargs="+", help="runs.jsonl files (patrol eval / reproduce / frontier)")
    args = ap.parse_args()
    m = load_map(args.map)
    sides = colour_sides(m)
    share = one_colour_share(sides, args.robots)
    groups: dict[str, dict[bool, list]] = defaultdict(lambda: {True: [], False: []})
    for run, group in runs_by_start(args.runs, fields=("robots", "policy", "agi", "entropy")):
        if run["map"] == m.name and run["robots"] == args.robots:
            groups[label(run)][group == "one colour"].append((run["agi"], run["entropy"]))
    if not groups:  # an empty table would read as a result
        raise CLIError(f"no run in {', '.join(args.runs)} is on map {m.name} with "
                       f"{args.robots} robots")
    print(f"map {m.name}, {args.robots} robots: expected share of one-colour starts {share:.3f}")
    print(f"{'policy':45s} {'one-colour AGI / H_G':>26s} {'mixed AGI / H_G':>24s} "
          f"{'re-weighted AGI / H_G':>24s}")
    for name, g in groups.items():
        one, mixed = np.array(g[True]).reshape(-1, 2), np.array(g[False]).reshape(-1, 2)
        cells = []
        for part in (one, mixed):
            cells.append(f"{len(part):3d} runs {part[:, 0].mean():6.2f} / {part[:, 1].mean():5.2f}"
                         if len(part) else f"{'-':>22s}")
        if len(one) and len(mixed):
            w = share * one.mean(axis=0) + (1 - share) * mixed.mean(axis=0)
            cells.append(f"{w[0]:6.2f} / {w[1]:5.2f}")
        else:
            cells.append("-")
        print(f"{name:45s} {cells[0]:>26s} {cells[1]:>24s} {cells[2]:>24s}")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "colour_split.py"))

"""CPU seconds per training episode (rollout and update apart) of a training over a map
distribution, with every episode drawing its own map (`envs_per_map` 1) and with episodes
sharing draws in groups, against a training on one map of the distribution's median size,
in one process, alternating, so the machine's noise hits all alike.

    .venv/bin/python benchmarks/bench_distribution.py [--repeats 2] [--groups 1,4,16]

Configuration: the shipped grid model's network and epochs (history features, 3 GAT blocks,
critic time, 2 epochs), 16 episodes of 1000 steps per update, all five families with 10-60
patrol nodes and 2-6 robots. The maps' closed walks are searched before timing (training
does that once per pool map).
"""

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import int_list, positive_int
from patrol_sim.generator import generate_map
from patrol_sim.maps import map_yaml
from patrol_sim.tour import patrol_walk

from patrol_policy.ppo import PPOConfig, Trainer

NET = dict(feature_set="history", gat_blocks=3, critic_time=True, update_epochs=2, num_envs=16,
           steps=1000, threads=1, seed=1)


def one_update(tr) -> tuple[float, float, int]:
    c0 = time.process_time()
    parts = tr.collect()
    c1 = time.process_time()
    tr.update(parts)
    c2 = time.process_time()
    tr.episodes_done += tr.cfg.num_envs  # the next update draws the next episodes
    return c1 - c0, c2 - c1, sum(len(p.rollout) for p in parts)


def main():
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=positive_int, default=2)
    ap.add_argument("--groups", type=int_list, default=[1, 4, 16],
                    help="envs_per_map values, each dividing the 16 episodes of an update")
    args = ap.parse_args()
    if len(set(args.groups)) < len(args.groups):  # one row per value: a repeat would be dropped
        ap.error(f"argument --groups: a value is given twice in {','.join(map(str, args.groups))}")
    with tempfile.TemporaryDirectory() as tmp:  # the one-map training's map file
        compare(args, Path(tmp) / "office35.yaml")


def compare(args, path: Path) -> None:
    # the five families its figures in docs/universal.md were measured over (before `wing`)
    dist = dict(map="", families="office,grid,ring,tree,geometric", nodes_min=10, nodes_max=60,
                robots=2, robots_max=6, map_pool=12)
    trainers = {f"distribution, envs_per_map {g}": Trainer(PPOConfig(**NET, **dist, envs_per_map=g))
                for g in args.groups}
    for tr in trainers.values():  # search every pool map's walk before timing
        d = tr.dist
        for fam in d.families:
            for nodes, seed in d.pool[fam]:
                patrol_walk(d._generated(fam, nodes, seed))
    path.write_text(map_yaml(generate_map("office", 35, 1)))
    trainers["one map (office, 35 nodes), 4 robots"] = Trainer(PPOConfig(**NET, map=str(path),
                                                                        robots=4))
    times = {k: [] for k in trainers}
    for _ in range(args.repeats):
        for name, tr in trainers.items():
            times[name].append(one_update(tr))
    print(f"CPU s per 1000-step episode, {args.repeats} updates of 16 episodes each (mean)")
    def per_episode(rows, part):
        return statistics.fmean(r[part] for r in rows) / 16

    one_map = list(times)[-1]  # the baseline: the training on one map
    base = per_episode(times[one_map], 0) + per_episode(times[one_map], 1)
    for name, rows in times.items():
        roll, upd, dec = (per_episode(rows, part) for part in range(3))
        print(f"  {name:40s} rollout {roll:6.3f}  update {upd:6.3f}  total {roll + upd:6.3f}"
              f"  ({dec:.0f} decisions per episode; {(roll + upd) / base:.2f}x the one-map training)")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_distribution.py"))

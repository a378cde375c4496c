"""Seconds per training episode of 1000 steps (rollout + PPO update, default PPOConfig) against
the 9-16 s per episode of the paper's reference code on this machine (target: >= 20x fewer).

    .venv/bin/python benchmarks/bench_train.py [--map grid --robots 3] [--updates 2]
    .venv/bin/python benchmarks/bench_train.py --epochs 2 --features history --gat-blocks 3 \
        --critic-time          # the shipped grid model's network and epochs
    (--threads 2: a training alone on the two cores)
"""

import argparse
import sys
import time

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int

from patrol_policy.ppo import PPOConfig, Trainer

REFERENCE_S_PER_EPISODE = (9.0, 16.0)  # issue 3: the reference code on this machine


def main():
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", default="grid")
    ap.add_argument("--robots", type=positive_int, default=3)
    ap.add_argument("--updates", type=positive_int, default=2)
    ap.add_argument("--envs", type=positive_int, default=PPOConfig.num_envs)
    ap.add_argument("--epochs", type=positive_int, default=PPOConfig.update_epochs)
    ap.add_argument("--minibatches", type=positive_int, default=PPOConfig.minibatches)
    ap.add_argument("--features", default=PPOConfig.feature_set)
    ap.add_argument("--gat-blocks", type=positive_int, default=PPOConfig.gat_blocks)
    ap.add_argument("--critic-time", action="store_true")
    ap.add_argument("--threads", type=positive_int, default=PPOConfig.threads)
    args = ap.parse_args()
    cfg = PPOConfig(map=args.map, robots=args.robots, num_envs=args.envs, steps=1000,
                    episodes=args.envs * args.updates, update_epochs=args.epochs,
                    minibatches=args.minibatches, feature_set=args.features,
                    gat_blocks=args.gat_blocks, critic_time=args.critic_time,
                    threads=args.threads).check()
    tr = Trainer(cfg)
    roll = upd = cpu = 0.0
    eps = 0
    for _ in range(args.updates):
        c0 = time.process_time()
        t0 = time.perf_counter()
        parts = tr.collect()
        t1 = time.perf_counter()
        tr.update(parts)
        t2 = time.perf_counter()
        cpu += time.process_time() - c0
        roll += t1 - t0
        upd += t2 - t1
        eps += sum(len(part.rollout.episodes) for part in parts)
    per = (roll + upd) / eps
    print(f"{args.map}, {args.robots} robots, {eps} episodes of 1000 steps, {args.envs} at once, "
          f"{args.epochs} epochs x {args.minibatches} minibatches, {args.features} features, "
          f"{args.gat_blocks} GAT block(s), {args.threads} thread(s)")
    print(f"  rollout {roll / eps:.3f} s/episode, update {upd / eps:.3f} s/episode, "
          f"total {per:.3f} s/episode wall ({cpu / eps:.3f} s CPU)")
    lo, hi = REFERENCE_S_PER_EPISODE
    print(f"  vs the reference code's {lo:g}-{hi:g} s/episode: {lo / per:.0f}x-{hi / per:.0f}x fewer "
          f"seconds (target >= 20x)")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_train.py"))

"""Rollout time of the trainer (16 episodes of 1000 steps at once) with its acting as it was before
commit 97426f6 (2026-12-17) and as it is now, in one process, alternating, so the machine's
noise hits all alike:

- "torch act, old gains": every batch of decisions through the torch network under
  inference_mode, and `VisitMemory.gains` recomputing H(v) and every log at each call
  (`update` keeping only the counts);
- "numpy act, old gains": the numpy mirror of the network (fast_forward.py), the old gains;
- "numpy act (now)": `Trainer.act` and `VisitMemory.gains` as they are.

    .venv/bin/python benchmarks/bench_rollout.py [--repeats 3] [--threads 2]

Defaults: the shipped grid model's training configuration (history features, 3 GAT blocks,
critic time). Prints seconds per rollout and the ratios against the first variant.
"""

import argparse
import sys
import time

import numpy as np
import torch

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int

from patrol_policy import features
from patrol_policy.network import InputTensors
from patrol_policy.ppo import PPOConfig, Trainer


def torch_act(trainer):
    """`Trainer.act` before 97426f6: the torch network for every batch of decisions."""

    @torch.inference_mode()
    def act(inp_np, ctx=None):  # one map: the trainer's own graph
        logits, value = trainer.net(InputTensors.from_numpy(inp_np), trainer.graph)
        slot = torch.multinomial(torch.softmax(logits, -1), 1, generator=trainer.gen).squeeze(-1)
        logp = torch.log_softmax(logits, -1).gather(1, slot[:, None]).squeeze(-1)
        return slot.numpy(), logp.numpy(), value.numpy()

    return act


def old_gains(self, intervals):
    """`VisitMemory.gains` before 97426f6: H(v) before and after, from scratch at every call."""
    b = np.asarray(intervals, dtype=np.int64) // self.bin_width
    width = self.counts.shape[1]
    nodes = np.arange(self.n.shape[0])
    c = np.where(b < width, self.counts[nodes, np.minimum(b, width - 1)], 0).astype(np.float64)
    n = self.n.astype(np.float64)
    h0 = self.entropy()
    clogc1 = self.clogc - c * np.log(np.maximum(c, 1)) + (c + 1) * np.log(c + 1)
    h1 = np.where(n >= 1, np.log(n + 1) - clogc1 / (n + 1), 0.0)
    return (n + 1) * (h1 - h0)


def old_update(self, last_visit):
    """`VisitMemory.update` before 97426f6: the counts only, no gains' part kept per node."""
    last = np.asarray(last_visit, dtype=np.int64)
    moved = np.nonzero(last > self.seen)[0]
    for v in moved:
        b = int(last[v] - self.seen[v]) // self.bin_width
        if b >= self.counts.shape[1]:
            grow = max(b + 1, 2 * self.counts.shape[1]) - self.counts.shape[1]
            self.counts = np.pad(self.counts, ((0, 0), (0, grow)))
        c = int(self.counts[v, b])
        self.clogc[v] += (c + 1) * np.log(c + 1) - (c * np.log(c) if c else 0.0)
        self.counts[v, b] = c + 1
        self.n[v] += 1
    self.seen[moved] = last[moved]


def main():
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", default="grid")
    ap.add_argument("--robots", type=positive_int, default=3)
    ap.add_argument("--repeats", type=positive_int, default=3)
    ap.add_argument("--threads", type=positive_int, default=2)
    ap.add_argument("--envs", type=positive_int, default=16)
    ap.add_argument("--steps", type=positive_int, default=1000)
    args = ap.parse_args()
    cfg = PPOConfig(map=args.map, robots=args.robots, seed=1, num_envs=args.envs, steps=args.steps,
                    feature_set="history", critic_time=True, gat_blocks=3, update_epochs=2,
                    hg_weight=0.27, threads=args.threads).check()
    trainer = Trainer(cfg)
    memory = features.VisitMemory
    numpy_act, new_memory = trainer.act, (memory.update, memory.gains)
    variants = {"torch act, old gains": (torch_act(trainer), (old_update, old_gains)),
                "numpy act, old gains": (numpy_act, (old_update, old_gains)),
                "numpy act (now)": (numpy_act, new_memory)}
    seconds = {name: [] for name in variants}
    try:
        # one untimed round first: every variant pays its first-call costs (torch's kernels and
        # allocator, the numpy mirror's caches) before any is timed
        for repeat in range(-1, args.repeats):
            for name, (act, (update, gains)) in variants.items():
                trainer.act, memory.update, memory.gains = act, update, gains
                t0 = time.perf_counter()
                trainer.collect()
                if repeat >= 0:
                    seconds[name].append(time.perf_counter() - t0)
    finally:
        trainer.act, (memory.update, memory.gains) = numpy_act, new_memory
    print(f"{args.map}, {args.robots} robots, {cfg.num_envs} episodes of {cfg.steps} steps per "
          f"rollout, {args.threads} thread(s), {args.repeats} repeats each, alternating")
    base = sum(seconds["torch act, old gains"])
    for name, s in seconds.items():
        print(f"  {name:22s} " + " ".join(f"{x:6.2f}" for x in s)
              + f" s   {base / sum(s):.2f}x as fast as the first")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_rollout.py"))

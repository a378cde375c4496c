"""PPO update time with the network's GAT attention against the direct dense form it replaced in
commit e27e515 (2026-12-16: score every pair i, j of the M nodes, mask to N(i), average the
heads' alpha_k @ W^k h), in one process, alternating, so the machine's noise hits both alike: each
repeat updates on one fixed batch of episodes with each variant. (Rollouts act through the
numpy mirror of the network since commit 97426f6, so the torch attention is no longer part of
them: benchmarks/bench_rollout.py times those.)

    .venv/bin/python benchmarks/bench_attention.py [--repeats 3] [--gat-blocks 3]

Defaults: the shipped grid model's training configuration (history features, 3 GAT blocks,
critic time, 2 epochs x 4 minibatches, 16 episodes of 1000 steps per update).
"""

import argparse
import functools
import sys
import time

import torch
import torch.nn.functional as F

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int

from patrol_policy import network
from patrol_policy.ppo import PPOConfig, Trainer


@functools.lru_cache(maxsize=None)  # tensors hash by identity: built once per graph, as the
def _adjacency(gat_idx, gat_mask):  # old GraphTensors.adj was, so the baseline pays nothing extra
    M = gat_idx.shape[0]
    adj = torch.zeros(M, M, dtype=torch.bool)
    rows = torch.arange(M)[:, None].expand_as(gat_idx)
    adj[rows[gat_mask], gat_idx[gat_mask]] = True
    return adj


def dense_attention(self, h, graph):
    """The same attention over all (B, K, M, M) pairs, masked to each node's neighbourhood."""
    B, M, d = h.shape
    adj = _adjacency(graph.gat_idx, graph.gat_mask)
    wh = self.W(h).view(B, M, self.heads, d).transpose(1, 2)  # (B, K, M, d)
    e_dst = torch.einsum("bkmd,kd->bkm", wh, self.a_dst)
    e_src = torch.einsum("bkmd,kd->bkm", wh, self.a_src)
    e = F.relu(e_dst[..., :, None] + e_src[..., None, :] + self.a_bias[None, :, None, None])
    e = e.masked_fill(~adj, float("-inf"))
    return (torch.softmax(e, dim=-1) @ wh).mean(1)


def main():
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", default="grid")
    ap.add_argument("--robots", type=positive_int, default=3)
    ap.add_argument("--repeats", type=positive_int, default=3)
    ap.add_argument("--gat-blocks", type=positive_int, default=3)
    ap.add_argument("--envs", type=positive_int, default=16)
    ap.add_argument("--steps", type=positive_int, default=1000)
    args = ap.parse_args()
    cfg = PPOConfig(map=args.map, robots=args.robots, seed=1, num_envs=args.envs, steps=args.steps,
                    feature_set="history", critic_time=True, gat_blocks=args.gat_blocks,
                    update_epochs=2, hg_weight=0.27).check()
    trainer = Trainer(cfg)
    batch = trainer.collect()
    variants = {"dense (before)": dense_attention, "network": network.GATBlock.attention}
    update_s = {name: [] for name in variants}
    try:
        for _ in range(args.repeats):
            for name, attention in variants.items():
                network.GATBlock.attention = attention
                t0 = time.perf_counter()
                trainer.update(batch)
                update_s[name].append(time.perf_counter() - t0)
    finally:
        network.GATBlock.attention = variants["network"]
    print(f"{args.map}, {args.robots} robots, {args.gat_blocks} GAT block(s), "
          f"{sum(len(part.rollout.episodes) for part in batch)} episodes per update, {args.repeats} repeats each, alternating")
    for name, s in update_s.items():
        print(f"  update {name:15s} " + " ".join(f"{x:6.2f}" for x in s) + " s")
    ratio = sum(update_s["dense (before)"]) / sum(update_s["network"])
    print(f"  update: {ratio:.2f}x as fast with the network's attention")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_attention.py"))

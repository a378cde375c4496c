"""The GAT encoder + value head (critic) and the MAT-style autoregressive decoder (actor).

Paper §III-A, from its text:
- encoder: linear to d_h, then GAT block(s). A block is true graph attention over each node's
  action-graph neighbourhood (the node itself and its neighbours),
      e_ij^k = ReLU(a^k · [W^k h_i ; W^k h_j] + b^k),  α_ij^k = softmax_{j ∈ N(i)} e_ij^k,
      g_i = mean_k Σ_j α_ij^k W^k h_j,
  followed by a ReLU feed-forward layer and a second feed-forward layer; each of the three
  sub-layers has a skip connection and layer normalisation. Per-node operations only, so after
  one block node i depends on itself and its neighbours alone.
- optional (`global_blocks` > 0, not in the paper): after the GAT blocks, transformer encoder
  blocks whose attention spans every patrol node (MHA + ReLU feed-forward, skip connections and
  layer normalisation). A GAT block widens a node's view by one hop; grid is 8 hops across, so
  three GAT blocks still leave a neighbour's embedding blind to idle nodes far away, which is
  what a robot heading there needs to know.
- critic: V(o^n) = MLP(mean_m h_m, h_l), l the robot's node; with `critic_time` also the time
  t / T of the decision (the trainer's episodes are finite and the H_G reward's scale falls as
  the intervals pile up, neither of which the node features show; the actor never sees t).
- decoder: the buffer's actions are embedded (encoder embedding of the target node, remaining
  travel time, travelling flag) behind a learned start token; MHA block 1 over them; MHA
  block 2 lets every node embedding attend to them -> h'_1..h'_M; context h^c =
  (mean_m h'_m, h'_l); a glimpse MHA from h^c over the neighbours of v_l only; logits
  u_i = C·tanh(q̂·k_i / √d_h) for the neighbours, -inf elsewhere; the temperature divides them.
- optional (`exclusive_targets`, not in the paper): the logits also mask every neighbour that a
  robot earlier in the buffer is heading to, unless that leaves none (`unclaimed_slots`). Only
  the final logits: the glimpse still sees every neighbour, so the rule can be switched on for
  a model trained without it (the plugin's `targets`). Why: a second robot sent to a node that
  one is already heading to mostly makes a visit that resets almost no idleness (docs/learned.md,
  "Exclusive targets").

No parameter is sized by M or N: one model runs on any map and team size. Heads are split and
merged per sample (B stays the leading axis everywhere), so samples of a batch never mix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from patrol_policy.features import DecisionInputs, MapContext
from patrol_policy.net_config import NetConfig


@dataclass
class GraphTensors:
    gat_idx: torch.Tensor  # (M, S) self + neighbours
    gat_mask: torch.Tensor  # (M, S)
    nbr_idx: torch.Tensor  # (M, D)
    nbr_mask: torch.Tensor  # (M, D)

    @classmethod
    def from_context(cls, ctx: MapContext) -> "GraphTensors":
        return cls(torch.from_numpy(ctx.gat_idx), torch.from_numpy(ctx.gat_mask),
                   torch.from_numpy(ctx.nbr_idx), torch.from_numpy(ctx.nbr_mask))


@dataclass
class InputTensors:
    x: torch.Tensor
    own: torch.Tensor
    buf_target: torch.Tensor
    buf_feat: torch.Tensor
    buf_len: torch.Tensor
    time: torch.Tensor | None = None

    @classmethod
    def from_numpy(cls, d: DecisionInputs) -> "InputTensors":
        return cls(torch.from_numpy(d.x), torch.from_numpy(d.own), torch.from_numpy(d.buf_target),
                   torch.from_numpy(d.buf_feat), torch.from_numpy(d.buf_len),
                   None if d.time is None else torch.from_numpy(d.time))

    def index(self, idx) -> "InputTensors":
        return InputTensors(self.x[idx], self.own[idx], self.buf_target[idx], self.buf_feat[idx],
                            self.buf_len[idx], None if self.time is None else self.time[idx])


class GATBlock(nn.Module):
    def __init__(self, d: int, heads: int, d_ff: int):
        super().__init__()
        self.heads = heads
        self.W = nn.Linear(d, d * heads, bias=False)
        # σ: one linear layer on the pair [W h_i ; W h_j], split into its two halves
        self.a_dst = nn.Parameter(torch.empty(heads, d))
        self.a_src = nn.Parameter(torch.empty(heads, d))
        self.a_bias = nn.Parameter(torch.zeros(heads))
        nn.init.xavier_uniform_(self.a_dst)
        nn.init.xavier_uniform_(self.a_src)
        self.ln_att = nn.LayerNorm(d)
        self.ff1 = nn.Linear(d, d_ff)
        self.proj1 = nn.Linear(d_ff, d)
        self.ln_ff1 = nn.LayerNorm(d)
        self.ff2 = nn.Linear(d, d)
        self.ln_ff2 = nn.LayerNorm(d)

    def attention(self, h: torch.Tensor, graph: GraphTensors) -> torch.Tensor:
        # The same arithmetic as scoring every pair (i, j), masking to N(i) and averaging the
        # heads' alpha_k @ (W^k h), arranged for a CPU, where batched small matmuls and passes
        # over (B, K, M, M) cost most of a training update (updates 1.7-1.9x faster,
        # benchmarks/bench_attention.py; checked against the formula written out pair by pair,
        # tests/policy/test_network.py):
        # - a^k . W^k h = (W^k^T a^k) . h, so both scores of all heads come from one (d -> 2K) map
        #   of h, and W h itself is never formed;
        # - the ReLU and the softmax run over each node's S = 1 + max degree attention slots,
        #   not over all M nodes;
        # - mean_k sum_j alpha_kij W^k h_j = sum_k W^k (sum_j alpha_kij h_j) / K: the weights,
        #   scattered back onto the M nodes, mix h with one matmul per sample, then one linear
        #   layer applies all the W^k at once.
        B, M, d = h.shape
        K, S = self.heads, graph.gat_idx.shape[1]
        w = self.W.weight.view(K, d, d)  # W^k, (out, in)
        score_maps = torch.cat([torch.einsum("ko,koi->ki", self.a_dst, w),
                                torch.einsum("ko,koi->ki", self.a_src, w)])  # (2K, d)
        # (M, B, 2K): a_dst^k . W^k h_m, then a_src^k . W^k h_m
        scores = (h @ score_maps.T).transpose(0, 1)
        # slot axis first: a softmax over a short last axis is several times slower on a CPU;
        # index_select, not indexing, whose backward (an accumulating index_put) is 4x slower
        src = scores[:, :, K:].index_select(0, graph.gat_idx.T.reshape(-1)).view(S, M, B, K)
        e = F.relu(scores[None, :, :, :K] + src + self.a_bias)
        e = e.masked_fill(~graph.gat_mask.T[:, :, None, None], float("-inf"))  # (S, M, B, K)
        alpha = torch.softmax(e, dim=0).permute(2, 1, 3, 0)  # (B, M, K, S); padded slots get 0
        slots = graph.gat_idx[None, :, None, :].expand(B, M, K, S)
        alpha_full = torch.zeros(B, M, K, M, dtype=h.dtype).scatter_add(-1, slots, alpha)
        mixed = (alpha_full.view(B, M * K, M) @ h).view(B, M, K * d)  # sum_j alpha_kij h_j
        return mixed @ (w.transpose(1, 2).reshape(K * d, d) / K)  # heads averaged -> (B, M, d)

    def forward(self, h: torch.Tensor, graph: GraphTensors) -> torch.Tensor:
        h = self.ln_att(h + self.attention(h, graph))
        h = self.ln_ff1(h + self.proj1(F.relu(self.ff1(h))))
        return self.ln_ff2(h + self.ff2(h))


class MHA(nn.Module):
    """Multi-head attention with a key mask; heads split and merged per sample."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(d, d)
        self.k = nn.Linear(d, d)
        self.v = nn.Linear(d, d)
        self.o = nn.Linear(d, d)

    def forward(self, query, keys, key_mask):
        B, Lq, d = query.shape
        Lk = keys.shape[1]
        h = self.heads
        q = self.q(query).view(B, Lq, h, d // h).transpose(1, 2)
        k = self.k(keys).view(B, Lk, h, d // h).transpose(1, 2)
        v = self.v(keys).view(B, Lk, h, d // h).transpose(1, 2)
        # plain softmax attention: for a handful of keys it is faster on a CPU than the fused
        # kernel; every query has at least one valid key (start token / a neighbour)
        scores = (q @ k.transpose(-1, -2)) / math.sqrt(d // h)
        scores = scores.masked_fill(~key_mask[:, None, None, :], float("-inf"))
        out = torch.softmax(scores, -1) @ v
        return self.o(out.transpose(1, 2).reshape(B, Lq, d))


class GlobalBlock(nn.Module):
    """Self-attention over every node, then a ReLU feed-forward layer; skip + layer norm on both."""

    def __init__(self, d: int, heads: int, d_ff: int):
        super().__init__()
        self.att = MHA(d, heads)
        self.ln_att = nn.LayerNorm(d)
        self.ff1 = nn.Linear(d, d_ff)
        self.proj1 = nn.Linear(d_ff, d)
        self.ln_ff = nn.LayerNorm(d)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        every = torch.ones(h.shape[0], h.shape[1], dtype=torch.bool)
        h = self.ln_att(h + self.att(h, h, every))
        return self.ln_ff(h + self.proj1(F.relu(self.ff1(h))))


class GatMatNet(nn.Module):
    def __init__(self, cfg: NetConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        if d % cfg.heads:
            raise ValueError(f"d_model {d} is not a multiple of heads {cfg.heads}")
        self.embed = nn.Linear(cfg.in_features, d)
        self.blocks = nn.ModuleList(GATBlock(d, cfg.heads, cfg.d_ff) for _ in range(cfg.gat_blocks))
        self.global_blocks = nn.ModuleList(GlobalBlock(d, cfg.heads, cfg.d_ff)
                                           for _ in range(cfg.global_blocks))
        self.value_head = nn.Sequential(nn.Linear(2 * d + int(cfg.critic_time), d), nn.ReLU(),
                                        nn.Linear(d, 1))
        # decoder
        self.start = nn.Parameter(torch.zeros(d))
        self.action_embed = nn.Linear(d + 2, d)
        self.buf_att = MHA(d, cfg.heads)
        self.ln_buf = nn.LayerNorm(d)
        self.join_att = MHA(d, cfg.heads)
        self.ln_join = nn.LayerNorm(d)
        self.context = nn.Linear(2 * d, d)
        self.glimpse = MHA(d, cfg.heads)
        self.q_final = nn.Linear(d, d, bias=False)
        self.k_final = nn.Linear(d, d, bias=False)

    # -- encoder / critic ----------------------------------------------------------------------
    def encode(self, x: torch.Tensor, graph: GraphTensors) -> torch.Tensor:
        h = self.embed(x)
        for block in self.blocks:
            h = block(h, graph)
        for block in self.global_blocks:
            h = block(h)
        return h

    @staticmethod
    def _own(h: torch.Tensor, own: torch.Tensor) -> torch.Tensor:
        return h[torch.arange(h.shape[0]), own]

    def value(self, h: torch.Tensor, own: torch.Tensor, time: torch.Tensor | None = None) -> torch.Tensor:
        parts = [h.mean(1), self._own(h, own)]
        if self.cfg.critic_time:
            if time is None:
                raise ValueError("this critic reads the decision time (critic_time): inputs have none")
            parts.append(time.to(h.dtype)[:, None])
        return self.value_head(torch.cat(parts, -1)).squeeze(-1)

    # -- decoder (actor) -----------------------------------------------------------------------
    def logits(self, h: torch.Tensor, inp: InputTensors, graph: GraphTensors) -> torch.Tensor:
        """Unscaled masked logits (B, D) over the neighbour slots of each robot's node."""
        B, M, d = h.shape
        L = inp.buf_target.shape[1]
        rows = torch.arange(B)
        tok = self.action_embed(torch.cat([h[rows[:, None], inp.buf_target], inp.buf_feat], -1))
        seq = torch.cat([self.start.expand(B, 1, d), tok], 1)  # (B, L+1, d)
        valid = torch.cat([torch.ones(B, 1, dtype=torch.bool),
                           torch.arange(L)[None, :] < inp.buf_len[:, None]], 1)
        seq = self.ln_buf(seq + self.buf_att(seq, seq, valid))
        seq = seq.masked_fill(~valid[..., None], 0.0)  # padded slots carry nothing forward
        hp = self.ln_join(h + self.join_att(h, seq, valid))  # h'_1..h'_M
        hc = self.context(torch.cat([hp.mean(1), hp[rows, inp.own]], -1))[:, None, :]
        nbr = graph.nbr_idx[inp.own]  # (B, D)
        nmask = graph.nbr_mask[inp.own]
        hn = hp[rows[:, None], nbr]  # (B, D, d)
        g = self.glimpse(hc, hn, nmask)  # (B, 1, d)
        q = self.q_final(g)  # (B, 1, d)
        k = self.k_final(hn)  # (B, D, d)
        u = self.cfg.tanh_clip * torch.tanh((q * k).sum(-1) / math.sqrt(d))
        if self.cfg.exclusive_targets:
            nmask = unclaimed_slots(nbr, nmask, inp.buf_target, inp.buf_len)
        return u.masked_fill(~nmask, float("-inf"))

    def forward(self, inp: InputTensors, graph: GraphTensors):
        h = self.encode(inp.x, graph)
        return self.logits(h, inp, graph), self.value(h, inp.own, inp.time)


def unclaimed_slots(nbr: torch.Tensor, nmask: torch.Tensor, buf_target: torch.Tensor,
                    buf_len: torch.Tensor) -> torch.Tensor:
    """The neighbour slots (B, D) that no buffer entry is heading to: of `nmask`, those whose
    node `nbr` is not among the first `buf_len` targets of the buffer; all of `nmask` where
    that would leave none (a robot always has a move)."""
    L = buf_target.shape[1]
    in_buffer = torch.arange(L)[None, :] < buf_len[:, None]  # (B, L)
    claimed = ((nbr[:, :, None] == buf_target[:, None, :]) & in_buffer[:, None, :]).any(-1)
    free = nmask & ~claimed
    return torch.where(free.any(-1, keepdim=True), free, nmask)


def action_probs(logits: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
    return torch.softmax(logits / temperature, dim=-1)


def count_parameters(net: nn.Module) -> int:
    return int(sum(p.numel() for p in net.parameters()))


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % (2**32))

"""Inference of `GatMatNet` in numpy, for the plugin's single decisions and training rollouts.

A robot decides one action at a time, and a training rollout asks for 16 decisions at once.
Through torch each of the ~100 tiny operators of one forward pass costs tens of microseconds
of dispatch, which is most of a decision (and two thirds of a rollout); the same arithmetic on
numpy arrays costs a few. This module mirrors `GatMatNet.encode` / `logits` / `value` for a
batch of B decisions (B = 1 for the plugin) using that network's weights (float32, same
formulas, same order); tests/policy/test_fast_forward.py checks it against the torch network on
many random states. Gradients (the PPO update) use the torch network itself.
"""

from __future__ import annotations

import math

import numpy as np

from patrol_policy.net_config import NetConfig


def _layer_norm(x, p, eps=1e-5):
    # np.add.reduce rather than .mean(): the same sums without .mean()'s Python-level wrapper,
    # which was a third of a decision's time (22 layer norms per decision)
    n = x.shape[-1]
    centred = x - np.add.reduce(x, axis=-1, keepdims=True) / n
    var = np.add.reduce(centred * centred, axis=-1, keepdims=True) / n
    return centred / np.sqrt(var + eps) * p["weight"] + p["bias"]


def _linear(x, p):
    # one (rows, in) @ (in, out) product: numpy runs a matmul of a 3-D array as one small
    # product per leading index, 2-3x slower at a rollout's (16, 25, d)
    y = x.reshape(-1, x.shape[-1]) @ p["weight"].T
    y = y.reshape(*x.shape[:-1], y.shape[-1])
    return y + p["bias"] if "bias" in p else y


def _relu_ff_block(h, p, norm: str):
    """LayerNorm(h + proj1(ReLU(ff1(h)))): the ReLU feed-forward sub-layer of a GAT block and of
    an all-node block."""
    return _layer_norm(h + _linear(np.maximum(_linear(h, p["ff1"]), 0), p["proj1"]), p[norm])


def _softmax(x, axis=-1):
    z = x - np.max(x, axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


def _unclaimed_slots(nbr, nmask, buf_target, buf_len):
    """network.unclaimed_slots on numpy arrays."""
    in_buffer = np.arange(buf_target.shape[1])[None, :] < buf_len[:, None]
    claimed = ((nbr[:, :, None] == buf_target[:, None, :]) & in_buffer[:, None, :]).any(-1)
    free = nmask & ~claimed
    return np.where(free.any(-1, keepdims=True), free, nmask)


class NumpyGatMat:
    """The network of shape `cfg` with `weights`, its state dict as float32 arrays (from a
    torch network: `from_net`; from an inference model file: inference_model.py)."""

    def __init__(self, cfg: NetConfig, weights: dict[str, np.ndarray]):
        self.cfg = cfg
        self.p = _nest({k: np.asarray(v, dtype=np.float32) for k, v in weights.items()})
        # the GAT blocks' weights in the arrangement of `GATBlock.attention`, combined once
        K, d = cfg.heads, cfg.d_model
        for b in range(cfg.gat_blocks):
            p = self.p["blocks"][str(b)]
            w = p["W"]["weight"].reshape(K, d, d)  # W^k, (out, in)
            # (2K, d): a_dst^k . W^k h, then a_src^k . W^k h, as one linear map of h
            p["scores"] = {"weight": np.concatenate([np.einsum("ko,koi->ki", p["a_dst"], w),
                                                     np.einsum("ko,koi->ki", p["a_src"], w)])}
            # Σ_k W^k (·)_k / K on the heads' mixed inputs, (K d) -> d, as (out, in)
            p["mix"] = {"weight": np.ascontiguousarray(w.transpose(1, 0, 2).reshape(d, K * d) / K)}

    @classmethod
    def from_net(cls, net) -> "NumpyGatMat":
        """The mirror of a torch `GatMatNet`, with its present weights."""
        return cls(net.cfg, state_arrays(net))

    def _mha(self, p, query, keys, key_mask, heads):
        """query (B, Lq, d), keys (B, Lk, d), key_mask (B, Lk)."""
        B, Lq, d = query.shape
        Lk = keys.shape[1]
        dh = d // heads
        q = _linear(query, p["q"]).reshape(B, Lq, heads, dh).transpose(0, 2, 1, 3)
        k = _linear(keys, p["k"]).reshape(B, Lk, heads, dh).transpose(0, 2, 3, 1)
        v = _linear(keys, p["v"]).reshape(B, Lk, heads, dh).transpose(0, 2, 1, 3)
        s = (q @ k) / math.sqrt(dh)  # (B, heads, Lq, Lk)
        s = np.where(key_mask[:, None, None, :], s, -np.inf)
        out = _softmax(s) @ v  # (B, heads, Lq, dh)
        return _linear(out.transpose(0, 2, 1, 3).reshape(B, Lq, d), p["o"])

    def encode(self, x: np.ndarray, gat_idx: np.ndarray, gat_mask: np.ndarray) -> np.ndarray:
        """x (B, M, F) -> node embeddings (B, M, d); gat_idx / gat_mask (M, S): each node's
        attention slots (itself, then its neighbours, padded), as in `MapContext`."""
        K = self.cfg.heads
        h = _linear(x, self.p["embed"])
        B, M, d = h.shape
        padded = ~gat_mask.T[:, :, None, None]  # (S, M, 1, 1)
        for b in range(self.cfg.gat_blocks):
            p = self.p["blocks"][str(b)]
            # slot axis first, as in `GATBlock.attention`: reductions over a short last axis
            # are several times slower, in numpy too
            scores = _linear(h, p["scores"]).transpose(1, 0, 2)  # (M, B, 2K)
            e = np.maximum(scores[None, :, :, :K] + scores[gat_idx.T, :, K:] + p["a_bias"], 0)
            e = np.where(padded, -np.inf, e)  # (S, M, B, K)
            e = np.exp(e - e.max(0))
            alpha = (e / e.sum(0)).transpose(2, 1, 3, 0)  # (B, M, K, S); padded slots get 0
            mixed = alpha @ h[:, gat_idx]  # gathered slots, no scatter: (B, M, K, d)
            h = _layer_norm(h + _linear(mixed.reshape(B, M, K * d), p["mix"]), p["ln_att"])
            h = _relu_ff_block(h, p, "ln_ff1")
            h = _layer_norm(h + _linear(h, p["ff2"]), p["ln_ff2"])
        every = np.ones((B, M), dtype=bool)
        for b in range(self.cfg.global_blocks):
            p = self.p["global_blocks"][str(b)]
            h = _layer_norm(h + self._mha(p["att"], h, h, every, K), p["ln_att"])
            h = _relu_ff_block(h, p, "ln_ff")
        return h

    def logits(self, h, own, buf_target, buf_feat, buf_len, nbr_idx, nbr_mask,
               exclusive: bool | None = None) -> np.ndarray:
        """Masked logits (B, D) over the neighbour slots of each decision's node `own` (B,);
        the buffers as in `DecisionInputs`: buf_target (B, L), buf_feat (B, L, 2), buf_len (B,).
        `exclusive` masks the slots claimed in the buffer as well (network.unclaimed_slots);
        None = as the network's `exclusive_targets`."""
        p, heads = self.p, self.cfg.heads
        B, M, d = h.shape
        L = buf_target.shape[1]
        rows = np.arange(B)
        tok = _linear(np.concatenate([h[rows[:, None], buf_target], buf_feat], -1),
                      p["action_embed"])
        seq = np.concatenate([np.broadcast_to(p["start"], (B, 1, d)), tok], 1)
        valid = np.concatenate([np.ones((B, 1), dtype=bool),
                                np.arange(L)[None, :] < buf_len[:, None]], 1)
        seq = _layer_norm(seq + self._mha(p["buf_att"], seq, seq, valid, heads), p["ln_buf"])
        seq = np.where(valid[..., None], seq, 0.0)
        hp = _layer_norm(h + self._mha(p["join_att"], h, seq, valid, heads), p["ln_join"])
        hc = _linear(np.concatenate([hp.mean(1), hp[rows, own]], -1), p["context"])[:, None, :]
        nbr = nbr_idx[own]  # (B, D)
        nmask = nbr_mask[own]
        hn = hp[rows[:, None], nbr]  # (B, D, d)
        g = self._mha(p["glimpse"], hc, hn, nmask, heads)  # (B, 1, d)
        q = _linear(g, p["q_final"])
        k = _linear(hn, p["k_final"])
        u = self.cfg.tanh_clip * np.tanh((q * k).sum(-1) / math.sqrt(d))
        if self.cfg.exclusive_targets if exclusive is None else exclusive:
            nmask = _unclaimed_slots(nbr, nmask, buf_target, buf_len)
        return np.where(nmask, u, -np.inf)

    def probe(self) -> None:
        """One decision and value on a 3-node path: raises KeyError, ValueError, IndexError or
        TypeError where the weights lack a tensor or one has the wrong shape, so that a file
        fails on reading rather than at its first decision."""
        x = np.zeros((1, 3, self.cfg.in_features), dtype=np.float32)
        gat_idx = np.array([[0, 1, 0], [1, 0, 2], [2, 1, 2]])  # itself, then its neighbours
        gat_mask = np.array([[True, True, False], [True, True, True], [True, True, False]])
        nbr_idx, nbr_mask = np.array([[1, 1], [0, 2], [1, 1]]), gat_mask[:, 1:]
        h = self.encode(x, gat_idx, gat_mask)
        own, buf_len = np.array([1]), np.array([1])
        self.logits(h, own, np.zeros((1, 1), dtype=np.int64), np.zeros((1, 1, 2), np.float32),
                    buf_len, nbr_idx, nbr_mask)
        self.value(h, own, np.zeros(1, dtype=np.float32))

    def value(self, h, own, time=None) -> np.ndarray:
        """V(o) (B,) of the critic for node embeddings h (B, M, d)."""
        parts = [h.mean(1), h[np.arange(h.shape[0]), own]]
        if self.cfg.critic_time:
            if time is None:
                raise ValueError("this critic reads the decision time (critic_time): inputs have none")
            parts.append(time.astype(h.dtype)[:, None])
        p = self.p["value_head"]
        hidden = np.maximum(_linear(np.concatenate(parts, -1), p["0"]), 0)
        return _linear(hidden, p["2"])[:, 0]


def state_arrays(net) -> dict[str, np.ndarray]:
    """A torch network's state dict as float32 numpy arrays."""
    return {k: v.detach().cpu().numpy().astype(np.float32) for k, v in net.state_dict().items()}


class _Weights(dict):
    """One module's weights by name; a missing one raises KeyError with its dotted name in the
    state dict (`blocks.0.W.weight`), so that an error says which weight a file lacks."""

    def __init__(self, prefix: str = ""):
        super().__init__()
        self.prefix = prefix

    def __missing__(self, key):
        raise KeyError(f"{self.prefix}{key}")


def _nest(flat: dict) -> dict:
    out = _Weights()
    for key, v in flat.items():
        parts = key.split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            if part not in node:
                node[part] = _Weights(".".join(parts[:i + 1]) + ".")
            node = node[part]
        node[parts[-1]] = v
    return out

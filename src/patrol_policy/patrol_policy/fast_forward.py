"""Single-decision inference of `GatMatNet` in numpy.

A robot decides one action at a time. Through torch each of the ~100 tiny operators of one
forward pass costs tens of microseconds of dispatch, which is most of a decision; the same
arithmetic on numpy arrays of (M, d) costs a few. This module mirrors `GatMatNet.encode` /
`logits` for batch size 1 using that network's weights (float32, same formulas, same order);
tests/policy/test_fast_forward.py checks it against the torch network on many random states.
Training and batched rollouts use the torch network itself.
"""

from __future__ import annotations

import math

import numpy as np

from patrol_policy.network import GatMatNet


def _layer_norm(x, p, eps=1e-5):
    # np.add.reduce rather than .mean(): the same sums without .mean()'s Python-level wrapper,
    # which was a third of a decision's time (22 layer norms per decision)
    n = x.shape[-1]
    centred = x - np.add.reduce(x, axis=-1, keepdims=True) / n
    var = np.add.reduce(centred * centred, axis=-1, keepdims=True) / n
    return centred / np.sqrt(var + eps) * p["weight"] + p["bias"]


def _linear(x, p):
    y = x @ p["weight"].T
    return y + p["bias"] if "bias" in p else y


def _relu_ff_block(h, p, norm: str):
    """LayerNorm(h + proj1(ReLU(ff1(h)))): the ReLU feed-forward sub-layer of a GAT block and of
    an all-node block."""
    return _layer_norm(h + _linear(np.maximum(_linear(h, p["ff1"]), 0), p["proj1"]), p[norm])


def _softmax(x, axis=-1):
    z = x - np.max(x, axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


class NumpyGatMat:
    def __init__(self, net: GatMatNet):
        self.cfg = net.cfg
        sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in net.state_dict().items()}
        self.p = _nest(sd)
        # the GAT blocks' weights in the arrangement of `GATBlock.attention`, combined once
        K, d = net.cfg.heads, net.cfg.d_model
        for b in range(net.cfg.gat_blocks):
            p = self.p["blocks"][str(b)]
            w = p["W"]["weight"].reshape(K, d, d)  # W^k, (out, in)
            p["score_maps"] = np.concatenate([np.einsum("ko,koi->ki", p["a_dst"], w),
                                              np.einsum("ko,koi->ki", p["a_src"], w)])
            p["mix"] = w.transpose(0, 2, 1).reshape(K * d, d) / K

    def _mha(self, p, query, keys, key_mask, heads):
        Lq, d = query.shape
        Lk = keys.shape[0]
        dh = d // heads
        q = _linear(query, p["q"]).reshape(Lq, heads, dh).transpose(1, 0, 2)
        k = _linear(keys, p["k"]).reshape(Lk, heads, dh).transpose(1, 0, 2)
        v = _linear(keys, p["v"]).reshape(Lk, heads, dh).transpose(1, 0, 2)
        s = (q @ k.transpose(0, 2, 1)) / math.sqrt(dh)
        s = np.where(key_mask[None, None, :], s, -np.inf)
        out = _softmax(s) @ v  # (heads, Lq, dh)
        return _linear(out.transpose(1, 0, 2).reshape(Lq, d), p["o"])

    def encode(self, x: np.ndarray, gat_idx: np.ndarray, gat_mask: np.ndarray) -> np.ndarray:
        """x (M, F) -> node embeddings (M, d); gat_idx / gat_mask (M, S): each node's attention
        slots (itself, then its neighbours, padded), as in `MapContext`."""
        K = self.cfg.heads
        h = _linear(x, self.p["embed"])
        M, d = h.shape
        for b in range(self.cfg.gat_blocks):
            p = self.p["blocks"][str(b)]
            scores = h @ p["score_maps"].T  # (M, 2K)
            e = np.maximum(scores[:, :K, None] + scores[gat_idx, K:].transpose(0, 2, 1)
                           + p["a_bias"][:, None], 0)  # (M, K, S)
            alpha = _softmax(np.where(gat_mask[:, None, :], e, -np.inf))
            mixed = np.einsum("mks,msd->mkd", alpha, h[gat_idx])  # one sample: gather, no scatter
            h = _layer_norm(h + mixed.reshape(M, K * d) @ p["mix"], p["ln_att"])
            h = _relu_ff_block(h, p, "ln_ff1")
            h = _layer_norm(h + _linear(h, p["ff2"]), p["ln_ff2"])
        every = np.ones(M, dtype=bool)
        for b in range(self.cfg.global_blocks):
            p = self.p["global_blocks"][str(b)]
            h = _layer_norm(h + self._mha(p["att"], h, h, every, K), p["ln_att"])
            h = _relu_ff_block(h, p, "ln_ff")
        return h

    def logits(self, h, own, buf_target, buf_feat, buf_len, nbr_idx, nbr_mask) -> np.ndarray:
        """Masked logits (D,) over the neighbour slots of `own` for one decision."""
        p, heads = self.p, self.cfg.heads
        d = h.shape[1]
        L = buf_target.shape[0]
        tok = _linear(np.concatenate([h[buf_target], buf_feat], -1), p["action_embed"])
        seq = np.concatenate([p["start"][None, :], tok], 0)
        valid = np.concatenate([[True], np.arange(L) < buf_len])
        seq = _layer_norm(seq + self._mha(p["buf_att"], seq, seq, valid, heads), p["ln_buf"])
        seq = np.where(valid[:, None], seq, 0.0)
        hp = _layer_norm(h + self._mha(p["join_att"], h, seq, valid, heads), p["ln_join"])
        hc = _linear(np.concatenate([hp.mean(0), hp[own]]), p["context"])[None, :]
        nbr = nbr_idx[own]
        nmask = nbr_mask[own]
        hn = hp[nbr]
        g = self._mha(p["glimpse"], hc, hn, nmask, heads)  # (1, d)
        q = _linear(g, p["q_final"])
        k = _linear(hn, p["k_final"])
        u = self.cfg.tanh_clip * np.tanh((q * k).sum(-1) / math.sqrt(d))
        return np.where(nmask, u, -np.inf)


def _nest(flat: dict) -> dict:
    out: dict = {}
    for key, v in flat.items():
        parts = key.split(".")
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = v
    return out

"""Structural properties of the GAT encoder and the MAT decoder."""

import numpy as np
import pytest
import torch

from patrol_policy.features import decision_inputs, map_context
from patrol_policy.network import GATBlock, GraphTensors, InputTensors, action_probs

from policy_support import make_net, random_decisions


@pytest.mark.parametrize("feature_set", ["paper", "extended", "history", "spread", "lookahead", "visits"])
@pytest.mark.parametrize("mapname,robots", [("grid", 3), ("irregular", 4), ("strip", 2)])
def test_masking_never_gives_mass_to_a_non_neighbour(feature_set, mapname, robots, request):
    from patrol_sim.maps import load_map

    m = load_map(mapname)
    ctx = map_context(m, robots)
    graph = GraphTensors.from_context(ctx)
    net = make_net(feature_set, seed=3)
    inp = decision_inputs(ctx, feature_set, robots, random_decisions(m, robots, 200, seed=7))
    with torch.no_grad():
        logits, _ = net(InputTensors.from_numpy(inp), graph)
    for temp in (0.25, 1.0, 4.0):
        probs = action_probs(logits, temp).numpy()
        mask = ctx.nbr_mask[inp.own]
        assert np.all(probs[~mask] == 0.0)
        assert np.all(probs[mask] > 0.0)
        np.testing.assert_allclose(probs.sum(1), 1.0, rtol=1e-5)
    # the slots map to the real neighbours of the robot's node, nothing else
    for b in range(len(inp.own)):
        slots = np.flatnonzero(ctx.nbr_mask[inp.own[b]])
        assert sorted(ctx.nbr_idx[inp.own[b], slots]) == sorted(m.neighbours[inp.own[b]])


def test_one_gat_block_is_local(grid):
    ctx = map_context(grid, 3)
    graph = GraphTensors.from_context(ctx)
    torch.manual_seed(0)
    block = GATBlock(16, 4, 32).eval()
    h = torch.randn(1, grid.num_patrol, 16)
    base = block(h, graph)[0]
    for i in (0, 7, 12):
        near = {i, *grid.neighbours[i]}
        for j in range(grid.num_patrol):
            h2 = h.clone()
            h2[0, j] += torch.randn(16) * 3
            changed = not torch.allclose(block(h2, graph)[0, i], base[i], atol=1e-6)
            assert changed == (j in near), (i, j)


@pytest.mark.parametrize("mapname", ["grid", "irregular"])
def test_gat_attention_is_the_papers_formula(mapname):
    """The block's CPU-arranged attention (network.py) against the formula written out pair by
    pair: e_kij = ReLU(a_dst^k . W^k h_i + a_src^k . W^k h_j + b_k) for j in {i} + N(i),
    alpha_kij = softmax over those j, out_i = mean_k sum_j alpha_kij W^k h_j (float64 loops).
    irregular's nodes have different degrees, so padded slots are exercised too."""
    from patrol_sim.maps import load_map

    m = load_map(mapname)
    graph = GraphTensors.from_context(map_context(m, 2))
    torch.manual_seed(4)
    block = GATBlock(8, 3, 16)
    with torch.no_grad():
        block.a_bias.normal_()  # zero at init: make the bias count
    h = torch.randn(2, m.num_patrol, 8)
    with torch.no_grad():
        got = block.attention(h, graph).numpy()
    W = block.W.weight.detach().double().numpy().reshape(3, 8, 8)
    a_dst, a_src = block.a_dst.detach().double().numpy(), block.a_src.detach().double().numpy()
    bias = block.a_bias.detach().double().numpy()
    for b in range(2):
        hb = h[b].double().numpy()
        for i in range(m.num_patrol):
            group = [i, *m.neighbours[i]]
            out = np.zeros(8)
            for k in range(3):
                e = np.array([max(0.0, a_dst[k] @ W[k] @ hb[i] + a_src[k] @ W[k] @ hb[j] + bias[k])
                              for j in group])
                alpha = np.exp(e - e.max()) / np.exp(e - e.max()).sum()
                out += sum(a * (W[k] @ hb[j]) for a, j in zip(alpha, group)) / 3
            np.testing.assert_allclose(got[b, i], out, atol=1e-5)


def test_a_global_block_sees_every_node(grid):
    """The optional all-node block is what the GAT blocks are not: after it (on top of one GAT
    block) every node's embedding depends on every node, however far; without it, a node 8 hops
    away changes nothing."""
    ctx = map_context(grid, 3)
    graph = GraphTensors.from_context(ctx)
    net = make_net("extended", seed=1, global_blocks=1)
    torch.manual_seed(2)
    x = torch.randn(1, grid.num_patrol, 7)
    with torch.no_grad():
        base = net.encode(x, graph)[0]
        for j in (0, 12, 24):
            x2 = x.clone()
            x2[0, j] += 3.0
            moved = (net.encode(x2, graph)[0] - base).abs().amax(-1)
            assert (moved > 1e-6).all(), j  # node 0 moves with node 24, 8 hops away
    local = make_net("extended", seed=1)
    with torch.no_grad():
        x2 = x.clone()
        x2[0, 24] += 3.0
        assert torch.allclose(local.encode(x2, graph)[0, 0], local.encode(x, graph)[0, 0])


@pytest.mark.parametrize("global_blocks", [0, 1])
def test_batch_independence(grid_batch, global_blocks):
    ctx, inp, graph = grid_batch
    net = make_net(global_blocks=global_blocks)
    t = InputTensors.from_numpy(inp)
    with torch.no_grad():
        logits, value = net(t, graph)
        # each sample alone gives the same as inside the batch
        for b in (0, 5, 63):
            l1, v1 = net(t.index(slice(b, b + 1)), graph)
            torch.testing.assert_close(l1[0], logits[b], rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(v1[0], value[b], rtol=1e-5, atol=1e-5)
        # scrambling every other sample leaves sample 0 alone
        t2 = t.index(slice(None))
        t2.x = t.x.clone()
        t2.x[1:] = torch.rand_like(t2.x[1:]) * 5
        t2.buf_target = t.buf_target.clone()
        t2.buf_target[1:] = torch.randint(0, ctx.num_patrol, t2.buf_target[1:].shape)
        l2, v2 = net(t2, graph)
    torch.testing.assert_close(l2[0], logits[0], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(v2[0], value[0], rtol=1e-5, atol=1e-5)
    assert not torch.allclose(l2[1:], logits[1:])


@pytest.mark.parametrize("gat_blocks,global_blocks", [(2, 0), (1, 1)])
def test_encoder_is_permutation_equivariant(grid_batch, gat_blocks, global_blocks):
    ctx, inp, graph = grid_batch
    net = make_net(gat_blocks=gat_blocks, global_blocks=global_blocks)
    M = ctx.num_patrol
    perm = np.random.default_rng(0).permutation(M)  # new node k is old node perm[k]
    inv = np.argsort(perm)
    # the same graph with its nodes relabelled: rows move with their node, entries are renamed
    graph_p = GraphTensors(*(torch.from_numpy(a) for a in (
        inv[graph.gat_idx.numpy()[perm]], graph.gat_mask.numpy()[perm],
        inv[graph.nbr_idx.numpy()[perm]], graph.nbr_mask.numpy()[perm])))
    x = torch.from_numpy(inp.x[:8])
    with torch.no_grad():
        h = net.encode(x, graph)
        hp = net.encode(x[:, perm], graph_p)
        own = torch.from_numpy(inp.own[:8])
        v = net.value(h, own)
        vp = net.value(hp, torch.from_numpy(inv[inp.own[:8]]))
    torch.testing.assert_close(hp, h[:, perm], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(vp, v, rtol=1e-5, atol=1e-5)


def test_decoder_is_causal_in_the_buffer(irregular):
    """A robot's distribution depends only on the buffer entries before it: padded slots past
    buf_len (where later robots would be) change nothing; a real earlier entry does."""
    ctx = map_context(irregular, 4)
    graph = GraphTensors.from_context(ctx)
    net = make_net(seed=5)
    inp = decision_inputs(ctx, "extended", 4, random_decisions(irregular, 4, 100, seed=2))
    t = InputTensors.from_numpy(inp)
    with torch.no_grad():
        base, _ = net(t, graph)
        later = t.index(slice(None))
        later.buf_target = t.buf_target.clone()
        later.buf_feat = t.buf_feat.clone()
        L = t.buf_target.shape[1]
        pad = torch.arange(L)[None, :] >= t.buf_len[:, None]
        later.buf_target[pad] = torch.randint(0, ctx.num_patrol, (int(pad.sum()),))
        later.buf_feat[pad] = torch.rand(int(pad.sum()), 2) * 3
        after, _ = net(later, graph)
        torch.testing.assert_close(after, base)
        # ... while the entries before it matter
        some = torch.nonzero(t.buf_len > 0).squeeze(1)
        assert len(some) > 10
        earlier = t.index(slice(None))
        earlier.buf_target = t.buf_target.clone()
        earlier.buf_target[some, 0] = (t.buf_target[some, 0] + 3) % ctx.num_patrol
        moved, _ = net(earlier, graph)
    assert not torch.allclose(moved[some], base[some])


def test_no_layer_is_sized_by_map_or_team(grid, irregular):
    """One network runs on maps of different sizes and team sizes."""
    net = make_net()
    for m, robots in ((grid, 3), (irregular, 4), (irregular, 1), (grid, 7)):
        ctx = map_context(m, robots)
        inp = decision_inputs(ctx, "extended", robots, random_decisions(m, robots, 5, seed=4))
        with torch.no_grad():
            logits, value = net(InputTensors.from_numpy(inp), GraphTensors.from_context(ctx))
        assert logits.shape == (5, ctx.nbr_idx.shape[1]) and torch.isfinite(value).all()


def test_temperature_sharpens_and_flattens(grid_batch):
    ctx, inp, graph = grid_batch
    net = make_net()
    with torch.no_grad():
        logits, _ = net(InputTensors.from_numpy(inp), graph)

    def entropy(p):
        return -(p * torch.log(p.clamp_min(1e-30))).sum(-1).mean().item()

    e = [entropy(action_probs(logits, t)) for t in (0.25, 1.0, 4.0)]
    assert e[0] < e[1] < e[2]


def test_critic_time_moves_the_value_only(grid_batch):
    """With `critic_time` the value head reads t / T: the value changes with it, the action
    distribution does not, and a critic that needs the time refuses inputs without one."""
    _, inp, graph = grid_batch
    net = make_net("extended", seed=5, critic_time=True)
    early = InputTensors.from_numpy(inp)
    early.time = torch.zeros(len(inp.own))
    late = early.index(slice(None))
    late.time = torch.ones(len(inp.own))
    with torch.no_grad():
        logits_early, value_early = net(early, graph)
        logits_late, value_late = net(late, graph)
    assert torch.equal(logits_early, logits_late)
    assert (value_early - value_late).abs().max().item() > 1e-4
    early.time = None
    with pytest.raises(ValueError, match="critic_time"):
        net(early, graph)
    # the default critic ignores the time, so models trained without it behave as before
    plain = make_net("extended", seed=5)
    with torch.no_grad():
        assert torch.equal(plain(late, graph)[1], plain(early, graph)[1])

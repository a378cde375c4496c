"""The numpy single-decision path of the plugin computes what the torch network computes."""

import numpy as np
import pytest
import torch

from patrol_sim.maps import load_map

from patrol_policy.fast_forward import NumpyGatMat
from patrol_policy.features import decision_inputs, map_context
from patrol_policy.network import GraphTensors, InputTensors

from policy_support import make_net, random_decisions


@pytest.mark.parametrize("mapname,robots,feature_set,blocks,global_blocks,weight", [
    ("grid", 3, "extended", 1, 0, None), ("irregular", 4, "paper", 2, 0, None),
    ("strip", 2, "extended", 1, 0, None), ("irregular", 4, "history", 1, 0, None),
    ("grid", 3, "history", 2, 1, None), ("strip", 2, "paper", 1, 2, None),
    ("grid", 3, "history", 3, 0, 0.55)])
def test_numpy_mirror_matches_torch(mapname, robots, feature_set, blocks, global_blocks, weight):
    m = load_map(mapname)
    ctx = map_context(m, robots)
    graph = GraphTensors.from_context(ctx)
    net = make_net(feature_set, seed=9, gat_blocks=blocks, global_blocks=global_blocks,
                   weight_input=weight is not None)
    # perturb every parameter so that no zero-initialised one hides a mistake
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    fast = NumpyGatMat(net)
    inp = decision_inputs(ctx, feature_set, robots, random_decisions(m, robots, 60, seed=3), weight)
    with torch.no_grad():
        logits, _ = net(InputTensors.from_numpy(inp), graph)
    for b in range(len(inp.own)):
        h = fast.encode(inp.x[b], ctx.gat_idx, ctx.gat_mask)
        u = fast.logits(h, int(inp.own[b]), inp.buf_target[b], inp.buf_feat[b], int(inp.buf_len[b]),
                        ctx.nbr_idx, ctx.nbr_mask)
        ref = logits[b].numpy()
        assert np.array_equal(np.isfinite(u), np.isfinite(ref))
        np.testing.assert_allclose(u[np.isfinite(u)], ref[np.isfinite(ref)], rtol=1e-4, atol=1e-4)

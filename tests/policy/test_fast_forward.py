"""The numpy path (the plugin's single decisions, training rollouts' batches) computes what the
torch network computes."""

import numpy as np
import pytest
import torch

from patrol_sim.maps import load_map

from patrol_policy.fast_forward import NumpyGatMat
from patrol_policy.features import decision_inputs, map_context
from patrol_policy.network import GraphTensors, InputTensors

from policy_support import make_net, random_decisions


@pytest.mark.parametrize("mapname,robots,feature_set,blocks,global_blocks,weight,critic_time", [
    ("grid", 3, "extended", 1, 0, None, False), ("irregular", 4, "paper", 2, 0, None, False),
    ("strip", 2, "extended", 1, 0, None, True), ("irregular", 4, "history", 1, 0, None, False),
    ("grid", 3, "history", 2, 1, None, False), ("strip", 2, "paper", 1, 2, None, False),
    ("grid", 3, "history", 3, 0, 0.55, True), ("grid", 3, "history", 3, 0, None, True)])
def test_numpy_mirror_matches_torch(mapname, robots, feature_set, blocks, global_blocks, weight,
                                    critic_time):
    m = load_map(mapname)
    ctx = map_context(m, robots)
    graph = GraphTensors.from_context(ctx)
    net = make_net(feature_set, seed=9, gat_blocks=blocks, global_blocks=global_blocks,
                   weight_input=weight is not None, critic_time=critic_time)
    # perturb every parameter so that no zero-initialised one hides a mistake
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.1)
    fast = NumpyGatMat.from_net(net)
    inp = decision_inputs(ctx, feature_set, robots, random_decisions(m, robots, 60, seed=3), weight)
    if critic_time:
        inp.time = np.random.default_rng(4).uniform(0, 1, len(inp.own)).astype(np.float32)
    with torch.no_grad():
        logits, value = net(InputTensors.from_numpy(inp), graph)
    ref, ref_value = logits.numpy(), value.numpy()
    h = fast.encode(inp.x, ctx.gat_idx, ctx.gat_mask)  # the whole batch at once (training)
    u = fast.logits(h, inp.own, inp.buf_target, inp.buf_feat, inp.buf_len, ctx.nbr_idx, ctx.nbr_mask)
    assert np.array_equal(np.isfinite(u), np.isfinite(ref))
    np.testing.assert_allclose(u[np.isfinite(u)], ref[np.isfinite(ref)], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(fast.value(h, inp.own, inp.time), ref_value, rtol=1e-4, atol=1e-4)
    for b in range(len(inp.own)):  # one decision at a time (the plugin): the same numbers
        one = slice(b, b + 1)
        h1 = fast.encode(inp.x[one], ctx.gat_idx, ctx.gat_mask)
        u1 = fast.logits(h1, inp.own[one], inp.buf_target[one], inp.buf_feat[one],
                         inp.buf_len[one], ctx.nbr_idx, ctx.nbr_mask)
        assert np.array_equal(np.isfinite(u1[0]), np.isfinite(ref[b]))
        np.testing.assert_allclose(u1[0][np.isfinite(u1[0])], ref[b][np.isfinite(ref[b])],
                                   rtol=1e-4, atol=1e-4)


def test_a_plugin_decision_runs_numpys_blas_on_one_thread_and_gives_the_count_back():
    """On a busy machine a second BLAS thread made each decision several times slower
    (plugin.one_blas_thread); the forward pass runs on one, and the process's setting is the
    same after the decision as before it."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from patrol_sim.engine import Engine
    from patrol_sim.policy import make_policy

    def blas_threads():
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    assert blas_threads(), "numpy's BLAS is not seen by threadpoolctl"
    m = load_map("grid")
    engine = Engine(m, 3, seed=0, steps=0)
    robot = engine.order.arrange(engine.deciding())[0]  # the first robot to decide
    policy = make_policy("gat_mat", m, robot, 3, 0, {"model": "universal"})
    seen = []
    encode = policy.fast.encode
    policy.fast.encode = lambda *a: (seen.append(blas_threads()), encode(*a))[1]
    with threadpool_limits(limits=2, user_api="blas"):  # as numpy has it on a 2-core machine
        policy.decide(engine.observation(), engine.travelling_buffer())
        after = blas_threads()
    assert seen == [[1] * len(after)] and set(after) == {2}

"""Cost of one gat_mat decision (target: at most 5 ms, on the largest reference map too),
next to greedy's in the same process and to the torch forward of the same network.

    .venv/bin/python benchmarks/bench_inference.py [--decisions 2000] [--model PATH|NAME]
        [--map grid --robots 3]

On a map without a bundled model give --model (a file, or a bundled name such as grid_n3: one
network runs on any map), e.g. --map ../shared/reference/patrolling_sim_maps/cumberland.graph
--robots 4 --model grid_n3.

Prints wall and CPU milliseconds per decision (the machine is shared: CPU time is the steadier
figure), and for a model with an idleness prior the same decisions without it.
"""

import argparse
import sys
import time

import numpy as np
import torch

from patrol_sim.cli import Parser, run_reporting
from patrol_sim.commands import positive_int
from patrol_sim.engine import Engine
from patrol_sim.maps import load_map
from patrol_sim.policy import make_policy


def collect_states(m, robots, count, seed=0):
    """(obs, buffer, robot) decision points from a greedy run."""
    eng = Engine(m, robots, seed=seed, steps=0)
    pols = [make_policy("greedy", m, r, robots, seed) for r in range(robots)]
    out = []
    while len(out) < count:
        obs = eng.observation()
        buffer = eng.travelling_buffer()
        for r in eng.order.arrange(eng.deciding()):
            out.append((obs, list(buffer), r))
            g = pols[r].decide(obs, buffer)
            eng.assign(r, g)
            buffer.append((r, g))
        eng.advance()
    return out[:count]


def time_it(fn, states):
    fn(*states[0])
    w0, c0 = time.perf_counter(), time.process_time()
    for s in states:
        fn(*s)
    n = len(states)
    return 1000 * (time.perf_counter() - w0) / n, 1000 * (time.process_time() - c0) / n


def main():
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--decisions", type=positive_int, default=2000)
    ap.add_argument("--model", default="")
    ap.add_argument("--map", default="grid")
    ap.add_argument("--robots", type=positive_int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    m = load_map(args.map)
    n = args.robots
    params = {"model": args.model} if args.model else {}
    # before the states are collected: a model that is not there is refused at once
    gat = [make_policy("gat_mat", m, r, n, 0, params) for r in range(n)]
    greedy = [make_policy("greedy", m, r, n, 0) for r in range(n)]
    states = collect_states(m, n, args.decisions)

    from patrol_policy.checkpoint import load_model
    from patrol_policy.features import decision_inputs, observation_decision
    from patrol_policy.network import InputTensors

    net = load_model(gat[0].model_path)[0]  # the torch network the plugin's numpy one mirrors

    def torch_decide(obs, buffer, r):
        p = gat[r]
        if p.memory is not None:  # `history` / `spread` features: the robot's visit memory
            p.memory.update(obs.last_visit)
        inp = decision_inputs(p.ctx, p.feature_set, n,
                              [observation_decision(obs, r, buffer, p.memory)])
        with torch.inference_mode():
            t = InputTensors.from_numpy(inp)
            from patrol_policy.network import GraphTensors
            g = GraphTensors.from_context(p.ctx)
            net.logits(net.encode(t.x, g), t, g)

    rows = [("gat_mat (plugin, numpy path)", time_it(lambda o, b, r: gat[r].decide(o, b), states)),
            ("gat_mat (torch forward)", time_it(torch_decide, states[: max(200, len(states) // 5)])),
            ("greedy", time_it(lambda o, b, r: greedy[r].decide(o, b), states))]
    print(f"{m.name} ({m.num_patrol} patrol nodes), {n} robots, {len(states)} decisions, model "
          f"{gat[0].model_path.name}; target: gat_mat <= 5 ms per decision")
    for name, (wall, cpu) in rows:
        print(f"  {name:30s} {wall:8.3f} ms wall  {cpu:8.3f} ms CPU per decision")
    print(f"  gat_mat / greedy (CPU): {rows[0][1][1] / max(rows[2][1][1], 1e-9):.0f}x; "
          f"numpy path vs torch forward: {rows[1][1][1] / rows[0][1][1]:.1f}x faster")
    # the same decisions with numpy's BLAS on its default thread count, as before the plugin
    # kept it to one thread (plugin.one_blas_thread)
    import contextlib

    import patrol_policy.plugin as plugin

    one_thread, plugin.one_blas_thread = plugin.one_blas_thread, contextlib.nullcontext
    try:
        wall, cpu = time_it(lambda o, b, r: gat[r].decide(o, b), states)
    finally:
        plugin.one_blas_thread = one_thread
    print(f"  {'gat_mat, BLAS on every thread':30s} {wall:8.3f} ms wall  {cpu:8.3f} ms CPU per "
          f"decision (one thread / every thread, wall: {rows[0][1][0] / wall:.2f}x)")
    if gat[0].idleness_weight > 0:  # what the model's idleness prior adds to a decision
        plain = [make_policy("gat_mat", m, r, n, 0, {**params, "idleness_weight": 0.0})
                 for r in range(n)]
        wall, cpu = time_it(lambda o, b, r: plain[r].decide(o, b), states)
        print(f"  {'gat_mat without its prior':30s} {wall:8.3f} ms wall  {cpu:8.3f} ms CPU per "
              f"decision (with it / without, CPU: {rows[0][1][1] / cpu:.2f}x)")


if __name__ == "__main__":
    sys.exit(run_reporting(main, "bench_inference.py"))

"""Screen a gat_mat model on many seeds fast: all runs at once through the trainer's batched rollout.

`patrol eval` runs one episode after another (a few seconds each at T = 5000); this script runs
them together through `VecPatrolEnv`, one forward pass of the plugin's numpy mirror of the
network per buffer position for every run (about 2 minutes for 200 grid runs here). The runs
are the ones `patrol eval --seed S --runs R` makes (the same start nodes from the same seeds,
the same engine, features, visit memories and target rule; the trainer's rollout and `patrol
eval` make identical decisions, `tests/policy/test_rollout.py`), but the moves are sampled from
another random stream, so single runs differ and means agree within their noise. Used to choose
among trainings; the numbers the docs report as results come from `patrol eval` / `patrol
reproduce`.

    python experiments/batched_eval.py --map grid --robots 3 --model grid.pt \
        --temperature 0.1,0.5 --seed 1000 --runs 200 --out runs.jsonl
    python experiments/colour_split.py --map grid --robots 3 runs.jsonl

writes one JSON line per run (map, robots, policy, params, seed, start_nodes, agi, entropy,
intervals), the fields `colour_split.py` and `interval_shape.py` read, and prints the mean AGI
and H_G per setting (temperature, target rule, λ).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from patrol_sim.cli import CLIError, Parser, run_reporting
from patrol_sim.commands import comma_items, load_team_map, nonnegative_int, output_path, positive_int
from patrol_sim.files import prepare_output_file, write_atomically

from patrol_policy.checkpoint import load_model
from patrol_policy.commands import rule_list, temperature_list
from patrol_policy.features import map_context
from patrol_policy.fast_forward import NumpyGatMat
from patrol_policy.plugin import (model_hg_weight, model_idleness_weight, model_targets,
                                  model_trained_idleness_weight, resolve_model)
from patrol_policy.vec_env import VecPatrolEnv


def main() -> None:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", required=True, help="bundled map name or a .yaml/.graph path")
    ap.add_argument("--robots", type=positive_int, required=True)
    ap.add_argument("--model", required=True,
                    help="model file (.pt) or bundled model name, e.g. universal or grid_n3")
    ap.add_argument("--temperature", type=temperature_list, default="0.1",
                    help="comma-separated, e.g. 0.1,0.5")
    ap.add_argument("--hg-weight", default="",
                    help="weight-conditioned models: comma-separated λ values (default: the "
                         "model's own, as gat_mat picks it)")
    ap.add_argument("--targets", type=rule_list, default=None,
                    help="comma-separated target rules, shared and/or exclusive (default: the "
                         "model's own, as gat_mat picks it)")
    ap.add_argument("--seed", type=nonnegative_int, default=1000, help="run k uses seed + k")
    ap.add_argument("--runs", type=positive_int, default=40)
    ap.add_argument("--steps", type=positive_int, default=5000)
    ap.add_argument("--out", type=output_path, required=True,
                    help="runs.jsonl to write (once every run is done)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    m = load_team_map(args)
    prepare_output_file(args.out, create=False)  # fail before the runs, not after them
    # a bundled model's name or a model file, as gat_mat takes them
    net, meta = load_model(resolve_model(args.model, m, args.robots)[0])
    ctx = map_context(m, args.robots)
    seeds = list(range(args.seed, args.seed + args.runs))
    try:
        weights = [model_hg_weight(meta, net.cfg, float(w))
                   for w in comma_items(args.hg_weight)] or [model_hg_weight(meta, net.cfg, 0.0)]
    except (ValueError, argparse.ArgumentTypeError) as exc:  # PolicyError too; an empty item
        raise CLIError(f"--hg-weight: {exc}") from None
    rules = args.targets or [model_targets(meta, net.cfg, "")]
    prior = max(model_idleness_weight(meta, -1.0), model_trained_idleness_weight(meta))
    if prior > 0:  # its decisions would not be gat_mat's
        raise CLIError(f"{args.model} runs an idleness prior, which this script does not; use "
                       "`patrol eval`")
    fast = NumpyGatMat.from_net(net)  # the plugin's numpy mirror of the network, batched
    lines = []
    for temperature, weight, rule in ((t, w, r) for t in args.temperature
                                      for w in weights for r in rules):
        gen = torch.Generator().manual_seed(args.seed)

        def act(inp):
            h = fast.encode(inp.x, ctx.gat_idx, ctx.gat_mask)
            logits = fast.logits(h, inp.own, inp.buf_target, inp.buf_feat, inp.buf_len,
                                 ctx.nbr_idx, ctx.nbr_mask, rule == "exclusive")
            probs = torch.softmax(torch.from_numpy(logits) / temperature, -1)
            slot = torch.multinomial(probs, 1, generator=gen).squeeze(-1)
            return slot.numpy(), np.zeros(len(inp.own)), np.zeros(len(inp.own))

        # gamma and reward scale only shape the training rewards, which are not used here
        env = VecPatrolEnv(m, args.robots, args.steps, net.cfg.feature_set, 0.99, 1.0,
                           weight_input=net.cfg.weight_input)
        batch = env.start(seeds, None if weight is None else [weight] * len(seeds))
        starts = [[int(v) for v in eng.robot_node] for eng in batch.engines]
        with threadpool_limits(limits=1, user_api="blas"):  # as the trainer's rollouts
            episodes = env.run_until(batch, args.steps, act).episodes
        for seed, start, ep, eng in zip(seeds, starts, episodes, batch.engines):
            lines.append(json.dumps({
                "map": m.name, "robots": args.robots, "policy": "gat_mat",
                "params": {"model": args.model, "temperature": temperature, "targets": rule,
                           **({} if weight is None else {"hg_weight": weight})}, "seed": seed,
                "steps": args.steps, "start_nodes": start, "agi": ep.agi, "entropy": ep.entropy,
                "intervals": [list(iv) for iv in eng.tracker.intervals]}))
        setting = f"T {temperature}, {rule}" + ("" if weight is None else f", λ {weight}")
        print(f"{setting}: {len(episodes)} runs, AGI {statistics.fmean(e.agi for e in episodes):.2f}"
              f", H_G {statistics.fmean(e.entropy for e in episodes):.2f}", flush=True)
    text = "\n".join(lines) + "\n"
    write_atomically(args.out, lambda tmp: Path(tmp).write_text(text))  # complete or not at all


if __name__ == "__main__":
    sys.exit(run_reporting(main, "batched_eval.py"))

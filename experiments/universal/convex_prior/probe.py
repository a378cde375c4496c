"""A probe, deciding nothing: gat_mat's idleness prior as κ · (I / R)^p instead of κ · I / R.

A convex prior (p > 1) pulls harder toward the neighbour that waited far longer than R and
about as hard as the linear one among neighbours that waited about R: the hope was intervals
with a shorter right tail (the part of the AGI that grows as Δ²) at the same spread, so more
H_G at the same AGI. It replaces `patrol_policy.features.idleness_prior` for this process
only (the plugin reads it at each decision); p = 1 is the plugin's own prior.

    PRIOR_POWER=2 python experiments/universal/convex_prior/probe.py MAP ROBOTS RUNS STEPS SEED \
        POLICY [POLICY ...]

One JSON line per policy: mean and std over the runs of AGI and H_G, and (pooled over nodes,
so they mix dead ends and hubs) the intervals' mean, coefficient of variation and the share of
Σ Δ² from intervals longer than twice their median.
"""
import json
import os
import statistics
import sys

import numpy as np

import patrol_policy.features as F

P = float(os.environ.get("PRIOR_POWER", "1"))


def powered(ctx, own, idleness, weight, scale):
    nbrs = ctx.nbr_idx[own]
    x = np.take_along_axis(idleness, nbrs, axis=1) / scale
    prior = weight * np.power(np.maximum(x, 0.0), P)
    prior[~ctx.nbr_mask[own]] = 0
    return prior


F.idleness_prior = powered

from patrol_sim.evaluation import evaluate, resolve_policies  # noqa: E402
from patrol_sim.maps import load_map  # noqa: E402

path, robots, runs, steps, seed = sys.argv[1], *map(int, sys.argv[2:6])
specs = resolve_policies(sys.argv[6:])
results = evaluate(load_map(path), robots, specs, runs, steps, seed, attacks=False)
for label, rs in results.items():
    agi = [r.metrics.agi for r in rs]
    hg = [r.metrics.entropy for r in rs]
    iv = np.concatenate([np.asarray(x, float) for r in rs for x in r.intervals])
    tail = float((iv ** 2)[iv > 2 * np.median(iv)].sum() / (iv ** 2).sum())
    print(json.dumps({"p": P, "policy": label, "agi": statistics.mean(agi),
                      "agi_sd": statistics.stdev(agi) if len(agi) > 1 else 0,
                      "hg": statistics.mean(hg), "hg_sd": statistics.stdev(hg) if len(hg) > 1 else 0,
                      "iv_mean": float(iv.mean()), "iv_cv": float(iv.std() / iv.mean()),
                      "tail_sq_share": tail}), flush=True)

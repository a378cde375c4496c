"""Helpers of the environment tests: small maps, and an episode played through the AEC env
with patrol policy plugins deciding, as `patrol eval` builds them."""

from __future__ import annotations

import math

import numpy as np

from patrol_sim.evaluation import resolve_policies
from patrol_sim.maps import map_from_dict


def ring(n=6, length=4):
    """Every node of degree 2 and one travel time: unmasked sampling is always legal."""
    nodes = {i: [math.cos(2 * math.pi * i / n), math.sin(2 * math.pi * i / n)] for i in range(n)}
    return map_from_dict({"name": "ring", "nodes": nodes,
                          "edges": [[i, (i + 1) % n, length] for i in range(n)]})


def path3():
    """0 -(2)- 1 -(3)- 2: the worked example of test_observation_and_rewards_by_hand."""
    return map_from_dict({"name": "path3", "nodes": {0: [0, 0], 1: [2, 0], 2: [5, 0]},
                          "edges": [[0, 1, 2], [1, 2, 3]]})


def play_with_plugin(env, policy: str, seed: int, view: str = "engine"):
    """One episode of `env` (a patrol_env AEC env, reset here with `seed`) whose actions come
    from `policy` plugin instances built as `evaluation.PolicySpec.build` builds them.

    view="engine": each plugin gets `policy_inputs()` (the round's Observation and the buffer).
    view="vector": greedy only; the choice is made from the flat observation vector alone
    (slot_idleness, slot_claimed, action_mask), with the plugin's own random stream for ties.
    Returns (final infos of robot_0, per-agent sum of rewards, number of env steps)."""
    spec = resolve_policies([policy])[0]
    env.reset(seed=seed)
    raw = env.unwrapped
    plugins = spec.build(raw.map, raw.num_robots, seed)
    returns = {a: 0.0 for a in env.possible_agents}
    final = {}
    steps = 0
    for agent in env.agent_iter():
        obs, reward, terminated, truncated, info = env.last()
        returns[agent] += reward
        if terminated or truncated:
            final[agent] = info
            env.step(None)
            continue
        r = int(agent.split("_")[1])
        if view == "engine":
            o, buffer = raw.policy_inputs()
            action = raw.action_of(agent, plugins[r].decide(o, buffer))
        else:
            action = vector_greedy(raw, obs, plugins[r].rng)
        env.step(action)
        steps += 1
    return final, returns, steps


def vector_greedy(raw, obs, rng) -> int:
    """greedy (DESIGN.md §6) read off the observation vector: the unclaimed slot of largest
    idleness (all slots when every one is claimed), ties uniformly at random."""
    vec, mask = obs["observation"], obs["action_mask"].astype(bool)
    L = raw.layout
    idle = vec[L["slot_idleness"]]
    free = mask & (vec[L["slot_claimed"]] == 0)
    cand = np.flatnonzero(free if free.any() else mask)
    best = idle[cand].max()
    ties = [int(k) for k in cand if idle[k] == best]
    return ties[0] if len(ties) == 1 else ties[int(rng.integers(len(ties)))]

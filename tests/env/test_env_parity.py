"""Exactness (issue 23): an episode played through the env with a plugin's decisions gives the
`runs.jsonl` record of `patrol eval --runs 1` (evaluation.run_one) for that plugin, seed and T,
and the env's rewards add up to the run's AGI."""

from __future__ import annotations

import math

import pytest

import patrol_env
from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.maps import load_map

from env_support import play_with_plugin

STEPS = 1500
SKIP_KEYS = {"policy", "params"}  # the env does not know which policy drove it


def same_record(got: dict, ref: dict) -> list[str]:
    """Keys whose values differ, over every key of the eval record (attack figures too)."""
    keys = (set(ref) | set(got)) - SKIP_KEYS
    return sorted(k for k in keys if got.get(k, "<missing>") != ref.get(k, "<missing>"))


@pytest.mark.parametrize("policy", ["greedy", "cbls", "cyclic"])
@pytest.mark.parametrize("map_name,robots,order,seed", [
    ("strip", 2, "id", 3),          # synchronous: every round is all robots
    ("irregular", 4, "id", 11),     # asynchronous: rounds of one or a few robots
    ("irregular", 4, "random", 12),
    ("grid", 3, "random", 4),       # several deciders in a random order
])
def test_plugin_through_env_matches_patrol_eval(policy, map_name, robots, order, seed):
    m = load_map(map_name)
    env = patrol_env.env(map=m, robots=robots, steps=STEPS, order=order)
    final, returns, steps = play_with_plugin(env, policy, seed)
    ref = run_one(m, robots, resolve_policies([policy])[0], seed, STEPS, order=order).record()
    assert set(final) == set(env.possible_agents)
    for agent, info in final.items():
        assert same_record(info["metrics"], ref) == [], agent
    assert ref["attacks"] and final["robot_0"]["metrics"]["attacks"] == ref["attacks"]
    assert steps == ref["decisions"]
    # gamma = 1, reward_scale = 1: every robot's return is -Σ_t IGI(t) = -T · AGI
    for agent, ret in returns.items():
        assert math.isclose(ret, -STEPS * ref["agi"], rel_tol=1e-9), agent


@pytest.mark.parametrize("map_name,robots", [("grid", 3), ("irregular", 4)])
def test_greedy_read_off_the_observation_vector_matches_patrol_eval(map_name, robots):
    """The flat observation alone carries what greedy needs: the same run, decision for
    decision, when the choice is made from slot_idleness / slot_claimed / action_mask."""
    m = load_map(map_name)
    env = patrol_env.env(map=m, robots=robots, steps=STEPS)
    final, _, _ = play_with_plugin(env, "greedy", 7, view="vector")
    ref = run_one(m, robots, resolve_policies(["greedy"])[0], 7, STEPS).record()
    assert same_record(final["robot_0"]["metrics"], ref) == []


def test_attack_durations_are_patrol_eval_s():
    """Given durations reach the record as `patrol eval --attack-durations` gives them."""
    m = load_map("irregular")
    env = patrol_env.env(map=m, robots=4, steps=STEPS, attack_durations=[40, 5])
    final, _, _ = play_with_plugin(env, "cbls", 1)
    ref = run_one(m, 4, resolve_policies(["cbls"])[0], 1, STEPS, attack_durations=[5, 40]).record()
    assert sorted(final["robot_0"]["metrics"]["attacks"]) == ["40", "5"]
    assert same_record(final["robot_0"]["metrics"], ref) == []


def test_yaml_and_graph_files_and_team_sizes(graph_maps, tmp_path):
    """Any map: a .graph import and a YAML path, with a team size other than the paper's."""
    yaml_path = tmp_path / "tri.yaml"
    yaml_path.write_text("name: tri\nnodes: {0: [0, 0], 1: [3, 0], 2: [0, 4], 3: {xy: [3, 4], "
                         "patrol: false}}\nedges: [[0, 1], [1, 2], [0, 2], [2, 3], [3, 1, 7]]\n")
    for spec, robots in ((graph_maps / "cumberland.graph", 5), (yaml_path, 2)):
        m = load_map(spec)
        env = patrol_env.env(map=str(spec), robots=robots, steps=600)
        final, _, _ = play_with_plugin(env, "greedy", 2)
        ref = run_one(m, robots, resolve_policies(["greedy"])[0], 2, 600).record()
        assert same_record(final["robot_0"]["metrics"], ref) == [], spec.name

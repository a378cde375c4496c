"""The PettingZoo API (issue 23): api_test / parallel_api_test / seed tests, seeding like
`patrol eval`, the parallel form's limits, observations and rewards on a hand-worked example,
and bad input."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, seed_test

import patrol_env
from env_support import path3, ring
from patrol_sim.engine import draw_start_nodes

# api_test's advice for Box/Discrete observations: ours is PettingZoo's action-mask convention,
# a Dict of the observation and the mask (as its classic environments have).
DICT_OBS_WARNINGS = {
    "Observation space for each agent probably should be gymnasium.spaces.box or gymnasium.spaces.discrete",
    "Observation is not a NumPy array",
}


def warning_messages(fn) -> set[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn()
    return {str(w.message) for w in caught}


@pytest.mark.parametrize("kwargs", [
    dict(map="strip", robots=2, steps=400),
    dict(map="irregular", robots=4, steps=400, order="random", hg_weight=2.0, gamma=0.99),
])
def test_api_test(kwargs):
    msgs = warning_messages(lambda: api_test(patrol_env.env(**kwargs), num_cycles=1000))
    assert msgs <= DICT_OBS_WARNINGS, msgs - DICT_OBS_WARNINGS


@pytest.mark.parametrize("kwargs", [dict(map="grid", robots=3, steps=400),
                                    dict(map="strip", robots=2, steps=400, hg_weight=1.0)])
def test_parallel_api_test(kwargs):
    msgs = warning_messages(lambda: parallel_api_test(patrol_env.parallel_env(**kwargs),
                                                      num_cycles=1000))
    assert msgs <= DICT_OBS_WARNINGS, msgs - DICT_OBS_WARNINGS


def test_pettingzoo_seed_tests():
    """seed_test samples with the action mask, so any map passes; parallel_seed_test samples
    `action_space(agent).sample()` without it, so it holds only where every slot exists at every
    node (docs/env.md, "Seeding")."""
    seed_test(lambda: patrol_env.env(map="irregular", robots=4, steps=500, order="random"))
    seed_test(lambda: patrol_env.env(map="strip", robots=6, steps=500))
    regular = ring()
    assert {len(nbrs) for nbrs in regular.neighbours} == {2}  # K = 2 slots at every node
    parallel_seed_test(lambda: patrol_env.parallel_env(map=regular, robots=2, steps=500))
    # strip's end nodes have one neighbour of K = 2, grid's border nodes 2 or 3 of K = 4: where
    # seed 42 puts robots there, the unmasked sample can be a slot that does not exist
    for map_name, robots in (("strip", 2), ("grid", 3)):
        parallel_seed_test(lambda: patrol_env.parallel_env(map=map_name, robots=robots, steps=500))
    for map_name, robots in (("strip", 6), ("grid", 2)):
        with pytest.raises(ValueError, match="is masked out at node"):
            parallel_seed_test(lambda: patrol_env.parallel_env(map=map_name, robots=robots,
                                                               steps=500))


def random_trajectory(env, seed, action_seed=0):
    """Observations, rewards and infos of one episode under masked random actions."""
    rng = np.random.default_rng(action_seed)
    env.reset(seed=seed)
    out = []
    for agent in env.agent_iter():
        obs, reward, term, trunc, info = env.last()
        out.append((agent, obs["observation"].tobytes(), obs["action_mask"].tobytes(), reward,
                    repr(info)))
        env.step(None if term or trunc else int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    return out


def test_same_seed_same_trajectory_and_seeds_like_patrol_eval():
    a = patrol_env.env(map="irregular", robots=4, steps=800, order="random")
    b = patrol_env.env(map="irregular", robots=4, steps=800, order="random")
    assert random_trajectory(a, 21) == random_trajectory(b, 21)
    assert random_trajectory(a, 21) != random_trajectory(a, 22)
    # start nodes are patrol eval's (drawn from the seed), and differ between seeds
    starts = {}
    for seed in range(8):
        a.reset(seed=seed)
        starts[seed] = list(a.unwrapped.engine.start_nodes)
        assert starts[seed] == draw_start_nodes(20, 4, seed)
    assert len({tuple(s) for s in starts.values()}) > 1
    # but not always (docs/env.md's example): strip's 24 nodes, 2 robots, seeds 3 and 13
    assert draw_start_nodes(24, 2, 3) == draw_start_nodes(24, 2, 13)
    # a reset without a seed continues the batch: run k uses seed + k
    a.reset(seed=40)
    a.reset()
    assert a.unwrapped.engine.seed == 41


def test_observation_and_rewards_by_hand():
    env = patrol_env.env(map=path3(), robots=2, steps=9, start_nodes=[0, 2], gamma=0.5)
    raw = env.unwrapped
    L = raw.layout
    env.reset(seed=0)
    assert raw.max_degree == 2 and env.agent_selection == "robot_0"

    def parts(obs):
        v = obs["observation"]
        return {k: v[s].tolist() for k, s in L.items()} | {"mask": obs["action_mask"].tolist()}

    p = parts(env.observe("robot_0"))
    assert p["idleness"] == [0, 0, 0] and p["agent_node"] == [1, 0, 0] and p["agent_id"] == [1, 0]
    assert p["robot_node"] == [1, 0, 0, 0, 0, 1] and p["buffer_target"] == [0] * 6
    assert p["slot_travel"] == [2, 0] and p["slot_claimed"] == [0, 0] and p["mask"] == [1, 0]
    env.step(0)  # robot_0: 0 -> 1, arrives at t = 2
    p = parts(env.observe("robot_1"))
    assert env.agent_selection == "robot_1"
    assert p["buffer_target"] == [0, 1, 0, 0, 0, 0] and p["buffer_position"] == [1, 0]
    assert p["slot_claimed"] == [1, 0] and p["slot_travel"] == [3, 0] and p["mask"] == [1, 0]
    # remaining is the round's start's: robot_0 is on its way (2 steps) but still shows 0
    assert p["remaining"] == [0, 0] and raw.engine.remaining() == [2, 0]
    assert parts(env.observe("robot_0"))["mask"] == [0, 0]  # it has chosen
    env.step(0)  # robot_1: 2 -> 1, arrives at t = 3
    # t = 2: IGI(1) = 1, IGI(2) = (2 + 0 + 2) / 3; discounted from t = 0 with gamma = 0.5
    assert env.agent_selection == "robot_0"
    obs, reward, term, trunc, info = env.last()
    assert reward == pytest.approx(-(1 + 0.5 * 4 / 3)) and info == {"t": 2, "elapsed": 2}
    p = parts(obs)
    assert p["idleness"] == [2, 0, 2] and p["time"] == [2] and p["remaining"] == [0, 1]
    assert p["robot_node"] == [0, 1, 0, 0, 0, 1] and p["buffer_target"] == [0, 0, 0, 0, 1, 0]
    assert p["buffer_position"] == [0, 1] and p["slot_idleness"] == [2, 2]
    assert p["slot_travel"] == [2, 3] and p["slot_claimed"] == [0, 0] and p["mask"] == [1, 1]
    env.step(1)  # robot_0: 1 -> 2, arrives at t = 5; robot_1 arrives at 1 at t = 3
    # t = 3: IGI(3) = (3 + 0 + 3) / 3 = 2 (node 1 visited again); robot_1's third step
    assert env.agent_selection == "robot_1"
    assert env.last()[1] == pytest.approx(-(1 + 0.5 * 4 / 3 + 0.25 * 2))
    assert env.unwrapped.rewards["robot_0"] == pytest.approx(-2)  # 1 step since its decision


def test_episode_end_truncates_every_agent_with_the_record():
    env = patrol_env.env(map=path3(), robots=2, steps=4, start_nodes=[0, 2])
    env.reset(seed=0)
    seen = []
    for agent in env.agent_iter():
        obs, reward, term, trunc, info = env.last()
        if trunc:
            assert not term and "metrics" in info and info["t"] == 4
            # what a finished agent observes is the state at T, with nothing left to choose
            eng, L = env.unwrapped.engine, env.unwrapped.layout
            vec = obs["observation"]
            assert vec[L["time"]].tolist() == [4] and not obs["action_mask"].any()
            assert vec[L["idleness"]].tolist() == (4 - eng.tracker.last_visit).tolist()
            rows = vec[L["robot_node"]].reshape(2, 3)
            assert rows.argmax(axis=1).tolist() == eng.robot_node and rows.sum() == 2
            seen.append(agent)
            env.step(None)
        else:
            env.step(int(np.flatnonzero(obs["action_mask"])[0]))
    assert seen == ["robot_0", "robot_1"] and env.agents == []
    rec = env.unwrapped.result.record()
    assert rec["steps"] == 4 and rec["start_nodes"] == [0, 2] and rec["robots"] == 2


def test_hg_reward_adds_up_to_the_runs_entropy():
    """gamma = 1: summed over robots, the returns are scale · T · (λ · H_G − N · AGI)."""
    lam, scale, T = 3.0, 0.01, 1200
    env = patrol_env.env(map="irregular", robots=4, steps=T, hg_weight=lam, reward_scale=scale)
    total = sum(reward for _, _, _, reward, _ in random_trajectory(env, 5, action_seed=1))
    rec = env.unwrapped.result.record()
    assert rec["entropy"] > 0
    assert total == pytest.approx(scale * T * (lam * rec["entropy"] - 4 * rec["agi"]), rel=1e-9)


def test_parallel_form_refuses_asynchronous_maps_and_random_order():
    with pytest.raises(ValueError, match="irregular' is asynchronous.*patrol_env.env"):
        patrol_env.parallel_env(map="irregular", robots=4)
    with pytest.raises(ValueError, match="order='id' only"):
        patrol_env.parallel_env(map="grid", robots=3, order="random")
    assert patrol_env.is_synchronous(patrol_env.raw_env(map="strip").map)


def test_is_synchronous_takes_the_env_s_map_argument(tmp_path):
    """A bundled name, a file path or a PatrolMap, as the env's `map` (docs/env.md)."""
    assert patrol_env.is_synchronous("grid") and not patrol_env.is_synchronous("irregular")
    assert patrol_env.is_synchronous(ring(length=3))
    uneven = tmp_path / "uneven.yaml"  # a path with two travel times: 0 -(2)- 1 -(3)- 2
    uneven.write_text("name: uneven\nnodes: {0: [0, 0], 1: [2, 0], 2: [5, 0]}\n"
                      "edges: [[0, 1, 2], [1, 2, 3]]\n")
    assert not patrol_env.is_synchronous(str(uneven)) and not patrol_env.is_synchronous(uneven)
    with pytest.raises(ValueError, match="unknown map 'nowhere'"):
        patrol_env.is_synchronous("nowhere")


def test_parallel_round_is_the_aec_round_in_id_order():
    """Same seed and actions: the parallel form gives the AEC form's run and rewards."""
    par = patrol_env.parallel_env(map="grid", robots=3, steps=300)
    aec = patrol_env.raw_env(map="grid", robots=3, steps=300)
    rng = np.random.default_rng(3)
    obs, _ = par.reset(seed=9)
    aec.reset(seed=9)
    par_returns = dict.fromkeys(par.possible_agents, 0.0)
    while par.agents:
        actions = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in par.agents}
        for a in par.agents:
            assert aec.agent_selection == a
            aec.step(actions[a])
        obs, rew, term, trunc, infos = par.step(actions)
        for a, r in rew.items():
            par_returns[a] += r
            assert r == pytest.approx(aec.rewards[a])
    assert infos["robot_0"]["metrics"] == aec.result.record()


@pytest.mark.parametrize("kwargs,message", [
    (dict(map="nowhere"), "unknown map 'nowhere'"),
    (dict(map="strip", robots=30), "fewer patrol nodes \\(24\\) than robots \\(30\\)"),
    (dict(map="strip", steps=0), "steps must be a positive integer"),
    (dict(map="strip", order="sorted"), "order must be one of id, random"),
    (dict(map="strip", gamma=1.5), "gamma must be a finite number > 0 and <= 1"),
    (dict(map="strip", hg_weight=-1), "hg_weight must be a finite number >= 0"),
    (dict(map="strip", start_nodes=[3, 3]), "start nodes must be distinct"),
    (dict(map=path3()), "no default team size"),
    (dict(map="strip", attack_durations=[0]), "attack durations must be integers >= 1"),
    (dict(map="strip", start_nodes=5), "start_nodes must be a list of patrol indices.*got 5"),
    (dict(map="strip", start_nodes="01"), "start_nodes must be a list of patrol indices"),
    (dict(map="strip", attack_durations=5), "attack durations must be a list.*got 5"),
    (dict(map="strip", attack_durations="20"), "attack durations must be a list.*got '20'"),
    # empty lists are refused as patrol eval refuses --attack-durations "" / --start-nodes ""
    (dict(map="strip", attack_durations=[]), "^at least one attack duration is needed$"),
    (dict(map="strip", robots=2, start_nodes=[]), "^start_nodes has 0 entries for 2 robots$"),
    # a dict or a set is not a list of nodes (its keys, in an order of its own)
    (dict(map="strip", start_nodes={0: 1, 5: 2}), "start_nodes must be a list of patrol indices"),
    (dict(map="strip", start_nodes={0, 5}), "start_nodes must be a list of patrol indices"),
    (dict(map="strip", trace="no"), "trace must be True or False \\(got 'no'\\)"),
    (dict(map="strip", render_mode="rgb_array"), "render_mode must be None, 'human' or 'ansi'"),
])
def test_bad_arguments_are_one_line_errors(kwargs, message):
    with pytest.raises(ValueError, match=message) as err:
        patrol_env.env(**kwargs)
    assert "\n" not in str(err.value)


def test_empty_lists_are_refused_as_patrol_eval_refuses_them():
    """The env's messages are the ones of `patrol eval --attack-durations ""` and
    `--start-nodes ""` (the flags' parsers and the start-node check behind them)."""
    from patrol_sim.commands import attack_durations_arg, int_list
    from patrol_sim.engine import check_start_nodes

    strip = patrol_env.raw_env(map="strip", robots=2).map
    for flag_check, kwargs in [(lambda: attack_durations_arg(""), dict(attack_durations=[])),
                               (lambda: check_start_nodes(strip, 2, int_list("")),
                                dict(start_nodes=[]))]:
        with pytest.raises(Exception) as flag_err:
            flag_check()
        with pytest.raises(ValueError) as env_err:
            patrol_env.env(map="strip", robots=2, **kwargs)
        assert str(env_err.value) == str(flag_err.value)


def test_start_nodes_take_any_sequence_of_indices():
    for nodes in ([3, 7], (3, 7), range(3, 8, 4), np.array([3, 7])):
        env = patrol_env.env(map="strip", robots=2, steps=20, start_nodes=nodes)
        env.reset(seed=0)
        assert env.unwrapped.engine.start_nodes == [3, 7]


def test_a_step_after_the_episode_is_over_says_so():
    env = patrol_env.env(map="strip", robots=2, steps=30)
    env.reset(seed=0)
    for _ in env.agent_iter():
        obs, _, term, trunc, _ = env.last()
        env.step(None if term or trunc else int(np.flatnonzero(obs["action_mask"])[0]))
    assert env.agents == []
    with pytest.raises(RuntimeError, match=r"the episode is over: call reset\(\) before step\(\)"):
        env.step(0)
    env.reset(seed=0)  # and it goes on after a reset
    assert env.agents == ["robot_0", "robot_1"]


def test_masked_or_malformed_action_is_refused():
    env = patrol_env.env(map="strip", robots=2, steps=100, start_nodes=[0, 5])
    env.reset(seed=0)
    with pytest.raises(ValueError, match="robot_0: action 1 is masked out at node 0"):
        env.step(1)
    with pytest.raises(ValueError, match=r"robot_0: action must be an integer slot, got 0\.5 "
                                         r"\(at node 0 it has 1 neighbours: slots 0\.\.0\)"):
        env.step(0.5)
    env.step(np.int64(0))  # numpy integers are actions
    assert env.agent_selection == "robot_1"
    with pytest.raises(RuntimeError, match="call reset\\(\\) before last\\(\\)"):
        patrol_env.env(map="strip", robots=2, steps=100).last()
    with pytest.raises(RuntimeError, match="call reset\\(\\) before step\\(\\)"):
        patrol_env.env(map="strip").step(0)


def test_use_before_reset_says_call_reset():
    env = patrol_env.env(map="strip", robots=2, steps=100)
    for what, call in [("policy_inputs()", env.policy_inputs),
                       ("action_of()", lambda: env.action_of("robot_0", 1)),
                       ("agent_iter()", env.agent_iter), ("using agents", lambda: env.agents),
                       ("using agents", lambda: env.num_agents),  # AECEnv's len(agents)
                       ("observe()", lambda: env.observe("robot_0"))]:
        with pytest.raises(RuntimeError, match=f"call reset\\(\\) before {re.escape(what)}"):
            call()
    assert not hasattr(env, "agents")  # as wrappers test it: an AttributeError too
    assert not hasattr(env, "num_agents")
    env.reset(seed=0)
    assert env.agents == ["robot_0", "robot_1"] and env.policy_inputs()[0].t == 0
    assert env.num_agents == 2


def test_unknown_agent_and_last_after_the_end_are_clear():
    env = patrol_env.env(map="strip", robots=2, steps=30)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"unknown agent 'robot_9' \(agents: robot_0 \.\. robot_1\)"):
        env.observe("robot_9")
    with pytest.raises(ValueError, match="unknown agent 'robot_7'"):
        env.action_of("robot_7", 1)
    # the spaces too, before and after reset (one-line ValueError, not a KeyError)
    for fresh in (env, patrol_env.env(map="strip", robots=2)):
        for space in (fresh.observation_space, fresh.action_space):
            with pytest.raises(ValueError,
                               match=r"^unknown agent 'robot_9' \(agents: robot_0 \.\. robot_1\)$"):
                space("robot_9")
            with pytest.raises(ValueError, match="unknown agent 0 "):
                space(0)
    for _ in env.agent_iter():
        obs, _, term, trunc, _ = env.last()
        env.step(None if term or trunc else int(np.flatnonzero(obs["action_mask"])[0]))
    with pytest.raises(RuntimeError, match=r"the episode is over: call reset\(\) before last\(\)"):
        env.last()


def test_action_of_takes_integer_targets_only():
    """Node 0 of strip has the single neighbour 1: target 1 is slot 0. A float 1.0 equals 1
    but is no patrol index (the engine refuses it as a target), so it is refused here too."""
    env = patrol_env.env(map="strip", robots=2, steps=30, start_nodes=[0, 5])
    env.reset(seed=0)
    assert env.action_of("robot_0", 1) == 0 and env.action_of("robot_0", np.int64(1)) == 0
    for target in (np.float64(1), 1.0, True):
        with pytest.raises(ValueError, match="robot_0: target must be an integer patrol index"):
            env.action_of("robot_0", target)


def test_parallel_step_checks_the_whole_action_dict_first():
    par = patrol_env.parallel_env(map="strip", robots=2, steps=50)
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        par.step({"robot_0": 0, "robot_1": 0})
    obs, _ = par.reset(seed=0)
    ok = {a: int(np.flatnonzero(obs[a]["action_mask"])[0]) for a in par.agents}
    bad_slot = dict(ok, robot_1=par.unwrapped.max_degree)  # past every node's slots
    for actions, message in [({"robot_0": ok["robot_0"]}, "missing robot_1"),
                             (dict(ok, robot_5=0), "unknown 'robot_5'"),
                             (bad_slot, "robot_1: action 2 is masked out")]:
        with pytest.raises(ValueError, match=message):
            par.step(actions)
        # nothing was applied: the round is still robot_0's, at t = 0
        assert par.unwrapped.agent_selection == "robot_0" and par.unwrapped.engine.t == 0
    obs, *_ = par.step(ok)
    assert par.unwrapped.engine.t > 0
    while par.agents:
        par.step({a: int(np.flatnonzero(obs[a]["action_mask"])[0]) for a in par.agents})
    with pytest.raises(RuntimeError, match=r"the episode is over: call reset\(\) before step\(\)"):
        par.step({})


def test_render_modes(capsys):
    render_test(lambda render_mode=None: patrol_env.env(map="strip", robots=2, steps=50,
                                                        render_mode=render_mode))
    env = patrol_env.env(map="strip", robots=2, steps=50, render_mode="human", start_nodes=[0, 5])
    env.reset(seed=0)
    capsys.readouterr()
    assert env.render() is None
    line = capsys.readouterr().out
    assert line.startswith("t=0/50 IGI=0.00") and line.count("\n") == 1
    ansi = patrol_env.env(map="strip", robots=2, steps=50, render_mode="ansi", start_nodes=[0, 5])
    ansi.reset(seed=0)
    assert ansi.render() == line.rstrip("\n")

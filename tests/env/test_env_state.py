"""The global state (docs/env.md, "Global state"): a hand-worked example, the state inside
`state_space` at every step on the paper maps, the parallel form's state, and PettingZoo's
state_test."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import state_test

import patrol_env
from env_support import path3, ring


def parts(env, state):
    return {k: state[s].tolist() for k, s in env.state_layout.items()}


def test_state_by_hand():
    env = patrol_env.raw_env(map=path3(), robots=2, steps=9, start_nodes=[0, 2])
    env.reset(seed=0)
    assert list(env.state_layout) == ["idleness", "robot_node", "buffer_target",
                                      "buffer_position", "remaining", "time"]
    s = env.state()
    assert s.dtype == np.float32 and s.shape == env.state_space.shape == (3 + 12 + 4 + 1,)
    assert s.tolist() == [0, 0, 0] + [1, 0, 0, 0, 0, 1] + [0] * 6 + [0, 0] + [0, 0] + [0]
    env.step(0)  # robot_0: 0 -> 1 (2 steps); the state shows it in the buffer at once
    assert parts(env, env.state())["buffer_target"] == [0, 1, 0, 0, 0, 0]
    assert parts(env, env.state())["buffer_position"] == [1, 0]
    env.step(0)  # robot_1: 2 -> 1 (3 steps); the next round is robot_0's at t = 2
    assert env.state().tolist() == ([2, 0, 2] + [0, 1, 0, 0, 0, 1] + [0, 0, 0, 0, 1, 0]
                                    + [0, 1] + [0, 1] + [2])
    # the state is the observation without its agent-specific parts
    obs = env.observe("robot_0")["observation"]
    for name, sl in env.state_layout.items():
        assert obs[env.layout[name]].tolist() == env.state()[sl].tolist()
    high = env.state_space.high
    assert high[env.state_layout["idleness"]].tolist() == [9, 9, 9]
    assert high[env.state_layout["remaining"]].tolist() == [3, 3]
    assert high[env.state_layout["buffer_position"]].tolist() == [2, 2]


@pytest.mark.parametrize("map_name,robots,order", [("strip", 2, "id"), ("grid", 3, "random"),
                                                   ("irregular", 4, "random")])
def test_state_is_in_its_space_at_every_step(map_name, robots, order):
    env = patrol_env.env(map=map_name, robots=robots, steps=600, order=order)
    rng = np.random.default_rng(1)
    for seed in (0, 1):
        env.reset(seed=seed)
        states = [env.state()]
        for agent in env.agent_iter():
            obs, _, term, trunc, _ = env.last()
            env.step(None if term or trunc else int(rng.choice(np.flatnonzero(obs["action_mask"]))))
            states.append(env.state())
        for s in states:
            assert env.state_space.contains(s), s
        # it moves: time reaches T, and the idleness is not frozen
        assert states[-1][env.state_layout["time"]].tolist() == [600]
        assert len({s.tobytes() for s in states}) > len(states) // 2


def test_parallel_env_has_the_state():
    par = patrol_env.parallel_env(map="grid", robots=3, steps=200)
    obs, _ = par.reset(seed=4)
    assert par.state_space == par.unwrapped.state_space
    while par.agents:
        state = par.state()
        assert par.state_space.contains(state)
        assert state[par.unwrapped.state_layout["time"]] == obs["robot_0"]["observation"][-1]
        obs, *_ = par.step({a: int(np.flatnonzero(obs[a]["action_mask"])[0]) for a in par.agents})


def test_pettingzoo_state_test():
    # state_test samples unmasked actions: a map where every slot is legal everywhere
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        state_test(patrol_env.env(map=ring(), robots=2, steps=100),
                   patrol_env.parallel_env(map=ring(), robots=2, steps=100))
    assert not [str(w.message) for w in caught if "State" in str(w.message)]


def test_state_before_reset_is_refused():
    with pytest.raises(RuntimeError, match=r"call reset\(\) before state\(\)"):
        patrol_env.env(map="strip").state()

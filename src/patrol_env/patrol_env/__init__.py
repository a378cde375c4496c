"""patrol_env: the patrol simulator as a PettingZoo environment (docs/env.md).

    import patrol_env
    env = patrol_env.env(map="strip", robots=2, steps=1000)           # AEC, any map
    par = patrol_env.parallel_env(map="grid", robots=3, steps=1000)   # synchronous maps
"""

from __future__ import annotations

from patrol_env.env import (ENV_NAME, PatrolEnv, agent_name, is_synchronous, observation_layout,
                            state_layout)
from patrol_env.parallel import PatrolParallelEnv

raw_env = PatrolEnv

__all__ = ["ENV_NAME", "PatrolEnv", "PatrolParallelEnv", "agent_name", "env", "is_synchronous",
           "observation_layout", "parallel_env", "raw_env", "state_layout"]


def env(**kwargs) -> PatrolEnv:
    """The AEC environment (reset before use). It checks the order of calls itself, so it is
    not wrapped in PettingZoo's OrderEnforcingWrapper, whose attribute forwarding would double
    the cost of a step (benchmarks/bench_env.py)."""
    return PatrolEnv(**kwargs)


def parallel_env(**kwargs) -> PatrolParallelEnv:
    """The parallel form, for maps whose robots always decide together (one travel time on
    every action edge) and `order="id"`: PettingZoo's `aec_to_parallel` wrapper over the AEC
    env, checking each action dict whole before applying any of it (patrol_env.parallel). Each
    robot's observation is taken at the start of the round, before anyone has chosen, so the
    buffer it shows holds no choices of this round; the actions are then applied in id order.
    Asynchronous maps are refused: their robots decide at different times (use `env`)."""
    aec = PatrolEnv(**kwargs)
    if not aec.synchronous:
        lengths = sorted({e.length for e in aec.map.action_edges.values()})
        raise ValueError(
            f"map '{aec.map.name}' is asynchronous (action edges of {len(lengths)} travel times, "
            f"{lengths[0]}..{lengths[-1]}): its robots do not decide together; use "
            f"patrol_env.env() (AEC) instead of parallel_env()")
    if aec.order_name != "id":
        raise ValueError("parallel_env decides simultaneously, so it takes order='id' only "
                         f"(got order='{aec.order_name}'); use patrol_env.env() for a random order")
    return PatrolParallelEnv(aec)

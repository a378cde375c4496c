"""The parallel form of the patrol env (docs/env.md, "Parallel form").

PettingZoo's `aec_to_parallel_wrapper` steps the AEC env agent by agent as it reads the action
dict, so a missing key fails half-way through a round (robot_0's move applied, robot_1's
not), extra keys are dropped unread, and a step before reset() or after the episode fails on
an attribute or returns nothing. `PatrolParallelEnv` checks the whole dict first, against the
live agents and their masks, and only then lets the wrapper apply it: a step either applies
every action of the round or none.
"""

from __future__ import annotations

from pettingzoo.utils.conversions import aec_to_parallel_wrapper


class PatrolParallelEnv(aec_to_parallel_wrapper):
    """`aec_to_parallel_wrapper` over a synchronous, id-ordered `PatrolEnv`, with the action
    dict checked before anything is applied. `state()` and `state_space` are the AEC env's
    (the wrapper forwards them)."""

    def step(self, actions):
        aec = self.aec_env
        aec._require_reset("step()")
        if not aec.agents:
            raise RuntimeError("the episode is over: call reset() before step()")
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict of agent -> action (got {actions!r})")
        live = aec.agents
        missing = [a for a in live if a not in actions]
        extra = sorted(map(repr, (a for a in actions if a not in live)))
        if missing or extra:
            parts = ([f"missing {', '.join(missing)}"] if missing else []) + (
                [f"unknown {', '.join(extra)}"] if extra else [])
            raise ValueError(f"actions must have one entry per live agent ({', '.join(live)}): "
                             f"{'; '.join(parts)}")
        obs = aec._obs  # the round's view: every live agent is deciding in it
        for a in live:
            node = obs.robot_node[aec._robot_of[a]]
            aec._check_action(a, node, aec.map.neighbours[node], actions[a])
        return super().step(actions)

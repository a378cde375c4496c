"""The patrol simulator as a PettingZoo AEC environment (docs/env.md has the full reference).

The environment drives the engine exactly as `run_episode` does (DESIGN.md §4): a decision
round's action buffer starts with the travelling robots; the deciding robots join it one at a
time in the engine's order (`DecisionOrder`: id or random from the seed), and `agent_selection`
is the robot whose turn it is. When the last of them has chosen, the engine jumps to the next
arrival; the robots that arrive form the next round. A round at T itself is not played (its
moves would never happen), so an episode has exactly the decisions of `patrol eval`, and its
final infos carry the same `runs.jsonl` record (`episode_result`, `add_attacks`).

Agents are `robot_0 … robot_{N-1}`. An action is a slot k in 0..K-1 (K = the map's largest
degree in the action graph): the k-th neighbour, in ascending patrol index, of the robot's node;
`action_mask` marks the slots that exist at that node. Rewards are the trainer's semi-MDP
rewards (patrol_sim.rewards): every robot gets −reward_scale·IGI(t) for every step, discounted
by `gamma` from its own last decision, plus the optional H_G term for the visits it makes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv

from patrol_sim import maps
from patrol_sim.attacks import check_durations
from patrol_sim.engine import Engine, check_start_nodes, episode_result
from patrol_sim.evaluation import add_attacks, attack_durations_for
from patrol_sim.integers import is_integer
from patrol_sim.maps import PatrolMap, check_team, load_map
from patrol_sim.metrics import DEFAULT_ENTROPY_BIN, check_bin_width
from patrol_sim.policy import Buffer, Observation
from patrol_sim.rewards import discounted_igi_sum_of_totals, entropy_gains

AGENT_PREFIX = "robot_"
ENV_NAME = "patrol_v0"


class NotResetError(RuntimeError, AttributeError):
    """An attribute that exists only once the environment has been reset."""


def agent_name(robot: int) -> str:
    return f"{AGENT_PREFIX}{robot}"


def observation_layout(num_patrol: int, robots: int, max_degree: int) -> dict[str, slice]:
    """Where each part of the flat observation vector lies (docs/env.md, "Observations")."""
    M, N, K = num_patrol, robots, max_degree
    sizes = [
        ("idleness", M),         # I(v) of every patrol node at the round's time t
        ("agent_node", M),       # one-hot: the node the agent is at (or last left)
        ("agent_id", N),         # one-hot: which robot the agent is
        ("robot_node", N * M),   # row r, one-hot: robot r's node (at it, or last left)
        ("buffer_target", N * M),  # row r, one-hot: robot r's target in the buffer so far
        ("buffer_position", N),  # robot r's place in the buffer, 1-based; 0 = not in it yet
        ("remaining", N),        # steps until robot r arrives (0 at a node)
        ("slot_idleness", K),    # idleness of the neighbour in action slot k (0: no such slot)
        ("slot_claimed", K),     # 1 if another robot in the buffer heads to that neighbour
        ("slot_travel", K),      # travel time to that neighbour (0: no such slot)
        ("time", 1),             # t
    ]
    return _slices(sizes)


def state_layout(num_patrol: int, robots: int) -> dict[str, slice]:
    """Where each part of the global state vector lies (docs/env.md, "Global state"): the
    observation's parts that are the same for every agent, in the same order."""
    M, N = num_patrol, robots
    return _slices([("idleness", M), ("robot_node", N * M), ("buffer_target", N * M),
                    ("buffer_position", N), ("remaining", N), ("time", 1)])


def _slices(sizes) -> dict[str, slice]:
    layout, at = {}, 0
    for name, size in sizes:
        layout[name] = slice(at, at + size)
        at += size
    return layout


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer (got {value!r})")
    return int(value)


def _finite(name: str, value, low: float, high: float = math.inf, low_open: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    v = float(value) if ok else math.nan
    if not (math.isfinite(v) and (v > low if low_open else v >= low) and v <= high):
        bound = f"{'>' if low_open else '>='} {low:g}" + (f" and <= {high:g}" if high < math.inf else "")
        raise ValueError(f"{name} must be a finite number {bound} (got {value!r})")
    return v


def _patrol_map(map) -> PatrolMap:
    """The env's `map` argument: a PatrolMap as it is, else a bundled name or a file path."""
    return map if isinstance(map, PatrolMap) else load_map(map)


def is_synchronous(map) -> bool:
    """Whether the map's robots always decide together (one travel time on every action edge),
    so that `parallel_env` takes it; `map` as the env's: a name, a path or a PatrolMap."""
    return maps.is_synchronous(_patrol_map(map))


def _start_nodes(patrol_map: PatrolMap, robots: int, value) -> list[int] | None:
    """The given start nodes, checked as `patrol eval --start-nodes` checks them, or None (drawn
    from the seed). The engine reads an empty list as None; here it is refused, as `--start-nodes
    ""` is. Only a sequence (or a 1-d array) is a list of nodes: a string would give its
    characters, and a dict or set its keys in an order of its own."""
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not (
            isinstance(value, Sequence) or (isinstance(value, np.ndarray) and value.ndim == 1)):
        raise ValueError(f"start_nodes must be a list of patrol indices, one per robot "
                         f"(got {value!r})")
    return check_start_nodes(patrol_map, robots, list(value))


def _attack_durations(patrol_map: PatrolMap, robots: int, value) -> list[int]:
    """patrol eval's: None gives the map's default durations (docs/attacks.md); anything else
    is checked, so an empty list is refused as `--attack-durations ""` is (attack_durations_for
    itself reads an empty list as the default: the metrics node's empty parameter means that)."""
    if value is None:
        return attack_durations_for(patrol_map, robots)
    return check_durations(value)


class PatrolEnv(AECEnv):
    """PettingZoo AEC environment over the patrol engine (docs/env.md)."""

    metadata = {"name": ENV_NAME, "render_modes": ["human", "ansi"], "is_parallelizable": False}

    def __init__(self, map: str | PatrolMap = "strip", robots: int | None = None,
                 steps: int = 1000, order: str = "id", start_nodes=None,
                 reward_scale: float = 1.0, gamma: float = 1.0, hg_weight: float = 0.0,
                 entropy_bin: int = DEFAULT_ENTROPY_BIN, trace: bool = False,
                 attack_durations=None, render_mode: str | None = None):
        super().__init__()
        self.map = _patrol_map(map)
        if robots is None:
            if not self.map.paper_robots:
                raise ValueError(f"map '{self.map.name}' has no default team size: give robots")
            robots = self.map.paper_robots
        self.num_robots = _positive_int("robots", robots)
        check_team(self.map, self.num_robots)
        self.steps = _positive_int("steps", steps)
        self.reward_scale = _finite("reward_scale", reward_scale, 0.0, low_open=True)
        self.gamma = _finite("gamma", gamma, 0.0, 1.0, low_open=True)
        self.hg_weight = _finite("hg_weight", hg_weight, 0.0)
        self.entropy_bin = check_bin_width(entropy_bin)
        if render_mode not in (None, "human", "ansi"):
            raise ValueError(f"render_mode must be None, 'human' or 'ansi' (got {render_mode!r})")
        self.render_mode = render_mode
        if not isinstance(trace, (bool, np.bool_)):  # bool("no") is True
            raise ValueError(f"trace must be True or False (got {trace!r})")
        self.trace = bool(trace)
        self.order_name = order
        self.start_nodes = _start_nodes(self.map, self.num_robots, start_nodes)
        # Check the order now, not at the first reset.
        Engine(self.map, self.num_robots, seed=0, steps=self.steps, start_nodes=self.start_nodes,
               order=order)
        # the attack durations of the final record
        self.attack_durations = _attack_durations(self.map, self.num_robots, attack_durations)
        self.synchronous = maps.is_synchronous(self.map)
        self.metadata = dict(self.metadata,
                             is_parallelizable=self.synchronous and order == "id")

        M, N = self.map.num_patrol, self.num_robots
        K = max(len(nb) for nb in self.map.neighbours)
        self.max_degree = K
        self.possible_agents = [agent_name(r) for r in range(N)]
        self._robot_of = {a: r for r, a in enumerate(self.possible_agents)}
        self.layout = observation_layout(M, N, K)
        size = self.layout["time"].stop
        max_travel = max(e.length for e in self.map.action_edges.values())
        high = np.ones(size, dtype=np.float32)
        for part in ("idleness", "slot_idleness", "time"):
            high[self.layout[part]] = self.steps
        for part in ("remaining", "slot_travel"):
            high[self.layout[part]] = max_travel
        high[self.layout["buffer_position"]] = N
        obs_space = spaces.Dict({
            "observation": spaces.Box(0.0, high, dtype=np.float32),
            "action_mask": spaces.Box(0, 1, (K,), dtype=np.int8),
        })
        # The global state is the agent-independent part of the observation, same bounds.
        self.state_layout = state_layout(M, N)
        self._state_index = np.concatenate([
            np.arange(self.layout[part].start, self.layout[part].stop)
            for part in self.state_layout])
        self.state_space = spaces.Box(0.0, high[self._state_index], dtype=np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(K) for a in self.possible_agents}

        # Per node: the travel times of its slots and its mask.
        self._slot_travel = np.zeros((M, K), dtype=np.float32)
        self._slot_mask = np.zeros((M, K), dtype=np.int8)
        for u, (nbrs, travel) in enumerate(zip(self.map.neighbours, self.map.travel)):
            self._slot_travel[u, :len(nbrs)] = travel
            self._slot_mask[u, :len(nbrs)] = 1
        self._no_mask = np.zeros(K, dtype=np.int8)
        # Offsets into the vector, so that building an observation is a few item writes.
        self._M, self._names = M, self.possible_agents
        self._zeros = np.zeros(size, dtype=np.float32)
        self._at = {k: sl.start for k, sl in self.layout.items()}
        self._robot_node_rows = self._at["robot_node"] + np.arange(N) * M
        self._next_seed = None
        self.engine: Engine | None = None
        self.result = None  # the finished episode's RunResult

    # `agents` exists only once reset() has set it. Before, reading it (or AECEnv's num_agents,
    # len(self.agents)) raises an error that is also an AttributeError, so that hasattr(env,
    # "agents") is False, as wrappers expect. A property, not __getattr__: a class with
    # __getattr__ pays for it at every attribute read, ~20 % of a decision's cost.
    @property
    def agents(self) -> list[str]:
        try:
            return self._agents
        except AttributeError:
            raise NotResetError("call reset() before using agents") from None

    @agents.setter
    def agents(self, value: list[str]) -> None:
        self._agents = value

    def _require_reset(self, what: str) -> None:
        if self.engine is None:
            raise RuntimeError(f"call reset() before {what}")

    def _robot(self, agent) -> int:
        r = self._robot_of.get(agent) if isinstance(agent, str) else None
        if r is None:
            raise ValueError(f"unknown agent {agent!r} (agents: {self._names[0]} .. "
                             f"{self._names[-1]})")
        return r

    # -- spaces -------------------------------------------------------------------------------
    def observation_space(self, agent):
        self._robot(agent)  # an unknown name is a ValueError saying so, not a KeyError
        return self.observation_spaces[agent]

    def action_space(self, agent):
        self._robot(agent)
        return self.action_spaces[agent]

    # -- episode ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        """A new episode with engine seed `seed` (as `patrol eval --seed`); without one, the
        previous episode's seed + 1 (a batch's run k uses seed + k), or a fresh random seed at
        the first reset. `options` are not used."""
        if seed is None:
            seed = self._next_seed if self._next_seed is not None else int(
                np.random.SeedSequence().entropy % (2 ** 31))
        elif isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer (got {seed!r})")
        self.seed = int(seed)
        self._next_seed = self.seed + 1
        self.engine = Engine(self.map, self.num_robots, seed=self.seed, steps=self.steps,
                             start_nodes=self.start_nodes, order=self.order_name,
                             trace=self.trace, bin_width=self.entropy_bin)
        self.result = None
        self.agents = list(self.possible_agents)
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self._since = [0] * self.num_robots  # steps since each robot's last decision
        self._node_h = np.zeros(self.map.num_patrol)  # H(v) so far, for the H_G reward
        self._rewarded = False  # self.rewards holds non-zero entries from the last step
        self.infos = {}
        self._start_round()

    def _start_round(self) -> None:
        eng, names = self.engine, self._names
        order = self._order = eng.order.arrange(eng.deciding())
        self._turn = 0
        self._pending = set(order)
        self._build_view()
        self.agent_selection = names[order[0]]
        for r in order:  # a robot's info is its decision's: set when its round starts
            self.infos[names[r]] = {"t": eng.t, "elapsed": self._since[r]}

    def _build_view(self) -> None:
        """The round's Observation, its buffer head (the travelling robots) and the part of
        the observation vector that every agent of the round shares."""
        eng, at = self.engine, self._at
        obs = self._obs = eng.observation()
        idle = eng.t - obs.last_visit
        self._idle = idle.tolist()
        self._buffer = eng.travelling_buffer()
        self._claims = [0] * self._M  # how many buffer entries head to each node
        self._buffer_target = [-1] * self.num_robots  # each robot's target in the buffer
        base = self._base = self._zeros.copy()
        base[at["idleness"]:at["idleness"] + self._M] = idle
        base[self._robot_node_rows + obs.robot_node] = 1.0
        base[at["remaining"]:at["remaining"] + self.num_robots] = obs.robot_remaining
        base[at["time"]] = eng.t
        for position, (r, g) in enumerate(self._buffer, start=1):
            self._add_to_buffer_view(r, g, position)

    def _add_to_buffer_view(self, robot: int, target: int, position: int) -> None:
        self._base[self._at["buffer_target"] + robot * self._M + target] = 1.0
        self._base[self._at["buffer_position"] + robot] = position
        self._claims[target] += 1
        self._buffer_target[robot] = target

    def _end_episode(self) -> None:
        eng = self.engine
        self.result = add_attacks(episode_result(eng, "env"), self.attack_durations)
        record = self.result.record()
        self._order, self._turn, self._pending = [], 0, set()
        self._build_view()  # the state at T: what a truncated agent observes
        self.truncations = {a: True for a in self.agents}
        self.infos = {agent_name(r): {"t": eng.t, "elapsed": self._since[r], "metrics": record}
                      for r in range(self.num_robots)}
        self.agent_selection = self.agents[0]

    # -- acting -------------------------------------------------------------------------------
    def agent_iter(self, max_iter: int = 2**63):
        self._require_reset("agent_iter()")
        return super().agent_iter(max_iter)

    def step(self, action) -> None:
        self._require_reset("step()")
        if not self._agents:  # every agent is done and was removed (reset() has set _agents)
            raise RuntimeError("the episode is over: call reset() before step()")
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        r = self._robot_of[agent]
        node = self._obs.robot_node[r]
        nbrs = self.map.neighbours[node]
        target = nbrs[self._check_action(agent, node, nbrs, action)]
        self.engine.assign(r, target)
        self._buffer.append((r, target))
        self._add_to_buffer_view(r, target, len(self._buffer))
        self._pending.discard(r)
        self._since[r] = 0
        self._cumulative_rewards[agent] = 0.0
        if self._rewarded:
            for a in self.rewards:
                self.rewards[a] = 0.0
            self._rewarded = False
        self._turn += 1
        if self._turn < len(self._order):
            self.agent_selection = self._names[self._order[self._turn]]
        else:
            self._advance()
        if self._rewarded:
            self._accumulate_rewards()

    def _check_action(self, agent: str, node: int, nbrs: list[int], action) -> int:
        if type(action) is not int:  # the common case first: a step costs microseconds
            if isinstance(action, np.ndarray) and action.shape in ((), (1,)):
                action = action.reshape(())[()]
            if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
                raise ValueError(f"{agent}: action must be an integer slot, got {action!r} (at "
                                 f"node {node} it has {len(nbrs)} neighbours: slots "
                                 f"0..{len(nbrs) - 1})")
            action = int(action)
        degree = len(nbrs)
        if not 0 <= action < degree:
            raise ValueError(f"{agent}: action {action} is masked out at node {node} "
                             f"(it has {degree} neighbours: slots 0..{degree - 1})")
        return action

    def _advance(self) -> None:
        """The round is complete: jump to the next arrival and reward the steps in between."""
        eng, M = self.engine, self._M
        t0 = eng.t
        total0 = M * t0 - int(eng.tracker.last_visit.sum())  # Σ_v I(v) = M t − Σ_v last visit
        arrived = eng.advance()
        delta = eng.t - t0
        if delta > 0:
            gamma = self.gamma
            total1 = M * eng.t - int(eng.tracker.last_visit.sum())
            g = -self.reward_scale * discounted_igi_sum_of_totals(total0, total1, M, delta, gamma)
            since = self._since
            for r, a in enumerate(self.possible_agents):
                self.rewards[a] = g if gamma == 1.0 else g * gamma ** since[r]
                since[r] += delta
            if self.hg_weight > 0:
                scale = self.hg_weight * self.reward_scale * self.steps
                for r, gain in entropy_gains(eng, arrived, self._node_h, scale).items():
                    # the visit is the last step of the jump
                    self.rewards[self._names[r]] += gain * gamma ** (since[r] - 1)
            self._rewarded = True
        if arrived and not eng.done:
            self._start_round()
        else:  # advance() returns no robot only at T; a round at T is not played
            self._end_episode()

    # -- observing ----------------------------------------------------------------------------
    def last(self, observe: bool = True):
        self._require_reset("last()")  # AECEnv.last would fail on an attribute reset() sets
        if not self._agents:  # the selected agent's entries were removed with it
            raise RuntimeError("the episode is over: call reset() before last()")
        return super().last(observe)

    def observe(self, agent: str) -> dict:
        self._require_reset("observe()")
        r = self._robot(agent)
        at = self._at
        node = self._obs.robot_node[r]
        vec = self._base.copy()
        vec[at["agent_node"] + node] = 1.0
        vec[at["agent_id"] + r] = 1.0
        k0, c0, idle = at["slot_idleness"], at["slot_claimed"], self._idle
        claims, own = self._claims, self._buffer_target[r]
        vec[at["slot_travel"]:at["slot_travel"] + self.max_degree] = self._slot_travel[node]
        for k, v in enumerate(self.map.neighbours[node]):
            vec[k0 + k] = idle[v]
            if claims[v] - (v == own) > 0:  # another robot in the buffer heads there
                vec[c0 + k] = 1.0
        mask = self._slot_mask[node] if r in self._pending else self._no_mask
        return {"observation": vec, "action_mask": mask.copy()}

    def policy_inputs(self) -> tuple[Observation, Buffer]:
        """What a patrol policy plugin's `decide(obs, buffer)` gets for `agent_selection`: the
        round's observation and the action buffer so far (as `decide_round` passes them)."""
        self._require_reset("policy_inputs()")
        return self._obs, list(self._buffer)

    def action_of(self, agent: str, target: int) -> int:
        """The action slot that sends `agent` from its node to the patrol node `target`."""
        self._require_reset("action_of()")
        node = self._obs.robot_node[self._robot(agent)]
        nbrs = self.map.neighbours[node]
        if not is_integer(target):  # 3.0 == 3 would find a slot the engine then refuses
            raise ValueError(f"{agent}: target must be an integer patrol index (got {target!r})")
        if target not in nbrs:
            raise ValueError(f"{agent}: node {target} is not a neighbour of node {node}")
        return nbrs.index(target)

    def state(self) -> np.ndarray:
        """The global state (docs/env.md, "Global state"): the round's idleness, every robot's
        node, the buffer so far, the remaining travel times and t; `state_space` bounds it."""
        self._require_reset("state()")
        return self._base[self._state_index]

    # -- rendering ----------------------------------------------------------------------------
    def render(self) -> str | None:
        """"ansi": the one-line picture of the state; "human": the same line printed."""
        if self.render_mode is None:
            return None
        line = self._render_line()
        if self.render_mode == "human":
            print(line)
            return None
        return line

    def _render_line(self) -> str:
        if self.engine is None:
            return "patrol env: not reset"
        eng = self.engine
        idle = eng.t - eng.tracker.last_visit
        robots = ", ".join(
            f"{agent_name(r)}@{eng.robot_node[r]}" + (f"->{g}({rem})" if g >= 0 else "")
            for r, (g, rem) in enumerate(zip(eng.robot_target, eng.remaining())))
        return (f"t={eng.t}/{self.steps} IGI={float(idle.mean()):.2f} "
                f"max idleness={int(idle.max())} | {robots}")

    def close(self) -> None:
        pass

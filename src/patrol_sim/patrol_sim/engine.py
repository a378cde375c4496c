"""The simulator engine (DESIGN.md §4): event-driven, exact, deterministic for a seed.

Time only matters where something happens: a robot arrives. `advance()` jumps straight to the
next arrival and the metrics module fills the skipped steps in closed form, so a run costs
O(decisions), not O(T × nodes). `step()` moves one step at a time for the real-time ROS mode,
where a robot whose command is late waits at its node.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from patrol_sim.integers import is_integer
from patrol_sim.maps import PatrolMap, check_team
from patrol_sim.metrics import DEFAULT_ENTROPY_BIN, IdlenessTracker, Metrics
from patrol_sim.policy import STREAM_ORDER, STREAM_START, Observation, Policy

ORDERS = ("id", "random")


class EngineError(ValueError):
    pass


def draw_start_nodes(num_patrol: int, robots: int, seed: int) -> list[int]:
    """Distinct start nodes drawn uniformly without replacement from the seed."""
    rng = np.random.default_rng([int(seed), STREAM_START])
    return [int(x) for x in rng.choice(num_patrol, size=robots, replace=False)]


def check_start_nodes(m: PatrolMap, robots: int, start_nodes) -> list[int]:
    bad = [x for x in start_nodes if not is_integer(x)]
    if bad:
        raise EngineError(f"start nodes must be integer patrol indices, got {bad[0]!r}")
    nodes = [int(x) for x in start_nodes]
    if len(nodes) != robots:
        raise EngineError(f"start_nodes has {len(nodes)} entries for {robots} robots")
    for x in nodes:
        if not 0 <= x < m.num_patrol:
            raise EngineError(f"start node {x} is not a patrol index 0..{m.num_patrol - 1}")
    if len(set(nodes)) != len(nodes):
        raise EngineError(f"start nodes must be distinct, got {nodes}")
    return nodes


class DecisionOrder:
    """The order in which the deciding robots of a round join the action buffer."""

    def __init__(self, order: str, seed: int):
        if order not in ORDERS:
            raise EngineError(f"order must be one of {', '.join(ORDERS)} (got '{order}')")
        self.order = order
        self._rng = np.random.default_rng([int(seed), STREAM_ORDER])

    def arrange(self, deciding: list[int]) -> list[int]:
        if self.order == "id":
            return sorted(deciding)
        return [int(r) for r in self._rng.permutation(sorted(deciding))]


class Engine:
    def __init__(self, patrol_map: PatrolMap, robots: int, seed: int = 0, steps: int = 0,
                 start_nodes=None, order: str = "id", trace: bool = False,
                 bin_width: int = DEFAULT_ENTROPY_BIN):
        check_team(patrol_map, robots)
        if not is_integer(steps) or steps < 0:
            raise EngineError(f"steps must be an integer >= 0 (got {steps!r})")
        if not is_integer(seed) or seed < 0:
            raise EngineError(f"seed must be a non-negative integer (got {seed!r})")
        self.map = patrol_map
        self.num_robots = robots
        self.seed = seed
        self.steps = steps  # T; 0 = no end
        self.order = DecisionOrder(order, seed)
        if start_nodes is None or len(start_nodes) == 0:
            self.start_nodes = draw_start_nodes(patrol_map.num_patrol, robots, seed)
        else:
            self.start_nodes = check_start_nodes(patrol_map, robots, start_nodes)
        self.t = 0
        self.robot_node = list(self.start_nodes)
        self.robot_target = [-1] * robots  # -1: at its node, waiting for a decision
        self.robot_arrival = [0] * robots
        self.tracker = IdlenessTracker(patrol_map.num_patrol, bin_width)
        self.visit_counts = [0] * patrol_map.num_patrol
        self.decisions = 0
        self.trace = trace
        self.visits: list[list[int]] = []
        self._travel = {key: e.length for key, e in patrol_map.action_edges.items()}

    # -- state --------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.steps > 0 and self.t >= self.steps

    def deciding(self) -> list[int]:
        return [r for r in range(self.num_robots) if self.robot_target[r] < 0]

    def travelling_buffer(self) -> list[tuple[int, int]]:
        """The fixed head of a round's action buffer: robots on edges with their targets."""
        return [(r, self.robot_target[r]) for r in range(self.num_robots) if self.robot_target[r] >= 0]

    def remaining(self) -> list[int]:
        return [max(0, a - self.t) if g >= 0 else 0 for a, g in zip(self.robot_arrival, self.robot_target)]

    def observation(self) -> Observation:
        return Observation(
            t=self.t,
            last_visit=self.tracker.last_visit.copy(),
            robot_node=list(self.robot_node),
            robot_target=list(self.robot_target),
            robot_remaining=self.remaining(),
            visit_counts=list(self.visit_counts),
            map=self.map,
        )

    # -- decisions ----------------------------------------------------------------------------
    def check_action(self, robot: int, target: int) -> int:
        if not 0 <= robot < self.num_robots:
            raise EngineError(f"robot {robot} out of range 0..{self.num_robots - 1}")
        if self.robot_target[robot] >= 0:
            raise EngineError(f"robot {robot} is travelling and cannot decide at t={self.t}")
        if not is_integer(target):
            raise EngineError(f"robot {robot}: target {target!r} is not a patrol node index")
        length = self._travel.get((self.robot_node[robot], int(target)))
        if length is None:
            raise EngineError(
                f"robot {robot}: node {target} is not a neighbour of node {self.robot_node[robot]}"
            )
        return length

    def assign(self, robot: int, target: int) -> None:
        length = self.check_action(robot, target)
        self.robot_target[robot] = int(target)
        self.robot_arrival[robot] = self.t + length
        self.decisions += 1

    # -- time ---------------------------------------------------------------------------------
    def _arrive(self, t: int) -> list[int]:
        arrived = [r for r in range(self.num_robots)
                   if self.robot_target[r] >= 0 and self.robot_arrival[r] == t]
        for r in arrived:
            v = self.robot_target[r]
            if self.tracker.visit(v, t):
                self.visit_counts[v] += 1
            self.robot_node[r] = v
            self.robot_target[r] = -1
            if self.trace:
                self.visits.append([t, r, v])
        return arrived

    def advance(self) -> list[int]:
        """Lockstep: jump to the next arrival (every robot must have a target). Returns the
        robots that arrived (the next decision round), or [] when the run has ended at T."""
        if self.done:
            return []
        if any(g < 0 for g in self.robot_target):
            raise EngineError(f"robots {self.deciding()} have not decided at t={self.t}")
        nxt = min(self.robot_arrival)
        if self.steps > 0 and nxt > self.steps:
            self.t = self.steps
            return []
        self.t = nxt
        return self._arrive(nxt)

    def step(self) -> list[int]:
        """Real time: one step; robots without a decision wait where they are."""
        if self.done:
            return []
        self.t += 1
        return self._arrive(self.t)

    def metrics(self) -> Metrics:
        return self.tracker.metrics(self.t)


def decide_round(engine: Engine, policies: list[Policy]) -> None:
    """Run one decision round offline: the buffer starts with the travelling robots, then the
    deciding robots join it one at a time in the engine's order, each seeing the buffer so far."""
    deciding = engine.deciding()
    if not deciding:
        return
    obs = engine.observation()
    buffer = engine.travelling_buffer()
    for r in engine.order.arrange(deciding):
        target = policies[r].decide(obs, buffer)
        engine.assign(r, target)
        buffer.append((r, int(target)))


@dataclass
class RunResult:
    map: str
    robots: int
    policy: str
    params: dict
    seed: int
    steps: int
    start_nodes: list[int]
    order: str
    metrics: Metrics
    intervals: list[list[int]]
    decisions: int
    visits: list[list[int]] | None = field(default=None)
    policies: list[str] | None = field(default=None)  # per robot, when they differ
    label: str = ""  # what tables call this policy (name, or name:params when repeated)
    attacks: dict | None = field(default=None)  # patrol_sim.attacks.attacks_record, when computed

    def record(self) -> dict:
        """One `runs.jsonl` line (DESIGN.md §8)."""
        rec = {
            "map": self.map,
            "robots": self.robots,
            "policy": self.policy,
            "params": self.params,
            "seed": self.seed,
            "steps": self.steps,
            "order": self.order,
            "start_nodes": self.start_nodes,
            **self.metrics.as_dict(),
            "decisions": self.decisions,
            "intervals": self.intervals,
        }
        if self.attacks is not None:
            rec["attacks"] = self.attacks
        if self.policies is not None:
            rec["policies"] = self.policies
        if self.visits is not None:
            rec["visits"] = self.visits
        return rec


def run_episode(engine: Engine, policies: list[Policy], policy: str = "",
                params: dict | None = None, label: str = "") -> RunResult:
    """Run an engine with one policy instance per robot until T."""
    if engine.steps <= 0:
        raise EngineError("an offline run needs steps >= 1")
    if len(policies) != engine.num_robots:
        raise EngineError(f"{len(policies)} policies for {engine.num_robots} robots")
    decide_round(engine, policies)
    # A round at T itself would decide moves that never happen: stop there.
    while engine.advance() and not engine.done:
        decide_round(engine, policies)
    return episode_result(engine, policy or policies[0].name, params, label)


def episode_result(engine: Engine, policy: str, params: dict | None = None,
                   label: str = "") -> RunResult:
    """The result of an engine's finished run (what a `runs.jsonl` line records)."""
    return RunResult(
        map=engine.map.name, robots=engine.num_robots, policy=policy, label=label,
        params=dict(params or {}), seed=engine.seed, steps=engine.steps,
        start_nodes=list(engine.start_nodes), order=engine.order.order, metrics=engine.metrics(),
        intervals=[list(iv) for iv in engine.tracker.intervals], decisions=engine.decisions,
        visits=engine.visits if engine.trace else None,
    )

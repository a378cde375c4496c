"""The stack's protocol messages: typed, versioned, validated (plain Python, no rclpy).

Each protocol message travels as JSON in a `std_msgs/String` (`ros2 topic echo` shows it as
text). Every payload carries `"v"` (SCHEMA_VERSION), `"kind"` and the `session` of the run: a
random id the simulator draws at start-up, so that messages of an earlier run are recognised
and dropped. `decode(...)` checks shape, types and ranges against the team it is given and
raises `WireError` (a one-line reason) for anything it would not apply.

Messages (producer -> consumer):

- `RunInfo` (sim -> all, /patrol/map, transient local): the map document and the run's inputs.
- `Ready` (every node -> sim, coordinator, metrics, /patrol/ready, transient local).
- `RoundRequest` (sim -> coordinator, /patrol/round): the round-start snapshot of the engine.
- `DecisionRequest` (coordinator -> /robot_<i>/decision_request): the snapshot, the robot asked
  and the action buffer so far.
- `Decision` (policy node -> coordinator, /patrol/decisions): the robot's target, or -1 with an
  error when its plugin failed (the coordinator then falls back at once).
- `JointAction` (coordinator -> sim, /patrol/joint_action): the round's decisions in buffer order.
- `SimStatus` (sim -> all, /patrol/sim_status): `running` after each applied round, `end` when
  the run is over (or the sim is stopped), with the decision count and wall-clock timings.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

from patrol_msgs_py import SCHEMA_VERSION


class WireError(ValueError):
    """A message that must be dropped; the text says why in one line."""


@dataclass(frozen=True)
class Team:
    """What a receiver knows about the run, to range-check messages against."""

    num_nodes: int                      # M patrol nodes
    num_robots: int                     # N robots
    neighbours: tuple[frozenset, ...] | None = None  # per patrol node, its action-graph neighbours

    def is_neighbour(self, u: int, v: int) -> bool:
        return self.neighbours is None or v in self.neighbours[u]


# -- messages ----------------------------------------------------------------------------------
@dataclass
class RunInfo:
    session: str
    map_doc: dict            # a map document (DESIGN.md §3) with integer node ids
    robots: int
    seed: int
    steps: int               # T; 0 = until stopped
    start_nodes: list[int]   # patrol indices, robot order
    rate: float              # 0 = lockstep
    step_duration: float
    kind = "run"


@dataclass
class Ready:
    session: str
    role: str                # "coordinator" | "policy" | "metrics"
    robot: int = -1          # policy nodes
    policy: str = ""         # policy nodes: plugin name
    params: dict = field(default_factory=dict)  # policy nodes: validated plugin parameters
    order: str = ""          # coordinator: decision order
    kind = "ready"


ROLES = ("coordinator", "policy", "metrics")


@dataclass
class Snapshot:
    """The engine's observation at a round's start (Observation without the map)."""

    t: int
    last_visit: list[int]       # (M,)
    visit_counts: list[int]     # (M,)
    robot_node: list[int]       # (N,)
    robot_target: list[int]     # (N,) -1 = deciding
    robot_remaining: list[int]  # (N,)
    # Robots out of the team for now (the fleet node's lost robots, or robots still driving to
    # their node): neither asked nor in the buffer; they sit at their last node with target -1.
    # The simulator never has any (and then the field is not sent).
    absent: list[int] = field(default_factory=list)

    @property
    def deciding(self) -> list[int]:
        return [r for r, g in enumerate(self.robot_target) if g < 0 and r not in self.absent]

    def travelling_buffer(self) -> list[tuple[int, int]]:
        """The fixed head of the round's buffer, in robot-id order (as `Engine` builds it)."""
        return [(r, g) for r, g in enumerate(self.robot_target) if g >= 0]


@dataclass
class RoundRequest:
    session: str
    round: int
    snapshot: Snapshot
    kind = "round"


@dataclass
class DecisionRequest:
    session: str
    round: int
    robot: int
    snapshot: Snapshot
    buffer: list[tuple[int, int]]
    kind = "decide"


@dataclass
class Decision:
    session: str
    round: int
    robot: int
    target: int              # -1: the robot declines (its plugin failed), see `error`
    policy: str = ""         # the plugin that decided (shows live swaps)
    error: str = ""
    kind = "decision"


@dataclass
class JointAction:
    session: str
    round: int
    t: int
    actions: list[tuple[int, int]]   # the deciding robots, in buffer order
    fallback: list[int] = field(default_factory=list)  # robots decided by the fallback strategy
    kind = "joint_action"


SIM_STATES = ("running", "end")


@dataclass
class SimStatus:
    session: str
    state: str               # "running" | "end"
    t: int
    decisions: int
    reason: str = ""         # at the end: "finished" | "stopped"
    stats: dict = field(default_factory=dict)  # at the end: timings, fallback_decisions
    kind = "sim_status"


@dataclass
class Counted:
    """metrics -> sim: every step up to `t` is counted. In lockstep the simulator holds its next
    round while it is too far ahead, so that a stalled metrics node loses no step."""
    session: str
    t: int
    kind = "counted"


MESSAGE_TYPES = {c.kind: c for c in (RunInfo, Ready, RoundRequest, DecisionRequest, Decision,
                                     JointAction, SimStatus, Counted)}


# -- encoding ----------------------------------------------------------------------------------
def _snapshot_dict(s: Snapshot) -> dict:
    out = {"t": s.t, "last_visit": s.last_visit, "visit_counts": s.visit_counts,
           "robot_node": s.robot_node, "robot_target": s.robot_target,
           "robot_remaining": s.robot_remaining}
    if s.absent:
        out["absent"] = list(s.absent)
    return out


def encode(msg) -> str:
    """One protocol message -> its JSON text (compact; ints stay ints)."""
    body: dict[str, Any] = {"v": SCHEMA_VERSION, "kind": msg.kind}
    if isinstance(msg, RunInfo):
        doc = dict(msg.map_doc)
        doc["nodes"] = {str(k): v for k, v in msg.map_doc["nodes"].items()}  # JSON keys are text
        body.update(session=msg.session, map=doc, robots=msg.robots, seed=msg.seed,
                    steps=msg.steps, start_nodes=list(msg.start_nodes), rate=msg.rate,
                    step_duration=msg.step_duration)
    elif isinstance(msg, Ready):
        body.update(session=msg.session, role=msg.role, robot=msg.robot, policy=msg.policy,
                    params=msg.params, order=msg.order)
    elif isinstance(msg, RoundRequest):
        body.update(session=msg.session, round=msg.round, obs=_snapshot_dict(msg.snapshot))
    elif isinstance(msg, DecisionRequest):
        body.update(session=msg.session, round=msg.round, robot=msg.robot,
                    obs=_snapshot_dict(msg.snapshot), buffer=[list(p) for p in msg.buffer])
    elif isinstance(msg, Decision):
        body.update(session=msg.session, round=msg.round, robot=msg.robot, target=msg.target,
                    policy=msg.policy, error=msg.error)
    elif isinstance(msg, JointAction):
        body.update(session=msg.session, round=msg.round, t=msg.t,
                    actions=[list(p) for p in msg.actions], fallback=list(msg.fallback))
    elif isinstance(msg, SimStatus):
        body.update(session=msg.session, state=msg.state, t=msg.t, decisions=msg.decisions,
                    reason=msg.reason, stats=msg.stats)
    elif isinstance(msg, Counted):
        body.update(session=msg.session, t=msg.t)
    else:
        raise TypeError(f"not a protocol message: {type(msg).__name__}")
    return json.dumps(body, separators=(",", ":"), allow_nan=False)


# -- decoding ----------------------------------------------------------------------------------
def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


_DECIMAL = re.compile(r"-?[0-9]+")  # ASCII only: str.isdigit() and int() take '²', '١', '1_0'
SEED_MAX = 2 ** 63 - 1  # a ROS integer parameter is an int64


def decimal_int(text) -> int | None:
    """`text` as an integer when it is one written in ASCII decimal digits (with an optional
    '-'), else None."""
    if isinstance(text, str) and _DECIMAL.fullmatch(text):
        return int(text)
    return None


def _int(body: dict, key: str, lo: int | None = None, hi: int | None = None) -> int:
    x = body.get(key)
    if not _is_int(x):
        raise WireError(f"'{key}' must be an integer, got {x!r}")
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise WireError(f"'{key}' = {x} out of range {lo}..{hi if hi is not None else ''}")
    return x


def _num(body: dict, key: str, lo: float = -math.inf) -> float:
    x = body.get(key)
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or x < lo:
        raise WireError(f"'{key}' must be a finite number >= {lo}, got {x!r}")
    return float(x)


def _str(body: dict, key: str, allowed=None) -> str:
    x = body.get(key)
    if not isinstance(x, str):
        raise WireError(f"'{key}' must be a string, got {x!r}")
    if allowed is not None and x not in allowed:
        raise WireError(f"'{key}' = {x!r} is not one of {', '.join(allowed)}")
    return x


def int_vector(x, n: int, lo: int, hi: int | None, what: str) -> list[int]:
    if not isinstance(x, list):
        raise WireError(f"'{what}' must be a list, got {type(x).__name__}")
    if len(x) != n:
        raise WireError(f"'{what}' has {len(x)} entries, expected {n}")
    for i, v in enumerate(x):
        if not _is_int(v) or v < lo or (hi is not None and v > hi):
            raise WireError(f"'{what}'[{i}] = {v!r} is not an integer in {lo}..{'' if hi is None else hi}")
    return x


def _pairs(x, what: str, team: Team) -> list[tuple[int, int]]:
    if not isinstance(x, list):
        raise WireError(f"'{what}' must be a list of [robot, target] pairs")
    out, seen = [], set()
    for i, p in enumerate(x):
        if (not isinstance(p, list) or len(p) != 2 or not all(map(_is_int, p))
                or not 0 <= p[0] < team.num_robots or not 0 <= p[1] < team.num_nodes):
            raise WireError(f"'{what}'[{i}] = {p!r} is not a [robot 0..{team.num_robots - 1}, "
                            f"node 0..{team.num_nodes - 1}] pair")
        if p[0] in seen:
            raise WireError(f"'{what}' names robot {p[0]} twice")
        seen.add(p[0])
        out.append((p[0], p[1]))
    return out


def decode_snapshot(x, team: Team) -> Snapshot:
    if not isinstance(x, dict):
        raise WireError("'obs' must be an object")
    t = _int(x, "t", 0)
    m, n = team.num_nodes, team.num_robots
    last = int_vector(x.get("last_visit"), m, 0, t, "last_visit")
    counts = int_vector(x.get("visit_counts"), m, 0, None, "visit_counts")
    node = int_vector(x.get("robot_node"), n, 0, m - 1, "robot_node")
    target = int_vector(x.get("robot_target"), n, -1, m - 1, "robot_target")
    remaining = int_vector(x.get("robot_remaining"), n, 0, None, "robot_remaining")
    for r in range(n):
        if target[r] >= 0:
            if remaining[r] < 1:
                raise WireError(f"robot {r} travels to {target[r]} with no remaining time")
            if not team.is_neighbour(node[r], target[r]):
                raise WireError(f"robot {r}: target {target[r]} is not a neighbour of node {node[r]}")
        elif remaining[r] != 0:
            raise WireError(f"robot {r} is deciding but has {remaining[r]} steps remaining")
    absent = x.get("absent", [])
    if (not isinstance(absent, list) or not all(_is_int(r) and 0 <= r < n for r in absent)
            or len(set(absent)) != len(absent)):
        raise WireError(f"'absent' must list distinct robot ids 0..{n - 1}")
    for r in absent:
        if target[r] >= 0:
            raise WireError(f"robot {r} is absent but travels to {target[r]}")
    return Snapshot(t, last, counts, node, target, remaining, sorted(absent))


def _check_map_doc(doc) -> dict:
    """Shape only (the map module validates the content); JSON text keys back to int ids."""
    if not isinstance(doc, dict) or not isinstance(doc.get("nodes"), dict):
        raise WireError("'map' must be a map document with 'nodes' and 'edges'")
    nodes = {}
    for k, v in doc["nodes"].items():
        nid = decimal_int(k)
        if nid is None:
            raise WireError(f"map node id {k!r} is not an integer")
        nodes[nid] = v
    out = dict(doc)
    out["nodes"] = nodes
    return out


def parse(text: str) -> tuple[str, dict]:
    """JSON text -> (kind, body) after the version check."""
    if not isinstance(text, str):
        raise WireError("payload is not text")
    try:
        body = json.loads(text)
    except (ValueError, RecursionError):
        raise WireError("payload is not valid JSON") from None
    if not isinstance(body, dict):
        raise WireError("payload is not a JSON object")
    v = body.get("v")
    if v != SCHEMA_VERSION:
        raise WireError(f"schema version {v!r}, expected {SCHEMA_VERSION}")
    kind = body.get("kind")
    if kind not in MESSAGE_TYPES:
        raise WireError(f"unknown message kind {kind!r}")
    if not isinstance(body.get("session"), str) or not body["session"]:
        raise WireError("missing 'session'")
    return kind, body


def decode(text: str, expect: type, team: Team | None = None, session: str | None = None):
    """Decode and validate one message of type `expect`.

    `team` is needed for every kind except RunInfo and Ready; `session` (when given) must match.
    """
    kind, body = parse(text)
    if kind != expect.kind:
        raise WireError(f"expected a '{expect.kind}' message, got '{kind}'")
    sess = body["session"]
    if session is not None and sess != session:
        raise WireError(f"message of another run (session {sess}, current {session})")
    if expect is RunInfo:
        robots = _int(body, "robots", 1)
        steps = _int(body, "steps", 0)
        start = body.get("start_nodes")
        if not isinstance(start, list) or len(start) != robots or not all(map(_is_int, start)):
            raise WireError(f"'start_nodes' must list {robots} patrol indices")
        twice = next((v for i, v in enumerate(start) if v in start[:i]), None)
        if twice is not None:
            raise WireError(f"'start_nodes' names patrol node {twice} twice")
        return RunInfo(sess, _check_map_doc(body.get("map")), robots,
                       _int(body, "seed", 0, SEED_MAX), steps,
                       start, _num(body, "rate", 0.0), _num(body, "step_duration", 0.0))
    if expect is Ready:
        role = _str(body, "role", ROLES)
        robot = _int(body, "robot", -1)
        if role == "policy" and robot < 0:
            raise WireError("a policy node's ready message needs its robot id")
        if team is not None and robot >= team.num_robots:
            raise WireError(f"unknown robot {robot} (team of {team.num_robots})")
        params = body.get("params", {})
        if not isinstance(params, dict):
            raise WireError("'params' must be an object")
        return Ready(sess, role, robot, _str(body, "policy"), params, _str(body, "order"))
    if team is None:
        raise ValueError(f"decoding '{kind}' needs the team")
    n = team.num_robots
    if expect is RoundRequest:
        return RoundRequest(sess, _int(body, "round", 0), decode_snapshot(body.get("obs"), team))
    if expect is DecisionRequest:
        snap = decode_snapshot(body.get("obs"), team)
        robot = _int(body, "robot", 0, n - 1)
        if snap.robot_target[robot] >= 0:
            raise WireError(f"robot {robot} is travelling in this snapshot, it cannot decide")
        if robot in snap.absent:
            raise WireError(f"robot {robot} is absent in this snapshot, it cannot decide")
        buffer = _pairs(body.get("buffer"), "buffer", team)
        if any(r == robot for r, _ in buffer):
            raise WireError(f"the buffer already holds robot {robot}")
        return DecisionRequest(sess, _int(body, "round", 0), robot, snap, buffer)
    if expect is Decision:
        return Decision(sess, _int(body, "round", 0), _int(body, "robot", 0, n - 1),
                        _int(body, "target", -1, team.num_nodes - 1), _str(body, "policy"),
                        _str(body, "error"))
    if expect is JointAction:
        fallback = body.get("fallback", [])
        if not isinstance(fallback, list) or not all(_is_int(r) and 0 <= r < n for r in fallback):
            raise WireError("'fallback' must list robot ids")
        return JointAction(sess, _int(body, "round", 0), _int(body, "t", 0),
                           _pairs(body.get("actions"), "actions", team), fallback)
    if expect is SimStatus:
        stats = body.get("stats", {})
        if not isinstance(stats, dict):
            raise WireError("'stats' must be an object")
        return SimStatus(sess, _str(body, "state", SIM_STATES), _int(body, "t", 0),
                         _int(body, "decisions", 0), _str(body, "reason"), stats)
    if expect is Counted:
        return Counted(sess, _int(body, "t", 0))
    raise TypeError(f"cannot decode {expect!r}")


def check_run(run: RunInfo, num_patrol: int) -> None:
    """What `decode` cannot check before the map is built: a team the map has room for, and
    start nodes that are its patrol indices (WireError otherwise)."""
    if run.robots > num_patrol:
        raise WireError(f"{run.robots} robots on a map of {num_patrol} patrol nodes")
    int_vector(run.start_nodes, run.robots, 0, num_patrol - 1, "start_nodes")


def team_of(patrol_map, robots: int) -> Team:
    """The range-check context of a run on a map (anything with .num_patrol and .neighbours)."""
    return Team(patrol_map.num_patrol, robots,
                tuple(frozenset(nb) for nb in patrol_map.neighbours))


def map_document(patrol_map) -> dict:
    """A map (anything with the PatrolMap attributes) as a map document (DESIGN.md §3) that
    `patrol_sim.maps.map_from_dict` turns back into the same map: every node with its
    coordinates and patrol flag, every corridor edge with its explicit length."""
    doc = {
        "name": patrol_map.name,
        "frame_id": patrol_map.frame_id,
        "nodes": {int(i): {"xy": [float(n.xy[0]), float(n.xy[1])], "patrol": bool(n.patrol)}
                  for i, n in sorted(patrol_map.nodes.items())},
        "edges": [[int(u), int(v), int(w)] for u, v, w in patrol_map.edges],
    }
    if patrol_map.paper_robots is not None:
        doc["paper_robots"] = int(patrol_map.paper_robots)
    return doc


# -- /patrol/idleness (Float32MultiArray) --------------------------------------------------------
# data[i] = idleness of patrol node i; the single layout dimension is labelled "t=<step>" so that
# a receiver knows which step a message describes (a Float32MultiArray has no header). Float32
# holds integers exactly up to 2**24 steps.
IDLENESS_LABEL_PREFIX = "t="
FLOAT32_EXACT = 2 ** 24


def idleness_label(t: int) -> str:
    return f"{IDLENESS_LABEL_PREFIX}{int(t)}"


def parse_idleness_label(label: str) -> int:
    if not isinstance(label, str) or not label.startswith(IDLENESS_LABEL_PREFIX):
        raise WireError(f"layout label {label!r} is not 't=<step>'")
    t = decimal_int(label[len(IDLENESS_LABEL_PREFIX):])
    if t is None or t < 0:
        raise WireError(f"layout label {label!r} is not 't=<step>'")
    return t


def check_idleness(values, num_nodes: int, t: int) -> list[int]:
    """The idleness vector of step t as integers; WireError for a wrong size, NaN, negative,
    fractional or impossible (> t) entries."""
    if len(values) != num_nodes:
        raise WireError(f"{len(values)} idleness values, expected {num_nodes}")
    out = []
    for i, x in enumerate(values):
        x = float(x)
        if not math.isfinite(x) or x < 0 or x != int(x) or x > t:
            raise WireError(f"idleness[{i}] = {x!r} is not an integer in 0..{t}")
        out.append(int(x))
    return out


class ReadyBoard:
    """The latest Ready of every node, by run session. Announcements can arrive before the run
    description that they refer to (they come from other writers), so they are kept by session
    rather than dropped."""

    def __init__(self, keep_sessions: int = 4):
        self.keep = keep_sessions
        self._by_session: dict[str, dict[tuple[str, int], Ready]] = {}

    def add(self, ready: Ready) -> None:
        board = self._by_session.pop(ready.session, {})
        board[(ready.role, ready.robot)] = ready
        self._by_session[ready.session] = board  # most recent session last
        while len(self._by_session) > self.keep:
            self._by_session.pop(next(iter(self._by_session)))

    def of(self, session: str, role: str) -> dict[int, Ready]:
        """robot (-1 for non-policy roles) -> its latest Ready in that session."""
        return {robot: r for (rl, robot), r in self._by_session.get(session, {}).items() if rl == role}

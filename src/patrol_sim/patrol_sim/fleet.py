"""The fleet: patrol bookkeeping for robots that drive themselves (no rclpy; `fleet_node` is its
ROS adapter).

Real robots, or robots simulated by Gazebo and Nav2, move in continuous time and say where they
are; the stack's policies, coordinator and metrics count in integer steps. `Fleet` joins the two:

- **Time**: a `StepClock` cuts the ROS clock (seconds, wall or simulated) into steps of
  `step_duration` s from the run's start; step t covers ((t−1)·d, t·d].
- **Arrival**: a robot whose pose comes within `arrival_radius` metres of its target has visited
  it, in the step its pose arrived in (or, if that step was published already, the next one).
  Visits go through `IdlenessTracker`, the one metrics implementation.
- **Start**: each robot's first pose puts it at its nearest patrol node; a robot farther than
  `arrival_radius` is sent there first, and the run starts (t = 0, every robot deciding) once
  every robot is at its start node.
- **Pose sources**: a *continuous* source (odometry, a simulator's ground truth, the stand-ins'
  default) publishes all the time, standing still included; an *on-motion* source publishes
  only when the robot moves, as AMCL does (`amcl_pose`: a first pose, then one per 0.25 m or
  0.2 rad of motion; latched, so the last one stays valid). `pose_source` says which: `auto`
  takes a robot as on-motion once one of its poses came latched (`pose(..., latched=True)`: the
  adapter heard it on a reliable transient-local reader, which only such a publisher matches).
- **Lost robots**: a robot with a continuous source that sends no pose for `pose_timeout`
  seconds (before the start too) leaves the decision rounds and the buffer (its goal is
  forgotten; `Snapshot.absent` names it) and rejoins at its nearest patrol node when its poses
  return (sent there first when farther than `arrival_radius`). Silence says nothing about an
  on-motion robot (a robot standing at its node, or one whose navigator aborted its goal, is
  silent): it stays in the team at its last known pose, and a goal it does not reach goes the
  goal time-out way below. The adapter may still report one lost (`lose`), e.g. when its pose
  publisher leaves the ROS graph; it rejoins with its next pose.
- **Goal time-outs**: a goal not reached within `goal_timeout_factor` × the edge's expected
  travel time (its length × step_duration; at least `goal_timeout_min` s) is resent once, then
  dropped: the robot decides again from its nearest patrol node.

Every event is counted (`counts`) and kept in `events` for the results file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from patrol_msgs_py.protocol import Snapshot
from patrol_sim.maps import PatrolMap
from patrol_sim.metrics import DEFAULT_ENTROPY_BIN, IdlenessTracker

# Robot states. A robot is in the team (takes part in rounds) when ACTIVE.
WAITING = "waiting"      # no pose yet
APPROACH = "approach"    # driving to its nearest patrol node (start, rejoin, after a drop)
ACTIVE = "active"        # at a node deciding, or on an action edge
LOST = "lost"            # poses stopped

POSE_TYPES = ("PoseWithCovarianceStamped", "Odometry", "PoseStamped")
POSE_SOURCES = ("auto", "continuous", "on_motion")
DROP_REASONS = ("non_finite", "wrong_frame", "unknown_robot")
MAX_EVENTS = 1000  # kept in the results file; the counts go on beyond


class StepClock:
    """Seconds on the ROS clock -> integer steps of `step_duration` since `start`."""

    def __init__(self, step_duration: float):
        if not step_duration > 0:
            raise ValueError(f"step_duration must be > 0, got {step_duration!r}")
        self.step_duration = float(step_duration)
        self.t0: float | None = None

    def start(self, now: float) -> None:
        self.t0 = float(now)

    def step_at(self, now: float) -> int:
        """The last step boundary passed at `now` (0 before the first one; never negative, so a
        clock that jumps back, a restarted simulator say, holds time still instead)."""
        if self.t0 is None:
            return 0
        # the epsilon keeps k·d, computed in floating point, inside step k
        return max(0, math.floor((now - self.t0) / self.step_duration + 1e-9))


def nearest_node(patrol_map: PatrolMap, x: float, y: float) -> tuple[int, float]:
    """(patrol index, distance in metres) of the patrol node nearest to (x, y)."""
    d = np.hypot(patrol_map.coords[:, 0] - x, patrol_map.coords[:, 1] - y)
    k = int(np.argmin(d))
    return k, float(d[k])


def arrival_heading(patrol_map: PatrolMap, u: int, v: int) -> float:
    """Yaw on arrival at v along the action edge u -> v: the direction of its corridor's last
    segment (from the last waypoint, or from u, to v)."""
    a, b = patrol_map.action_edges[(u, v)].corridor[-2:]
    (x0, y0), (x1, y1) = patrol_map.nodes[a].xy, patrol_map.nodes[b].xy
    return math.atan2(y1 - y0, x1 - x0)


def pose_problem(frame_id: str, expected_frame: str, values) -> str | None:
    """Why a pose must be dropped (one of DROP_REASONS), or None."""
    if not all(math.isfinite(float(v)) for v in values):
        return "non_finite"
    if frame_id != expected_frame:
        return "wrong_frame"
    return None


@dataclass
class Goal:
    """A goal to send: robot, patrol node, the node's coordinates and the heading on arrival."""

    robot: int
    node: int
    x: float
    y: float
    yaw: float
    kind: str  # "move" (an action edge), "approach" (to the nearest node), "resend"


@dataclass
class RobotState:
    status: str = WAITING
    node: int = -1             # patrol index: the node it is at, left, or approaches
    target: int = -1           # ACTIVE: the node it travels to; -1 = deciding
    depart_step: int = 0
    deadline: float = math.inf  # ROS seconds by which the current goal is due
    resent: bool = False
    last_pose: float = -math.inf
    on_motion: bool = False     # poses only on motion (AMCL-like): silence is not a fault
    xy: tuple[float, float] = (math.nan, math.nan)
    goal: Goal | None = None


@dataclass
class FleetCounts:
    goals_sent: int = 0
    arrivals: int = 0
    resends: int = 0
    dropped_goals: int = 0
    lost: int = 0
    rejoined: int = 0
    dropped_poses: dict = field(default_factory=lambda: {r: 0 for r in DROP_REASONS})

    def as_dict(self) -> dict:
        return {"goals_sent": self.goals_sent, "arrivals": self.arrivals, "resends": self.resends,
                "dropped_goals": self.dropped_goals, "lost": self.lost, "rejoined": self.rejoined,
                "dropped_poses": dict(self.dropped_poses)}


class Fleet:
    """The patrol state of a team of self-driving robots. Every method takes `now`, the ROS
    clock in seconds; goals to send collect in `outbox` (the node publishes and clears it), log
    lines in `log` as (level, text)."""

    def __init__(self, patrol_map: PatrolMap, robots: int, step_duration: float, steps: int = 0,
                 arrival_radius: float = 0.5, pose_timeout: float = 2.0,
                 goal_timeout_factor: float = 3.0, goal_timeout_min: float = 2.0,
                 bin_width: int = DEFAULT_ENTROPY_BIN, trace: bool = False,
                 pose_source: str = "auto"):
        if pose_source not in POSE_SOURCES:
            raise ValueError(f"pose_source must be one of {', '.join(POSE_SOURCES)}, got {pose_source!r}")
        self.map = patrol_map
        self.n = robots
        self.steps = steps
        self.clock = StepClock(step_duration)
        self.radius = arrival_radius
        self.pose_timeout = pose_timeout
        self.goal_factor = goal_timeout_factor
        self.goal_min = goal_timeout_min
        self.tracker = IdlenessTracker(patrol_map.num_patrol, bin_width)
        self.visit_counts = [0] * patrol_map.num_patrol
        self.pose_source = pose_source
        self.robots = [RobotState(on_motion=pose_source == "on_motion") for _ in range(robots)]
        self.start_nodes: list[int] = []
        self.started = False
        self.t = 0                                   # last step published
        self.decisions = 0
        self.counts = FleetCounts()
        self.events: list[dict] = []
        self.visits: list[list[int]] | None = [] if trace else None
        self.outbox: list[Goal] = []
        self.log: list[tuple[str, str]] = []
        self._arrived: list[tuple[int, int, int]] = []  # (step, robot, node) not published yet
        # metres per second at the map's pace (edge length in steps = travel time): the
        # expected time of a goal that follows no action edge
        euclid = sum(math.dist(patrol_map.nodes[u].xy, patrol_map.nodes[v].xy) for u, v, _ in patrol_map.edges)
        self.map_speed = euclid / (sum(w for _, _, w in patrol_map.edges) * step_duration) or 1.0

    # -- state -----------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.started and self.steps > 0 and self.t >= self.steps

    def deciding(self) -> list[int]:
        return [r for r, s in enumerate(self.robots) if s.status == ACTIVE and s.target < 0]

    def absent(self) -> list[int]:
        return [r for r, s in enumerate(self.robots) if s.status != ACTIVE]

    def missing_at_start(self) -> list[str]:
        """What keeps the run from starting: robots without a pose, or not at their node yet."""
        out = []
        for r, s in enumerate(self.robots):
            if s.status == WAITING:
                out.append(f"robot {r}: no pose yet")
            elif s.status == APPROACH:
                out.append(f"robot {r}: driving to its start node {s.node}")
            elif s.status == LOST:
                out.append(f"robot {r}: poses stopped" if not s.on_motion else
                           f"robot {r}: lost, waiting for its next pose")
        return out

    def snapshot(self) -> Snapshot:
        """The observation at the current step, as a decision round carries it."""
        node, target, remaining = [], [], []
        for s in self.robots:
            travelling = s.status == ACTIVE and s.target >= 0
            node.append(s.node)
            target.append(s.target if travelling else -1)
            remaining.append(max(1, s.depart_step + self.map.travel_time(s.node, s.target) - self.t)
                             if travelling else 0)
        return Snapshot(self.t, self.tracker.last_visit.tolist(), list(self.visit_counts), node,
                        target, remaining, self.absent())

    # -- goals -----------------------------------------------------------------------------------
    def _event(self, robot: int, kind: str, **extra) -> None:
        if len(self.events) < MAX_EVENTS:
            self.events.append({"t": self.t, "robot": robot, "event": kind, **extra})

    def _send(self, r: int, goal: Goal, expected_s: float, now: float) -> None:
        s = self.robots[r]
        s.goal = goal
        s.deadline = now + max(self.goal_min, self.goal_factor * expected_s)
        self.outbox.append(goal)
        if goal.kind == "resend":
            self.counts.resends += 1
        else:
            s.resent = False
            self.counts.goals_sent += 1

    def _approach(self, r: int, now: float) -> None:
        """Send robot r to its nearest patrol node (it is out of the team until it is there)."""
        s = self.robots[r]
        x, y = s.xy
        node, dist = nearest_node(self.map, x, y)
        s.status, s.node, s.target = APPROACH, node, -1
        nx, ny = self.map.coords[node]
        yaw = math.atan2(ny - y, nx - x)
        self._send(r, Goal(r, node, float(nx), float(ny), yaw, "approach"), dist / self.map_speed, now)

    def _join(self, r: int, node: int) -> None:
        s = self.robots[r]
        s.status, s.node, s.target, s.goal, s.deadline = ACTIVE, node, -1, None, math.inf

    def assign(self, r: int, target: int, now: float) -> str | None:
        """Robot r's decision of the round: send it to `target`. -> why it was not applied (the
        robot left the team or moved on since the round began), or None."""
        s = self.robots[r]
        if s.status != ACTIVE or s.target >= 0:
            return f"robot {r} is no longer deciding ({s.status})"
        if not self.map.is_neighbour(s.node, target):
            return f"robot {r}: node {target} is not a neighbour of node {s.node}"
        s.target, s.depart_step = int(target), self.t
        self.decisions += 1
        x, y = self.map.coords[target]
        expected = self.map.travel_time(s.node, target) * self.clock.step_duration
        self._send(r, Goal(r, int(target), float(x), float(y), arrival_heading(self.map, s.node, target),
                           "move"), expected, now)
        return None

    # -- inputs ----------------------------------------------------------------------------------
    def drop_pose(self, reason: str) -> None:
        self.counts.dropped_poses[reason] += 1

    def latched(self, r: int) -> None:
        """Robot r's poses come from a latched (reliable, transient-local) publisher, AMCL's kind:
        with `pose_source` auto it is an on-motion robot from now on."""
        s = self.robots[r]
        if self.pose_source == "auto" and not s.on_motion:
            s.on_motion = True
            self.log.append(("info", f"robot {r}: latched poses (AMCL-like, published on motion "
                                     "only): silence does not make it lost"))

    def pose(self, r: int, x: float, y: float, now: float, latched: bool = False) -> None:
        """A valid pose of robot r (map frame, metres); `latched`: heard on the latched reader."""
        if latched:
            self.latched(r)
        s = self.robots[r]
        s.last_pose, s.xy = now, (float(x), float(y))
        if s.status in (WAITING, LOST):
            node, dist = nearest_node(self.map, x, y)
            if s.status == LOST:
                self.counts.rejoined += 1
                self._event(r, "rejoined", node=node)
                self.log.append(("info", f"robot {r}: poses are back at t={self.t}; it rejoins at "
                                         f"node {node} ({dist:.2f} m away)"))
            if dist > self.radius:
                self._approach(r, now)
            else:
                self._join(r, node)
            return
        if s.status == APPROACH:
            if math.dist(s.xy, self.map.coords[s.node]) <= self.radius:
                self._join(r, s.node)
                if self.started:  # a real arrival during the run: a visit
                    self._arrive(r, s.node, now)
            return
        if s.target >= 0 and math.dist(s.xy, self.map.coords[s.target]) <= self.radius:
            v = s.target
            self._join(r, v)
            self._arrive(r, v, now)

    def _arrive(self, r: int, v: int, now: float) -> None:
        self.counts.arrivals += 1
        step = max(self.t + 1, math.ceil((now - self.clock.t0) / self.clock.step_duration - 1e-9))
        self._arrived.append((step, r, v))

    def start(self, now: float) -> list[int]:
        """t = 0: every robot is at its start node and decides. -> the start nodes."""
        self.clock.start(now)
        self.started = True
        self.start_nodes = [s.node for s in self.robots]
        self._arrived.clear()
        return self.start_nodes

    # -- time ------------------------------------------------------------------------------------
    def tick(self, now: float) -> list[tuple[int, list[int]]]:
        """Advance to `now`: the steps passed since the last tick, each as (t, idleness per patrol
        node) with its arrivals applied; then lost robots and overdue goals. Before the start only
        the faults are handled."""
        out = []
        if self.started and not self.done:
            target = self.clock.step_at(now)
            if self.steps > 0:
                target = min(target, self.steps)
            while self.t < target:
                self.t += 1
                now_due = [a for a in self._arrived if a[0] <= self.t]
                self._arrived = [a for a in self._arrived if a[0] > self.t]
                for _, r, v in sorted(now_due):
                    if self.tracker.visit(v, self.t):
                        self.visit_counts[v] += 1
                    if self.visits is not None:
                        self.visits.append([self.t, r, v])
                out.append((self.t, (self.t - self.tracker.last_visit).tolist()))
        self._faults(now)
        return out

    def lose(self, r: int, why: str) -> None:
        """Robot r leaves the team until its next pose (the adapter's word: e.g. its on-motion
        pose publisher left the ROS graph). Nothing happens to a robot without a pose yet or
        lost already."""
        s = self.robots[r]
        if s.status in (WAITING, LOST):
            return
        s.status, s.target, s.goal, s.deadline = LOST, -1, None, math.inf
        self.counts.lost += 1
        self._event(r, "lost")
        self.log.append(("warn", f"robot {r}: {why} at t={self.t}: it leaves the team until its "
                                 "poses return"))

    def _faults(self, now: float) -> None:
        for r, s in enumerate(self.robots):
            if s.status in (WAITING, LOST):
                continue
            if not s.on_motion and now - s.last_pose > self.pose_timeout:
                self.lose(r, f"no pose for {self.pose_timeout:g} s")
                continue
            if s.goal is None or now <= s.deadline:
                continue
            if not s.resent:
                s.resent = True
                g = s.goal
                self._send(r, Goal(r, g.node, g.x, g.y, g.yaw, "resend"), self._expected(r, g), now)
                self._event(r, "resent", node=g.node)
                self.log.append(("warn", f"robot {r}: goal node {g.node} not reached in time at "
                                         f"t={self.t}: resent"))
                continue
            self.counts.dropped_goals += 1
            self._event(r, "dropped_goal", node=s.goal.node)
            node, dist = nearest_node(self.map, *s.xy)
            self.log.append(("warn", f"robot {r}: goal node {s.goal.node} not reached after a resend "
                                     f"at t={self.t}: dropped; it decides again from node {node}"))
            if s.status == APPROACH and dist > self.radius:
                self._approach(r, now)  # still not at any node: try the nearest one again
            else:
                self._join(r, node)

    def _expected(self, r: int, g: Goal) -> float:
        """Expected seconds to reach goal g from where robot r is now: its edge's length in steps
        for a move, the distance at the map's pace for an approach."""
        s = self.robots[r]
        if s.status == ACTIVE and s.target >= 0:
            return self.map.travel_time(s.node, s.target) * self.clock.step_duration
        return math.dist(s.xy, (g.x, g.y)) / self.map_speed

    def take_log(self) -> list[tuple[str, str]]:
        out, self.log = self.log, []
        return out

    def take_goals(self) -> list[Goal]:
        out, self.outbox = self.outbox, []
        return out

    def results(self) -> dict:
        """The fleet's part of the results file."""
        out = {**self.counts.as_dict(), "decisions": self.decisions, "events": list(self.events)}
        if self.visits is not None:
            out["visits"] = [list(v) for v in self.visits]
        return out

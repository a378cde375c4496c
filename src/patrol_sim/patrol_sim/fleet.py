"""The fleet: patrol bookkeeping for robots that drive themselves (no rclpy; `fleet_node` is its
ROS adapter).

Real robots, or robots simulated by Gazebo and Nav2, move in continuous time and say where they
are; the stack's policies, coordinator and metrics count in integer steps. `Fleet` joins the two:

- **Time**: a `StepClock` cuts the ROS clock (seconds, wall or simulated) into steps of
  `step_duration` s from the run's start; step t covers ((t−1)·d, t·d].
- **Arrival**: a robot whose pose comes within `arrival_radius` metres of its target has visited
  it, in the step t its pose arrived in (or, if step t was published already, the next one).
  Until the boundary of that step the robot stays travelling in the observation (its goal no
  longer times out); at the boundary (`tick`) its visit is recorded, through `IdlenessTracker`,
  the one metrics implementation, and it decides in that step's round, seeing the visit
  (DESIGN.md §4). `take_round` gives at most one round per step.
- **Start**: once every robot has a first pose, each gets a distinct start node
  (`distinct_nearest_nodes`); a robot farther than `arrival_radius` from it is sent there first,
  and the run starts (t = 0, every robot deciding) once every robot is at its start node.
- **End**: at T (or `stop`) the fleet stops counting: later poses move nothing and count no
  arrival, and no fault is looked for or goal sent.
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


def distinct_nearest_nodes(patrol_map: PatrolMap, xy: list[tuple[float, float]]) -> list[int]:
    """A distinct patrol node for each robot r at xy[r]: the closest (robot, node) pair first,
    then the closest pair among the robots and nodes left, and so on (ties: lower robot id, then
    lower patrol index). A robot standing at a node keeps it; one whose nearest node a robot
    closer to it took gets the nearest node left. Needs len(xy) <= the patrol nodes (check_team)."""
    d = np.hypot(patrol_map.coords[None, :, 0] - np.array([p[0] for p in xy])[:, None],
                 patrol_map.coords[None, :, 1] - np.array([p[1] for p in xy])[:, None])
    out = [-1] * len(xy)
    taken: set[int] = set()
    # a stable sort of the row-major pairs keeps the (robot, node) order among equal distances
    for flat in np.argsort(d, axis=None, kind="stable"):
        r, k = divmod(int(flat), patrol_map.num_patrol)
        if out[r] < 0 and k not in taken:
            out[r] = k
            taken.add(k)
    return out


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
    arrival_step: int = -1     # an arrival seen, applied at this step's boundary; -1 = none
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
        self._round_t = -1                           # the last step that had its round (or none)
        self.stopped = False
        # metres per second at the map's pace (edge length in steps = travel time): the
        # expected time of a goal that follows no action edge
        euclid = sum(math.dist(patrol_map.nodes[u].xy, patrol_map.nodes[v].xy) for u, v, _ in patrol_map.edges)
        self.map_speed = euclid / (sum(w for _, _, w in patrol_map.edges) * step_duration) or 1.0

    # -- state -----------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """The run is over (T reached, or `stop`): nothing more is counted."""
        return self.stopped or (self.started and self.steps > 0 and self.t >= self.steps)

    def stop(self) -> None:
        """The run ends here (e.g. SIGINT): the counts and events stay as they are."""
        self.stopped = True

    def deciding(self) -> list[int]:
        return [r for r, s in enumerate(self.robots) if s.status == ACTIVE and s.target < 0]

    def absent(self) -> list[int]:
        return [r for r, s in enumerate(self.robots) if s.status != ACTIVE]

    def missing_at_start(self) -> list[str]:
        """What keeps the run from starting: robots without a pose (a robot with one waits for
        them, to get its start node), or not at their node yet."""
        out = []
        for r, s in enumerate(self.robots):
            if s.status == WAITING and not math.isfinite(s.xy[0]):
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

    def take_round(self) -> Snapshot | None:
        """The decision round of the current step, at most one per step: its snapshot when robots
        are deciding, else None. The first call in a step settles it: a robot free to decide later
        in the step (a dropped goal, say) waits for the next step's round."""
        if self.done or self._round_t == self.t:
            return None
        self._round_t = self.t
        return self.snapshot() if self.deciding() else None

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

    def _approach(self, r: int, now: float, node: int | None = None) -> None:
        """Send robot r to patrol node `node` (default: its nearest); it is out of the team until
        it is there."""
        s = self.robots[r]
        x, y = s.xy
        if node is None:
            node, _ = nearest_node(self.map, x, y)
        s.status, s.node, s.target = APPROACH, node, -1
        nx, ny = self.map.coords[node]
        yaw = math.atan2(ny - y, nx - x)
        self._send(r, Goal(r, node, float(nx), float(ny), yaw, "approach"),
                   math.dist(s.xy, (nx, ny)) / self.map_speed, now)

    def _go_to(self, r: int, node: int, now: float) -> None:
        """Robot r joins at patrol node `node`, sent there first when farther than arrival_radius."""
        if math.dist(self.robots[r].xy, self.map.coords[node]) > self.radius:
            self._approach(r, now, node)
        else:
            self._join(r, node)

    def _join(self, r: int, node: int) -> None:
        s = self.robots[r]
        s.status, s.node, s.target, s.goal, s.deadline = ACTIVE, node, -1, None, math.inf
        s.arrival_step = -1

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
        if not self.done:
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
        if self.done or s.arrival_step >= 0:
            return  # after the run, or arrived and waiting for its step's boundary: only the pose
        if s.status == WAITING:
            self._place_team(now)
            return
        if s.status == LOST:
            # before the run a robot keeps its start node (start nodes stay distinct)
            node = s.node if not self.started else nearest_node(self.map, x, y)[0]
            self.counts.rejoined += 1
            self._event(r, "rejoined", node=node)
            self.log.append(("info", f"robot {r}: poses are back at t={self.t}; it rejoins at "
                                     f"node {node} ({math.dist(s.xy, self.map.coords[node]):.2f} m away)"))
            self._go_to(r, node, now)
            return
        if s.status == APPROACH:
            if math.dist(s.xy, self.map.coords[s.node]) <= self.radius:
                if self.started:  # a real arrival during the run: a visit
                    self._arrive(r, s.node, now)
                else:
                    self._join(r, s.node)
            return
        if s.target >= 0 and math.dist(s.xy, self.map.coords[s.target]) <= self.radius:
            self._arrive(r, s.target, now)

    def _place_team(self, now: float) -> None:
        """Once every robot has a first pose: each goes to its distinct start node."""
        if any(not math.isfinite(s.xy[0]) for s in self.robots):
            return
        for r, node in enumerate(distinct_nearest_nodes(self.map, [s.xy for s in self.robots])):
            self._go_to(r, node, now)

    def _arrive(self, r: int, v: int, now: float) -> None:
        """Robot r reached node v: the visit of the step its pose came in, applied (and the robot
        deciding) at that step's boundary; until then it keeps its standing and its goal no longer
        times out. An arrival in a step after T is not one."""
        step = max(self.t + 1, math.ceil((now - self.clock.t0) / self.clock.step_duration - 1e-9))
        if 0 < self.steps < step:
            return
        s = self.robots[r]
        s.arrival_step, s.goal, s.deadline = step, None, math.inf
        self._arrived.append((step, r, v))

    def start(self, now: float) -> list[int]:
        """t = 0: every robot is at its start node and decides. -> the start nodes."""
        self.clock.start(now)
        self.started = True
        self.start_nodes = [s.node for s in self.robots]
        self._arrived.clear()
        self._round_t = -1
        return self.start_nodes

    # -- time ------------------------------------------------------------------------------------
    def tick(self, now: float) -> list[tuple[int, list[int]]]:
        """Advance to `now`: the steps passed since the last tick, each as (t, idleness per patrol
        node) with its arrivals applied (their robots deciding from then on); then lost robots and
        overdue goals. Before the start only the faults are handled; after the end, nothing."""
        if self.done:
            return []
        out = []
        if self.started:
            target = self.clock.step_at(now)
            if self.steps > 0:
                target = min(target, self.steps)
            while self.t < target:
                self.t += 1
                self._apply_arrivals()
                out.append((self.t, (self.t - self.tracker.last_visit).tolist()))
        if not self.done:
            self._faults(now)
        return out

    def _apply_arrivals(self) -> None:
        """Step self.t's boundary: its arrivals are visits, and their robots now decide."""
        now_due = [a for a in self._arrived if a[0] <= self.t]
        self._arrived = [a for a in self._arrived if a[0] > self.t]
        for step, r, v in sorted(now_due):
            self.counts.arrivals += 1
            if self.tracker.visit(v, self.t):
                self.visit_counts[v] += 1
            if self.visits is not None:
                self.visits.append([self.t, r, v])
            if self.robots[r].arrival_step == step:  # (not lost since)
                self._join(r, v)

    def lose(self, r: int, why: str) -> None:
        """Robot r leaves the team until its next pose (the adapter's word: e.g. its on-motion
        pose publisher left the ROS graph). Nothing happens to a robot without a pose yet or
        lost already."""
        s = self.robots[r]
        if s.status in (WAITING, LOST) or self.done:
            return
        s.status, s.target, s.goal, s.deadline = LOST, -1, None, math.inf
        s.arrival_step = -1  # an arrival it made stays a visit; it decides when it rejoins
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
            dropped = f"robot {r}: goal node {s.goal.node} not reached after a resend at t={self.t}: dropped"
            if not self.started:  # its start node again: start nodes stay distinct
                self.log.append(("warn", f"{dropped}; it is sent to its start node {s.node} again"))
                self._approach(r, now, s.node)
                continue
            node, dist = nearest_node(self.map, *s.xy)
            self.log.append(("warn", f"{dropped}; it decides again from node {node}"))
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

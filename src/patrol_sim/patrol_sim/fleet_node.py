"""fleet_node: takes sim_node's place for robots that drive themselves (Nav2, or `fake_robots`).

The coordinator, policy and metrics nodes see the same protocol as with sim_node (RunHost): the
run description on /patrol/map, decision rounds on /patrol/round answered on
/patrol/joint_action, one /patrol/idleness per step, `end` on /patrol/sim_status. The patrol
logic is `patrol_sim.fleet.Fleet`; this node only moves messages:

- goals out: each decision as a geometry_msgs/PoseStamped on `<ns_i>/<goal_topic>` (default
  /robot_<i>/goal_pose, the topic Nav2's BT navigator takes), frame `frame_id`, at the target
  node, facing along the corridor's last segment;
- goals reach a navigator that reads them volatile (Nav2's bt_navigator: a goal published before
  its reader matched is lost): the run starts only once every robot's goal topic has a matched
  reader, a goal for a robot whose topic has none is held until it has one, and a goal lost all
  the same is resent by the goal time-out;
- poses in: `<ns_i>/<pose_topic>` (default /robot_<i>/amcl_pose), PoseWithCovarianceStamped,
  Odometry or PoseStamped (`pose_type`), on two readers per robot (qos.POSE_STREAM matches every
  publisher; qos.POSE_LATCHED gets the latched pose of a robot AMCL localised before this node
  started); poses in another frame, with NaN / infinite values, or from a robot outside the team
  (found by a scan of the ROS graph) are dropped and counted;
- time: the node's ROS clock (`use_sim_time:=true` follows /clock) cut into steps of
  `step_duration`; it does not publish /clock itself.

`pose_source` says what silence means (`patrol_sim.fleet`): with a continuous source a robot
silent for `pose_timeout` is lost; an on-motion (AMCL-like) robot is lost only when no pose
publisher of it is left in the ROS graph, and otherwise stays at its last pose.

Run: it waits for every robot's first pose (with use_sim_time, poses heard before the first
/clock are kept and placed when it starts), gives each robot a distinct start node (the nearest
free one: `patrol_sim.fleet.distinct_nearest_nodes`; it drives there first when farther than
`arrival_radius`), then publishes the run description, waits for the other nodes, and starts
t = 0. Each step's decision round goes out at the step's boundary, with the robots whose
arrivals that boundary applied. With `duration` > 0 the run ends at T = round(duration / step_duration)
steps; the end status carries the fleet's counts, which the metrics node writes to the results
file under "fleet".
"""

from __future__ import annotations

import math
import re
import secrets
import time
from collections import deque

from geometry_msgs.msg import PoseArray, PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidNamespaceException, InvalidTopicNameException
from rclpy.node import Node
from rclpy.validate_full_topic_name import validate_full_topic_name
from rclpy.validate_namespace import validate_namespace
from std_msgs.msg import Float32MultiArray
from visualization_msgs.msg import MarkerArray

from patrol_msgs_py import names
from patrol_msgs_py.protocol import FLOAT32_EXACT, RunInfo, SimStatus, map_document, team_of
from patrol_msgs_py.ros import qos
from patrol_msgs_py.ros.codecs import MarkerBuilder, idleness_msg, pose, poses_msg
from patrol_msgs_py.ros.runtime import ConfigError, DropLog, ParamSpec, declare_parameters, main_entry
from patrol_sim.fleet import LOST, POSE_SOURCES, POSE_TYPES, WAITING, Fleet, Goal, pose_problem
from patrol_sim.maps import MapError, check_team, load_map
from patrol_sim.run_host import RunHost


def _positive(v):
    return None if v > 0 else "must be > 0"


def _rcl_name_problem(validate, name: str) -> str | None:
    """rclpy's own check of a ROS name, the one create_publisher makes: None when `name` is
    valid, else its reason in a few words ("must not contain repeated '/'")."""
    try:
        validate(name)
    except (InvalidTopicNameException, InvalidNamespaceException) as exc:
        first = str(exc).splitlines()[0].rstrip(":")
        return re.sub(r"^Invalid (topic name|namespace): (topic name|namespace) ", "", first)
    return None


def check_namespace_pattern(v: str) -> str | None:
    if v.count("{i}") != 1 or re.sub(r"\{i\}", "0", v).count("{") or re.sub(r"\{i\}", "0", v).count("}"):
        return "must contain '{i}' exactly once (and no other braces)"
    ns = v.replace("{i}", "0")
    problem = _rcl_name_problem(validate_namespace, "/" + ns.strip("/")) if ns.strip("/") else "is empty"
    if problem:
        return f"is not a ROS namespace once '{{i}}' is filled in ({problem})"
    return None


def check_topic(v: str) -> str | None:
    """A topic name relative to a robot's namespace, valid for rcl once put in one."""
    if not v or v[0] in "/~" or "{" in v:
        return "must be a relative ROS topic name"
    problem = _rcl_name_problem(validate_full_topic_name, topic_in("/robot_0", v))
    return f"must be a relative ROS topic name ({problem})" if problem else None


def topic_in(namespace: str, name: str) -> str:
    """The absolute name of topic `name` in `namespace`."""
    return f"/{namespace.strip('/')}/{name}"


# How robot i's topics are named: shared with fake_robots, which answers on the same topics.
ROBOT_TOPIC_PARAMS = [
    ParamSpec("namespace_pattern", "string", "/robot_{i}",
              "robot namespace; {i} is the robot's number (Nav2's multi-robot examples: /robot{i})",
              check_namespace_pattern),
    ParamSpec("namespace_first", "int", 0, "the number {i} of robot 0 (1 for robot1, robot2, ...)",
              lambda v: None if v >= 0 else "must be >= 0"),
    ParamSpec("goal_topic", "string", "goal_pose", "goal topic in each robot's namespace", check_topic),
    ParamSpec("pose_topic", "string", "amcl_pose", "pose topic in each robot's namespace", check_topic),
    ParamSpec("pose_type", "string", "PoseWithCovarianceStamped", f"one of {', '.join(POSE_TYPES)}",
              lambda v: None if v in POSE_TYPES else f"must be one of {', '.join(POSE_TYPES)}"),
    ParamSpec("frame_id", "string", "", "frame of goals and poses; empty = the map's frame_id"),
]


def robot_namespaces(p: dict, robots: int) -> list[str]:
    """Robot i's namespace from the ROBOT_TOPIC_PARAMS values."""
    return [p["namespace_pattern"].format(i=r + p["namespace_first"]) for r in range(robots)]


PARAMS = [
    ParamSpec("map", "string", "grid", "bundled map name or a .yaml/.graph path (coordinates in metres)",
              lambda v: None if v.strip() else "must not be empty"),
    ParamSpec("robots", "int", 3, "team size N", lambda v: None if v >= 1 else "must be at least 1"),
    ParamSpec("seed", "int", 0, "run seed (decision order and policy streams derive from it)",
              lambda v: None if v >= 0 else "must be >= 0"),
    ParamSpec("duration", "double", 0.0, "run length in seconds of the ROS clock; 0 = until stopped",
              lambda v: None if v >= 0 else "must be >= 0"),
    ParamSpec("step_duration", "double", 1.0, "seconds per step (idleness, observations, metrics)",
              _positive),
    ParamSpec("arrival_radius", "double", 0.5, "metres: a robot this close to its target has visited it",
              _positive),
    ParamSpec("pose_timeout", "double", 2.0,
              "seconds without a pose before a robot with a continuous pose source counts as lost",
              _positive),
    ParamSpec("pose_source", "string", "auto",
              "continuous (poses all the time: silence for pose_timeout = lost), on_motion (AMCL: "
              "poses only on motion, silence is no fault) or auto (on_motion for a robot whose "
              "poses come latched, as AMCL's do; else continuous)",
              lambda v: None if v in POSE_SOURCES else f"must be one of {', '.join(POSE_SOURCES)}"),
    ParamSpec("goal_timeout_factor", "double", 3.0,
              "a goal is resent (then dropped) after this many times its edge's expected travel time",
              lambda v: None if v >= 1 else "must be >= 1"),
    ParamSpec("goal_timeout_min", "double", 2.0, "seconds: the shortest time a goal is given",
              lambda v: None if v >= 0 else "must be >= 0"),
    *ROBOT_TOPIC_PARAMS,
    ParamSpec("wait_for_metrics", "bool", True,
              "do not start before a metrics node is ready (so it sees every step)"),
    ParamSpec("trace", "bool", False, "list every visit [t, robot, node] in the fleet results"),
    ParamSpec("viz_rate", "double", 10.0,
              "max wall-clock rate of /patrol/robot_poses and /patrol/markers; 0 = every step",
              lambda v: None if v >= 0 else "must be >= 0"),
]

POSE_MSGS = {"PoseWithCovarianceStamped": PoseWithCovarianceStamped, "Odometry": Odometry,
             "PoseStamped": PoseStamped}
STREAM, LATCHED = 0, 1  # a robot's two pose readers (qos.POSE_STREAM, qos.POSE_LATCHED)
RECENT = 16  # poses per reader remembered to drop the copy the other reader also heard
GRAPH_SCAN_S = 2.0  # how often the ROS graph is searched for pose topics of robots outside the team


def pose_values(msg, pose_type: str):
    """-> (frame_id, x, y, every number of the pose) of a pose message."""
    p = msg.pose if pose_type == "PoseStamped" else msg.pose.pose
    values = (p.position.x, p.position.y, p.position.z,
              p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
    return msg.header.frame_id, p.position.x, p.position.y, values


class FleetNode(Node):
    def __init__(self):
        super().__init__(names.FLEET_NODE, allow_undeclared_parameters=True,
                         automatically_declare_parameters_from_overrides=True)
        p = declare_parameters(self, PARAMS)
        steps = round(p["duration"] / p["step_duration"]) if p["duration"] > 0 else 0
        if p["duration"] > 0 and not 1 <= steps <= FLOAT32_EXACT:
            raise ConfigError(f"parameter 'duration': {p['duration']:g} s is {steps} steps of "
                              f"{p['step_duration']:g} s; must be 1..{FLOAT32_EXACT}")
        try:
            self.map = load_map(p["map"])
            check_team(self.map, p["robots"])
        except MapError as exc:
            raise ConfigError(str(exc)) from None
        self.p = p
        self.n = p["robots"]
        self.exit_code = None
        self.session = secrets.token_hex(8)
        self.frame = p["frame_id"] or self.map.frame_id
        self.fleet = Fleet(self.map, self.n, p["step_duration"], steps, p["arrival_radius"],
                           p["pose_timeout"], p["goal_timeout_factor"], p["goal_timeout_min"],
                           trace=p["trace"], pose_source=p["pose_source"])
        self.drop = DropLog(self.get_logger())
        self.host = RunHost(self, self.session, team_of(self.map, self.n), self.drop,
                            p["wait_for_metrics"], self._check_action, self._on_decisions,
                            self._maybe_start)
        self.pub_idleness = self.create_publisher(Float32MultiArray, names.IDLENESS, qos.STEP_STREAM)
        self.pub_poses = self.create_publisher(PoseArray, names.ROBOT_POSES, qos.FINAL_STATE)
        self.pub_markers = self.create_publisher(MarkerArray, names.MARKERS, qos.FINAL_STATE)
        self.markers = MarkerBuilder(self.map, self.n)
        self.namespaces = robot_namespaces(p, self.n)
        # goals: written latched, which helps a transient-local reader that matches late; Nav2's
        # bt_navigator reads volatile and gets only goals written after it matched, so goals are
        # held until the robot's goal topic has a reader (`_flush`), the run starts only when
        # every robot's has one, and the goal time-out resends a goal lost all the same
        self.pub_goal = [self.create_publisher(PoseStamped, topic_in(ns, p["goal_topic"]), qos.LATCHED)
                         for ns in self.namespaces]
        self._held: dict[int, Goal] = {}  # robot -> its goal waiting for a goal reader
        # poses: two readers per robot, see qos.POSE_STREAM. The latched one does not match a
        # volatile publisher (the stand-ins' continuous poses, odometry): expected, so rclpy's
        # "incompatible QoS" warning is silenced for it. With pose_source continuous there is
        # no latched reader (a volatile publisher then logs no incompatibility either).
        pose_msg = POSE_MSGS[p["pose_type"]]
        quiet = SubscriptionEventCallbacks(incompatible_qos=lambda _event: None)
        self.pose_subs: list[list] = []
        for r, ns in enumerate(self.namespaces):
            topic = topic_in(ns, p["pose_topic"])
            subs = [self.create_subscription(pose_msg, topic, lambda m, r=r: self._on_pose(r, m, STREAM),
                                             qos.POSE_STREAM)]
            if p["pose_source"] != "continuous":
                subs.append(self.create_subscription(
                    pose_msg, topic, lambda m, r=r: self._on_pose(r, m, LATCHED), qos.POSE_LATCHED,
                    event_callbacks=quiet))
            self.pose_subs.append(subs)
        self._recent = [(deque(maxlen=RECENT), deque(maxlen=RECENT)) for _ in range(self.n)]
        # robot -> (x, y, latched) of its latest pose heard before the first /clock (use_sim_time):
        # placed when the clock starts, since AMCL's latched pose comes only once
        self._unplaced: dict[int, tuple[float, float, bool]] = {}
        mark = "QQrobotQQ"  # letters only: re.escape leaves it as it is
        self._pose_topic_re = re.compile(re.escape(
            topic_in(p["namespace_pattern"].format(i=mark), p["pose_topic"])).replace(mark, r"(\d+)"))
        self._outsiders: dict[str, object] = {}
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        # a tick publishes the steps passed: ten per step (at most 20 per second, at least 200),
        # so that a step is out, and its round sent, soon after its boundary
        self.create_timer(min(0.05, max(0.005, p["step_duration"] / 10)), self._tick, clock=self.steady)
        self.create_timer(0.1, self._watchdog, clock=self.steady)
        self.create_timer(GRAPH_SCAN_S, self._scan_graph, clock=self.steady)
        self.run_published = False
        self.wall_start = self.wall_end = 0.0
        self.end_reason = ""
        self._last_viz = -math.inf
        self._viz_period = 1.0 / p["viz_rate"] if p["viz_rate"] > 0 else 0.0
        self.get_logger().info(
            f"map {self.map.name} ({self.map.num_patrol} patrol nodes, frame {self.frame}), "
            f"{self.n} robots at {self.namespaces[0]}..{self.namespaces[-1]}, "
            f"T = {steps or 'unbounded'} steps of {p['step_duration']:g} s; goals on "
            f"{topic_in(self.namespaces[0], p['goal_topic'])}, poses ({p['pose_type']}, source "
            f"{p['pose_source']}) on "
            f"{topic_in(self.namespaces[0], p['pose_topic'])}; waiting for every robot's pose")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    @property
    def state(self) -> str:
        return self.host.state

    # -- poses ---------------------------------------------------------------------------------
    def _on_pose(self, r: int, msg, reader: int = STREAM):
        frame, x, y, values = pose_values(msg, self.p["pose_type"])
        # a latched publisher (AMCL) matches both readers: take each pose once
        stamp = msg.header.stamp
        key = (frame, stamp.sec, stamp.nanosec, *(float(v).hex() for v in values))
        other = self._recent[r][1 - reader]
        if key in other:
            other.remove(key)
            if reader == LATCHED:
                self.fleet.latched(r)
                self._flush()
            return
        self._recent[r][reader].append(key)
        problem = pose_problem(frame, self.frame, values)
        if problem:
            self.fleet.drop_pose(problem)
            detail = f"frame '{frame}', expected '{self.frame}'" if problem == "wrong_frame" else \
                "a value is NaN or infinite"
            self.drop(topic_in(self.namespaces[r], self.p["pose_topic"]), f"robot {r}: {detail}")
            return
        now = self._now()
        if now == 0.0:  # use_sim_time before the first /clock: no time to put it at yet
            self._unplaced[r] = (x, y, reader == LATCHED)
            return
        self._unplaced.pop(r, None)  # a newer pose than one heard before the clock started
        self.fleet.pose(r, x, y, now, latched=reader == LATCHED)
        self._flush()

    def _place_unplaced(self, now: float):
        """The poses heard before the first /clock, at the clock's first time."""
        for r, (x, y, latched) in sorted(self._unplaced.items()):
            self.fleet.pose(r, x, y, now, latched=latched)
        self._unplaced.clear()

    def _scan_graph(self):
        """Poses of robots outside the team (e.g. /robot_5/amcl_pose with 3 robots) are dropped
        and counted: subscribe to each such topic found in the graph."""
        for topic, _types in self.get_topic_names_and_types():
            m = self._pose_topic_re.fullmatch(topic)
            if m is None or topic in self._outsiders:
                continue
            r = int(m[1]) - self.p["namespace_first"]
            if 0 <= r < self.n:
                continue
            self.get_logger().warning(f"{topic}: a robot outside the team of {self.n}; its poses are dropped")
            self._outsiders[topic] = self.create_subscription(
                POSE_MSGS[self.p["pose_type"]], topic, lambda m, t=topic: self._on_outsider(t), qos.POSE_STREAM)

    def _on_outsider(self, topic: str):
        self.fleet.drop_pose("unknown_robot")
        self.drop(topic, f"unknown robot (team of {self.n})")

    # -- goals and log -------------------------------------------------------------------------
    def _flush(self):
        for level, text in self.fleet.take_log():
            if level == "warn":  # (rclpy wants one severity per call site)
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
        for g in self.fleet.take_goals():
            if g.robot not in self._held and self.pub_goal[g.robot].get_subscription_count() == 0:
                self.get_logger().info(
                    f"robot {g.robot}: no reader on {self.pub_goal[g.robot].topic_name} yet; its goal "
                    f"(node {g.node}) waits for one")
            self._held[g.robot] = g  # a newer goal replaces one still waiting
        stamp = None
        for r in list(self._held):
            if self.pub_goal[r].get_subscription_count() == 0:
                continue
            g = self._held.pop(r)
            stamp = stamp or self.get_clock().now().to_msg()
            msg = PoseStamped()
            msg.header.frame_id, msg.header.stamp = self.frame, stamp
            msg.pose = pose(g.x, g.y, g.yaw)
            self.pub_goal[r].publish(msg)

    def _unmatched_goal_topics(self) -> list[str]:
        return [f"robot {r}: a reader on {pub.topic_name}" for r, pub in enumerate(self.pub_goal)
                if pub.get_subscription_count() == 0]

    def _check_pose_publishers(self):
        """An on-motion robot is silent when it stands still; it is lost when no publisher of its
        poses is left (its localisation stopped, or its machine left the network). Not after the
        run: the robots' nodes stopping then is no fault."""
        if self.state == "ended":
            return
        for r, s in enumerate(self.fleet.robots):
            if s.on_motion and s.status not in (WAITING, LOST) and \
                    max(sub.get_publisher_count() for sub in self.pose_subs[r]) == 0:
                self.fleet.lose(r, "no publisher of its poses is left in the ROS graph")

    # -- run -----------------------------------------------------------------------------------
    def _missing(self) -> list[str]:
        if self.get_clock().now().nanoseconds == 0:
            return ["a first /clock message (use_sim_time)"]
        waiting = self.fleet.missing_at_start() + self._unmatched_goal_topics()
        return waiting if waiting else self.host.missing(self.pub_idleness)

    def _maybe_start(self):
        if self.state != "waiting" or self.get_clock().now().nanoseconds == 0:
            return  # ROS time 0: the simulated clock has not started (the run's t = 0 needs it)
        if not self.run_published:
            if self.fleet.missing_at_start() or self._unmatched_goal_topics():
                return
            self.run_published = True
            nodes = [s.node for s in self.fleet.robots]
            steps, d = self.fleet.steps, self.p["step_duration"]
            self.host.publish_run(RunInfo(self.session, map_document(self.map), self.n, self.p["seed"],
                                          steps, nodes, 1.0 / d, d))
            self.get_logger().info(f"every robot is at its start node {nodes}; session {self.session}: "
                                   "waiting for the coordinator, policy and metrics nodes")
        if self._unmatched_goal_topics() or self.host.missing(self.pub_idleness):
            return
        self.host.state = "running"
        self.wall_start = time.perf_counter()
        start = self.fleet.start(self._now())
        self.get_logger().info(f"all nodes ready: starting the run at start nodes {start}")
        self.pub_idleness.publish(idleness_msg(0, [0] * self.map.num_patrol))
        self._publish_viz(force=True)
        self._next_round()

    def _next_round(self):
        """The current step's round (one per step, at its boundary; one that a still unanswered
        round held back goes out with that round's answer)."""
        if self.state == "running" and self.host.pending is None:
            snapshot = self.fleet.take_round()
            if snapshot is not None:
                self.host.send_round(snapshot)

    def _check_action(self, robot: int, target: int) -> str | None:
        node = self.host.pending.robot_node[robot]
        return None if self.map.is_neighbour(node, target) else \
            f"robot {robot}: node {target} is not a neighbour of node {node}"

    def _on_decisions(self, action):
        now = self._now()
        for r, g in action.actions:
            why = self.fleet.assign(r, g, now)
            if why:
                self.get_logger().info(f"decision of round {action.round} not applied: {why}")
        self._flush()
        self.host.publish_status(SimStatus(self.session, "running", self.fleet.t, self.fleet.decisions))
        self._next_round()

    def _tick(self):
        now = self._now()
        if now == 0.0:
            return  # use_sim_time before the first /clock
        self._place_unplaced(now)
        self._check_pose_publishers()
        steps = self.fleet.tick(now)
        for t, idle in steps:
            self.pub_idleness.publish(idleness_msg(t, idle))
        if steps:
            self._publish_viz(force=self.fleet.done)
        self._flush()
        if self.state == "running":
            if self.fleet.done:
                self._end("finished")
            else:
                self._next_round()

    def _publish_viz(self, force: bool = False):
        now = time.perf_counter()
        if not force and now - self._last_viz < self._viz_period:
            return
        self._last_viz = now
        # the ROS clock's now, where sim_node stamps its sim time: these are poses of the world
        # at this moment, which tf2 and RViz look up at their stamp in any fixed frame
        stamp = self.get_clock().now().to_msg()
        poses = [(s.xy[0], s.xy[1], 0.0) if math.isfinite(s.xy[0]) else (0.0, 0.0, 0.0)
                 for s in self.fleet.robots]  # before its first pose a robot shows at the origin
        self.pub_poses.publish(poses_msg(poses, self.frame, stamp))
        idle = (self.fleet.t - self.fleet.tracker.last_visit).tolist()
        self.pub_markers.publish(self.markers.build(idle, poses, stamp))

    # -- end -----------------------------------------------------------------------------------
    def _end_status(self) -> SimStatus:
        stats = self.host.timing_stats(self.fleet.t, self.wall_end - self.wall_start, lockstep=False)
        stats["fleet"] = self.fleet.results()
        return SimStatus(self.session, "end", self.fleet.t, self.fleet.decisions, self.end_reason, stats)

    def _end(self, reason: str):
        if self.state == "ended":
            return
        self.host.state = "ended"
        self.host.pending = None
        self.fleet.stop()  # the counts of the end status are final (it is repeated every second)
        self.end_reason = reason
        self.wall_end = time.perf_counter()
        self.host.publish_status(self._end_status())
        c = self.fleet.counts
        self.get_logger().info(
            f"run {reason} at t={self.fleet.t}: {self.fleet.decisions} decisions; fleet: "
            f"{c.goals_sent} goals sent, {c.arrivals} arrivals, {c.resends} resent, "
            f"{c.dropped_goals} dropped, {c.lost} lost, {c.rejoined} rejoined, dropped poses "
            + ", ".join(f"{k} {v}" for k, v in c.dropped_poses.items()))

    def _watchdog(self):
        self.host.watchdog(self._maybe_start, self._missing, self._end_status)

    def stop(self, reason: str):
        self.host.stop(self._end)


def main():
    main_entry(FleetNode, names.FLEET_NODE)


if __name__ == "__main__":
    main()

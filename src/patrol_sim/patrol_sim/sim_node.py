"""sim_node: owns the engine, steps time, publishes the state, applies the joint actions.

Protocol (names in patrol_msgs_py.names, payloads in patrol_msgs_py.protocol):

1. At start-up it publishes the run description with the map on /patrol/map (transient local)
   and waits until the coordinator, every robot's policy node and (unless wait_for_metrics is
   false) the metrics node have announced themselves on /patrol/ready for this run, so nodes may
   start in any order.
2. Whenever robots are at a node without a decision it publishes a round on /patrol/round (the
   round-start snapshot, exactly `Engine.observation()`) and waits for that round's
   /patrol/joint_action, which it validates and applies in buffer order.
3. `rate: 0` (lockstep): after applying a round it jumps to the next arrival (`Engine.advance`)
   and publishes /patrol/idleness and /clock for every step in between, so a run is the offline
   run, step for step. `rate > 0`: a timer steps once per 1/rate s; a robot whose decision is
   late waits at its node.
4. At T (no decision round at T, as offline) it publishes `end` on /patrol/sim_status with the
   decision count and wall-clock timings, and repeats it every second until stopped.
"""

from __future__ import annotations

import math
import secrets
import time

from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float32MultiArray, String
from visualization_msgs.msg import MarkerArray

from patrol_msgs_py import names
from patrol_msgs_py.protocol import (FLOAT32_EXACT, JointAction, Ready, RoundRequest, RunInfo, SimStatus, Snapshot,
                                     WireError, map_document, team_of)
from patrol_msgs_py.ros import qos
from patrol_msgs_py.ros.codecs import (MarkerBuilder, clock_msg, decode_protocol, encode_protocol,
                                       idleness_msg, poses_msg, sim_time)
from patrol_msgs_py.ros.runtime import ConfigError, DropLog, ParamSpec, declare_parameters, main_entry
from patrol_sim.engine import Engine, EngineError, check_start_nodes
from patrol_sim.maps import MapError, check_team, load_map

PARAMS = [
    ParamSpec("map", "string", "grid", "bundled map name or a .yaml/.graph path",
              lambda v: None if v.strip() else "must not be empty"),
    ParamSpec("robots", "int", 3, "team size N", lambda v: None if v >= 1 else "must be at least 1"),
    ParamSpec("steps", "int", 5000, "horizon T in steps; 0 = run until stopped",
              lambda v: None if 0 <= v <= FLOAT32_EXACT else
              f"must be in 0..{FLOAT32_EXACT} (idleness travels as float32)"),
    ParamSpec("seed", "int", 0, "run seed (start nodes; policies and order derive from it)"),
    ParamSpec("rate", "double", 0.0, "steps per second; 0 = lockstep (as fast as decisions come)",
              lambda v: None if v >= 0 else "must be >= 0"),
    ParamSpec("start_nodes", "int_array", None, "start patrol indices per robot; empty = drawn from seed"),
    ParamSpec("step_duration", "double", 1.0, "seconds of sim time per step (/clock, stamps)",
              lambda v: None if v > 0 else "must be > 0"),
    ParamSpec("wait_for_metrics", "bool", True,
              "do not start before a metrics node is ready (so it sees every step)"),
    ParamSpec("viz_rate", "double", 10.0,
              "max wall-clock rate of /patrol/markers (and of /patrol/robot_poses in lockstep); 0 = every step",
              lambda v: None if v >= 0 else "must be >= 0"),
]

RESEND_AFTER_S = 1.0   # resend an unanswered round (discovery races, a restarted coordinator)
WARN_AFTER_S = 5.0     # then say what we are waiting for


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in [0, 100])."""
    if not values:
        return float("nan")
    s = sorted(values)
    k = max(0, min(len(s) - 1, math.ceil(q / 100.0 * len(s)) - 1))
    return s[k]


class EdgeGeometry:
    """Positions along action edges: the corridor polyline, by steps travelled."""

    def __init__(self, patrol_map):
        lengths = {frozenset((u, v)): w for u, v, w in patrol_map.edges}
        self.xy = [tuple(map(float, xy)) for xy in patrol_map.coords]
        self.paths = {}
        for key, e in patrol_map.action_edges.items():
            pts = [patrol_map.nodes[n].xy for n in e.corridor]
            segs = [lengths[frozenset((a, b))] for a, b in zip(e.corridor, e.corridor[1:])]
            self.paths[key] = (pts, segs)

    def pose(self, node: int, target: int, remaining: int) -> tuple[float, float, float]:
        if target < 0:
            x, y = self.xy[node]
            return x, y, 0.0
        pts, segs = self.paths[(node, target)]
        d = max(0.0, float(sum(segs) - remaining))
        for (x0, y0), (x1, y1), w in zip(pts, pts[1:], segs):
            yaw = math.atan2(y1 - y0, x1 - x0)
            if d <= w:
                f = d / w
                return x0 + f * (x1 - x0), y0 + f * (y1 - y0), yaw
            d -= w
        x, y = pts[-1]
        return float(x), float(y), yaw


class SimNode(Node):
    def __init__(self):
        super().__init__(names.SIM_NODE, automatically_declare_parameters_from_overrides=True)
        p = declare_parameters(self, PARAMS)
        try:
            self.map = load_map(p["map"])
            check_team(self.map, p["robots"])
            start = check_start_nodes(self.map, p["robots"], p["start_nodes"]) if p["start_nodes"] else None
            self.engine = Engine(self.map, p["robots"], seed=p["seed"], steps=p["steps"],
                                 start_nodes=start)
        except (MapError, EngineError) as exc:
            raise ConfigError(str(exc)) from None
        self.p = p
        self.exit_code = None
        self.n = p["robots"]
        self.lockstep = p["rate"] == 0.0
        self.session = secrets.token_hex(8)
        self.team = team_of(self.map, self.n)
        self.geometry = EdgeGeometry(self.map)
        self.markers = MarkerBuilder(self.map, self.n)
        self.drop = DropLog(self.get_logger())

        self.pub_map = self.create_publisher(String, names.MAP, qos.LATCHED)
        self.pub_idleness = self.create_publisher(Float32MultiArray, names.IDLENESS, qos.STEP_STREAM)
        self.pub_poses = self.create_publisher(PoseArray, names.ROBOT_POSES, qos.LATEST)
        self.pub_markers = self.create_publisher(MarkerArray, names.MARKERS, qos.LATEST)
        self.pub_clock = self.create_publisher(Clock, names.CLOCK, qos.LATEST)
        self.pub_round = self.create_publisher(String, names.ROUND, qos.PROTOCOL)
        self.pub_status = self.create_publisher(String, names.SIM_STATUS, qos.STATUS)
        self.create_subscription(String, names.READY, self._on_ready, qos.LATCHED_READER)
        self.create_subscription(String, names.JOINT_ACTION, self._on_joint_action, qos.PROTOCOL)

        # run state
        self.state = "waiting"          # waiting -> running -> ended
        self.ready_coordinator = False
        self.ready_metrics = False
        self.ready_policies: set[int] = set()
        self.round = -1                 # id of the latest round sent
        self.pending: Snapshot | None = None  # that round's snapshot while unanswered
        self.round_text = ""
        self.round_sent = 0.0           # wall time of the last (re)send
        self.round_start = 0.0          # wall time the round was first sent
        self.latencies: list[float] = []
        self.wall_start = 0.0
        self.wall_end = 0.0
        self.end_reason = ""
        self._last_viz = -math.inf
        self._viz_period = 1.0 / p["viz_rate"] if p["viz_rate"] > 0 else 0.0
        self._last_wait_log = time.monotonic()

        info = RunInfo(self.session, map_document(self.map), self.n, p["seed"], p["steps"],
                       list(self.engine.start_nodes), p["rate"], p["step_duration"])
        self.pub_map.publish(encode_protocol(info))
        self.create_timer(0.1, self._watchdog)
        self.step_timer = None
        if not self.lockstep:
            self.step_timer = self.create_timer(1.0 / p["rate"], self._on_step_timer)
            self.step_timer.cancel()
        mode = "lockstep" if self.lockstep else f"{p['rate']:g} steps/s"
        self.get_logger().info(
            f"map {self.map.name} ({self.map.num_patrol} patrol nodes), {self.n} robots, "
            f"T = {p['steps'] or 'unbounded'}, seed {p['seed']}, {mode}, start nodes "
            f"{self.engine.start_nodes}; session {self.session}; waiting for coordinator, "
            f"{self.n} policy nodes{' and metrics' if p['wait_for_metrics'] else ''}")

    # -- readiness -----------------------------------------------------------------------------
    def _on_ready(self, msg):
        try:
            ready = decode_protocol(msg, Ready, self.team)
        except WireError as exc:
            self.drop(names.READY, str(exc))
            return
        if ready.session != self.session:
            return  # an announcement for an earlier run: expected after a restart, not an error
        if ready.role == "coordinator":
            if self.state == "running" and self.ready_coordinator and self.pending is not None:
                self.get_logger().info("coordinator (re)announced: resending the pending round")
                self._send_round(resend=True)
            self.ready_coordinator = True
        elif ready.role == "metrics":
            self.ready_metrics = True
        else:
            self.ready_policies.add(ready.robot)
        self._maybe_start()

    def _missing(self) -> list[str]:
        out = []
        if not self.ready_coordinator:
            out.append("coordinator_node")
        out += [f"robot_{r}/policy_node" for r in range(self.n) if r not in self.ready_policies]
        if self.p["wait_for_metrics"] and not self.ready_metrics:
            out.append("metrics_node")
        if not out:  # announced, but our writers must also have matched their readers
            if self.pub_round.get_subscription_count() < 1:
                out.append(f"a subscriber on {names.ROUND}")
            if self.p["wait_for_metrics"] and self.pub_idleness.get_subscription_count() < 1:
                out.append(f"a subscriber on {names.IDLENESS}")
        return out

    def _maybe_start(self):
        if self.state != "waiting" or self._missing():
            return
        self.state = "running"
        self.wall_start = time.perf_counter()
        self.get_logger().info("all nodes ready: starting the run")
        self._publish_step(0, self._robot_state(), force_viz=True, clock=True)
        self._send_round()
        if self.step_timer is not None:
            self.step_timer.reset()

    # -- rounds --------------------------------------------------------------------------------
    def _send_round(self, resend: bool = False):
        now = time.perf_counter()
        if not resend:
            obs = self.engine.observation()
            self.round += 1
            self.pending = Snapshot(obs.t, obs.last_visit.tolist(), list(obs.visit_counts),
                                    list(obs.robot_node), list(obs.robot_target),
                                    list(obs.robot_remaining))
            self.round_text = encode_protocol(RoundRequest(self.session, self.round, self.pending))
            self.round_start = now
        self.round_sent = now
        self.pub_round.publish(self.round_text)

    def _on_joint_action(self, msg):
        try:
            action = decode_protocol(msg, JointAction, self.team, self.session)
            if self.state == "ended":
                return  # the answer to a round that the end of the run (real time) overtook
            if self.state != "running":
                raise WireError(f"no round is open (sim is {self.state})")
            if self.pending is None or action.round != self.round:
                raise WireError(f"stale round {action.round} (open round: "
                                f"{self.round if self.pending is not None else 'none'})")
            if action.t != self.pending.t:
                raise WireError(f"round {action.round} is at t={self.pending.t}, message says t={action.t}")
            expected = set(self.pending.deciding)
            robots = [r for r, _ in action.actions]
            if set(robots) != expected:
                raise WireError(f"round {action.round} decides robots {sorted(expected)}, "
                                f"message has {sorted(robots)}")
            for r, g in action.actions:
                try:
                    self.engine.check_action(r, g)
                except EngineError as exc:
                    raise WireError(str(exc)) from None
        except WireError as exc:
            self.drop(names.JOINT_ACTION, str(exc))
            return
        self.latencies.append(time.perf_counter() - self.round_start)
        for r, g in action.actions:
            self.engine.assign(r, g)
        self.pending = None
        self.pub_status.publish(encode_protocol(
            SimStatus(self.session, "running", self.engine.t, self.engine.decisions)))
        if self.lockstep:
            self._advance()
        # real time: the step timer moves on; robots leave now

    def _advance(self):
        """Lockstep: jump to the next arrival, publishing every step on the way."""
        eng = self.engine
        t0 = eng.t
        before = self._robot_state()
        last_before = eng.tracker.last_visit.tolist()
        arrived = eng.advance()
        ended = not arrived or eng.done
        if not ended:  # the next round first: the decisions overlap with the publishing below
            self._send_round()
        for s in range(t0 + 1, eng.t):
            self._publish_step(s, before, last_before)
        if eng.t > t0:
            self._publish_step(eng.t, self._robot_state(), force_viz=ended, clock=True)
        if ended:
            self._end("finished")

    def _on_step_timer(self):
        eng = self.engine
        if self.state != "running":
            return
        if eng.done:
            self._end("finished")
            return
        eng.step()
        self._publish_step(eng.t, self._robot_state(), force_viz=eng.done)
        if eng.done:
            self._end("finished")
        elif self.pending is None and eng.deciding():
            self._send_round()

    # -- publishing ----------------------------------------------------------------------------
    def _robot_state(self):
        e = self.engine
        return list(e.robot_node), list(e.robot_target), list(e.robot_arrival)

    def _publish_step(self, s: int, robots, last_visit=None, force_viz: bool = False,
                      clock: bool = False):
        """/patrol/idleness for step s (always), /clock (every step in real time; in lockstep at
        the steps where something happens, since sim time jumps between them), poses and
        markers (throttled to viz_rate where the steps come faster)."""
        last = self.engine.tracker.last_visit.tolist() if last_visit is None else last_visit
        idle = [s - lv for lv in last]
        self.pub_idleness.publish(idleness_msg(s, idle))
        if clock or not self.lockstep:
            self.pub_clock.publish(clock_msg(s, self.p["step_duration"]))
        now = time.perf_counter()
        viz_due = force_viz or now - self._last_viz >= self._viz_period
        if viz_due or not self.lockstep:
            stamp = sim_time(s, self.p["step_duration"])
            nodes, targets, arrivals = robots
            poses = [self.geometry.pose(nodes[r], targets[r], arrivals[r] - s if targets[r] >= 0 else 0)
                     for r in range(self.n)]
            self.pub_poses.publish(poses_msg(poses, self.map.frame_id, stamp))
            if viz_due:
                self._last_viz = now
                self.pub_markers.publish(self.markers.build(idle, poses, stamp))

    def _end_status(self) -> SimStatus:
        wall = self.wall_end - self.wall_start
        lat = self.latencies
        stats = {"wall_s": wall, "steps_per_s": self.engine.t / wall if wall > 0 else None,
                 "rounds": len(lat), "lockstep": self.lockstep,
                 "round_latency_ms": {"p50": percentile(lat, 50) * 1e3, "p99": percentile(lat, 99) * 1e3,
                                      "max": max(lat) * 1e3} if lat else {}}
        return SimStatus(self.session, "end", self.engine.t, self.engine.decisions,
                         self.end_reason, stats)

    def _end(self, reason: str):
        if self.state == "ended":
            return
        self.state = "ended"
        self.pending = None
        self.end_reason = reason
        self.wall_end = time.perf_counter()
        if self.step_timer is not None:
            self.step_timer.cancel()
        status = self._end_status()
        self.pub_status.publish(encode_protocol(status))
        s = status.stats
        lat = s.get("round_latency_ms") or {}
        self.get_logger().info(
            f"run {reason} at t={self.engine.t}: {self.engine.decisions} decisions in "
            f"{s['rounds']} rounds, {s['wall_s']:.2f} s wall"
            + (f", {s['steps_per_s']:.0f} steps/s" if s["steps_per_s"] else "")
            + (f", round latency p50 {lat['p50']:.2f} ms p99 {lat['p99']:.2f} ms" if lat else ""))

    def _watchdog(self):
        now = time.monotonic()
        if self.state == "waiting":
            self._maybe_start()
            if self.state == "waiting" and now - self._last_wait_log >= WARN_AFTER_S:
                self._last_wait_log = now
                self.get_logger().info(f"waiting for {', '.join(self._missing())}")
        elif self.state == "running" and self.pending is not None:
            waited = time.perf_counter() - self.round_sent
            if waited >= RESEND_AFTER_S:
                if time.perf_counter() - self.round_start >= WARN_AFTER_S and now - self._last_wait_log >= WARN_AFTER_S:
                    self._last_wait_log = now
                    self.get_logger().warning(
                        f"round {self.round} (t={self.pending.t}) unanswered for "
                        f"{time.perf_counter() - self.round_start:.0f} s: is the coordinator running?")
                self._send_round(resend=True)
        elif self.state == "ended" and now - self._last_wait_log >= 1.0:
            self._last_wait_log = now
            self.pub_status.publish(encode_protocol(self._end_status()))

    def stop(self, reason: str):
        if self.state == "running":
            self._end("stopped")
        elif self.state == "waiting":
            self.get_logger().info("stopped before the run started")


def main():
    main_entry(SimNode, names.SIM_NODE)


if __name__ == "__main__":
    main()

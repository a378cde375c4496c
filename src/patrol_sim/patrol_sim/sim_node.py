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
   late waits at its node. In lockstep it also holds its next round while more than
   MAX_AHEAD published steps are not yet counted by the metrics node (/patrol/counted), which
   a stalled metrics node would otherwise lose from the idleness history.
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
from patrol_msgs_py.protocol import (FLOAT32_EXACT, Counted, RunInfo, SimStatus, Snapshot, WireError,
                                     map_document, team_of)
from patrol_msgs_py.ros import qos
from patrol_msgs_py.ros.codecs import (MarkerBuilder, clock_msg, decode_protocol, idleness_msg,
                                       poses_msg, sim_time)
from patrol_msgs_py.ros.runtime import (ConfigError, DropLog, ParamSpec, declare_parameters, main_entry,
                                        rate_problem, steady_clock)
from patrol_sim.engine import Engine, EngineError, check_start_nodes
from patrol_sim.maps import MapError, check_team, load_map
from patrol_sim.run_host import RunHost

# Lockstep publishes steps as fast as decisions come, far faster than a metrics node counts
# them while it is starved of CPU for a moment; past the idleness history's depth DDS would drop
# steps. So the next round waits while more than MAX_AHEAD published steps are uncounted, and
# gives up waiting on a metrics node that has counted nothing for PACING_GIVE_UP_S.
MAX_AHEAD = qos.STEP_STREAM.depth // 2
PACING_GIVE_UP_S = 10.0

PARAMS = [
    ParamSpec("map", "string", "grid", "bundled map name or a .yaml/.graph path",
              lambda v: None if v.strip() else "must not be empty"),
    ParamSpec("robots", "int", 3, "team size N", lambda v: None if v >= 1 else "must be at least 1"),
    ParamSpec("steps", "int", 5000, "horizon T in steps; 0 = run until stopped",
              lambda v: None if 0 <= v <= FLOAT32_EXACT else
              f"must be in 0..{FLOAT32_EXACT} (idleness travels as float32)"),
    ParamSpec("seed", "int", 0, "run seed (start nodes; policies and order derive from it)"),
    ParamSpec("rate", "double", 0.0, "steps per second; 0 = lockstep (as fast as decisions come)",
              lambda v: rate_problem(v, "lockstep")),
    ParamSpec("start_nodes", "int_array", None, "start patrol indices per robot; empty = drawn from seed"),
    ParamSpec("step_duration", "double", 1.0, "seconds of sim time per step (/clock, stamps)",
              lambda v: None if v > 0 else "must be > 0"),
    ParamSpec("wait_for_metrics", "bool", True,
              "do not start before a metrics node is ready (so it sees every step)"),
    ParamSpec("viz_rate", "double", 10.0,
              "max wall-clock rate of /patrol/markers (and of /patrol/robot_poses in lockstep); 0 = every step",
              lambda v: None if v >= 0 else "must be >= 0"),
]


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
        super().__init__(names.SIM_NODE, allow_undeclared_parameters=True,
                         automatically_declare_parameters_from_overrides=True)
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

        self.host = RunHost(self, self.session, self.team, self.drop, p["wait_for_metrics"],
                            self._check_action, self._on_decisions, self._maybe_start)
        self.pub_idleness = self.create_publisher(Float32MultiArray, names.IDLENESS, qos.STEP_STREAM)
        self.pub_poses = self.create_publisher(PoseArray, names.ROBOT_POSES, qos.FINAL_STATE)
        self.pub_markers = self.create_publisher(MarkerArray, names.MARKERS, qos.FINAL_STATE)
        self.pub_clock = self.create_publisher(Clock, names.CLOCK, qos.LATEST)
        # lockstep pacing by the metrics node's count (off without a metrics node to wait for)
        self.pacing = self.lockstep and p["wait_for_metrics"]
        self.counted = 0         # the metrics node's last reported step
        self.counted_at = 0.0    # when it last reported progress
        self.held = False        # the next round waits for the metrics node
        self._last_hold_warn = 0.0
        if self.pacing:
            self.create_subscription(String, names.COUNTED, self._on_counted, qos.PROTOCOL)

        # run state
        self.wall_start = 0.0
        self.wall_end = 0.0
        self.end_reason = ""
        self._last_viz = -math.inf
        self._viz_period = 1.0 / p["viz_rate"] if p["viz_rate"] > 0 else 0.0

        info = RunInfo(self.session, map_document(self.map), self.n, p["seed"], p["steps"],
                       list(self.engine.start_nodes), p["rate"], p["step_duration"])
        self.host.publish_run(info)
        # This node is the clock source: its timers run on the steady clock, never on the ROS
        # clock, which would follow its own /clock under use_sim_time (and stand still at 0).
        self.steady = steady_clock()
        self.create_timer(0.1, self._watchdog, clock=self.steady)
        self.step_timer = None
        if not self.lockstep:
            self.step_timer = self.create_timer(1.0 / p["rate"], self._on_step_timer, clock=self.steady)
            self.step_timer.cancel()
        mode = "lockstep" if self.lockstep else f"{p['rate']:g} steps/s"
        self.get_logger().info(
            f"map {self.map.name} ({self.map.num_patrol} patrol nodes), {self.n} robots, "
            f"T = {p['steps'] or 'unbounded'}, seed {p['seed']}, {mode}, start nodes "
            f"{self.engine.start_nodes}; session {self.session}; waiting for coordinator, "
            f"{self.n} policy nodes{' and metrics' if p['wait_for_metrics'] else ''}")

    # -- readiness -----------------------------------------------------------------------------
    @property
    def state(self) -> str:
        return self.host.state

    def _missing(self) -> list[str]:
        return self.host.missing(self.pub_idleness)

    def _maybe_start(self):
        if self.state != "waiting" or self._missing():
            return
        self.host.state = "running"
        self.wall_start = time.perf_counter()
        self.counted_at = time.monotonic()
        self.get_logger().info("all nodes ready: starting the run")
        self._publish_step(0, self._robot_state(), force_viz=True, clock=True)
        self._send_round()
        if self.step_timer is not None:
            self.step_timer.reset()

    # -- rounds --------------------------------------------------------------------------------
    def _send_round(self):
        obs = self.engine.observation()
        self.host.send_round(Snapshot(obs.t, obs.last_visit.tolist(), list(obs.visit_counts),
                                      list(obs.robot_node), list(obs.robot_target),
                                      list(obs.robot_remaining)))

    def _check_action(self, robot: int, target: int) -> str | None:
        try:
            self.engine.check_action(robot, target)
        except EngineError as exc:
            return str(exc)
        return None

    def _on_decisions(self, action):
        for r, g in action.actions:
            self.engine.assign(r, g)
        self.host.publish_status(SimStatus(self.session, "running", self.engine.t, self.engine.decisions))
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
            if self.pacing and eng.t - self.counted > MAX_AHEAD:
                self.held = True
            else:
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
        elif self.host.pending is None and eng.deciding():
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
        stats = self.host.timing_stats(self.engine.t, self.wall_end - self.wall_start, self.lockstep)
        return SimStatus(self.session, "end", self.engine.t, self.engine.decisions,
                         self.end_reason, stats)

    def _end(self, reason: str):
        if self.state == "ended":
            return
        self.host.state = "ended"
        self.host.pending = None
        self.end_reason = reason
        self.wall_end = time.perf_counter()
        if self.step_timer is not None:
            self.step_timer.cancel()
        status = self._end_status()
        self.host.publish_status(status)
        s = status.stats
        lat = s.get("round_latency_ms") or {}
        self.get_logger().info(
            f"run {reason} at t={self.engine.t}: {self.engine.decisions} decisions in "
            f"{s['rounds']} rounds, {s['wall_s']:.2f} s wall"
            + (f", {s['steps_per_s']:.0f} steps/s" if s["steps_per_s"] else "")
            + (f", round latency p50 {lat['p50']:.2f} ms p99 {lat['p99']:.2f} ms" if lat else ""))

    def _on_counted(self, msg):
        try:
            c = decode_protocol(msg, Counted, self.team, self.session)
            if c.t > self.engine.t:
                raise WireError(f"counted step {c.t} is past the simulator's t={self.engine.t}")
        except WireError as exc:
            self.drop(names.COUNTED, str(exc))
            return
        if c.t > self.counted:
            self.counted, self.counted_at = c.t, time.monotonic()
            if not self.pacing:  # given up on it (subscribed to in lockstep only)
                self.pacing = True
                self.get_logger().info(f"the metrics node counts again (t={c.t}): pacing on it again")
        self._release_round()

    def _release_round(self):
        """Send the held round once the metrics node is close enough behind; stop waiting for
        one that has counted nothing for PACING_GIVE_UP_S (the run goes on, and its results
        will say which steps it missed)."""
        if not self.held or self.state != "running":
            return
        waited = time.monotonic() - self.counted_at
        if self.pacing and self.engine.t - self.counted > MAX_AHEAD:
            if waited >= PACING_GIVE_UP_S:
                self.pacing = False
                self.get_logger().warning(
                    f"the metrics node has counted no step for {waited:.0f} s (last t={self.counted}, "
                    f"sim at t={self.engine.t}): going on without pacing on it")
            else:
                if waited >= 1.0 and time.monotonic() - self._last_hold_warn >= 5.0:
                    self._last_hold_warn = time.monotonic()
                    self.get_logger().info(f"waiting for the metrics node to count up to "
                                           f"t={self.engine.t - MAX_AHEAD} (it is at t={self.counted})")
                return
        self.held = False
        self._send_round()

    def _watchdog(self):
        self._release_round()
        self.host.watchdog(self._maybe_start, self._missing, self._end_status)

    def stop(self, reason: str):
        self.host.stop(self._end)


def main():
    main_entry(SimNode, names.SIM_NODE)


if __name__ == "__main__":
    main()

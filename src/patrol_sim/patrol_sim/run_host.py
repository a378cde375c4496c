"""The side of the stack's protocol that owns a run: what sim_node and fleet_node share (a ROS
adapter: it creates their protocol publishers and subscriptions on the node it is given).

It publishes the run description on /patrol/map, collects the /patrol/ready announcements of
the coordinator, every robot's policy node and the metrics node, sends decision rounds on
/patrol/round (resending an unanswered one), checks each /patrol/joint_action against the open
round, and publishes /patrol/sim_status. What a round's snapshot holds and how the decisions
are applied is the owner's business (`on_decisions`, `check_action`).
"""

from __future__ import annotations

import math
import time
from typing import Callable

from std_msgs.msg import String

from patrol_msgs_py import names
from patrol_msgs_py.protocol import JointAction, Ready, RoundRequest, RunInfo, SimStatus, Snapshot, WireError
from patrol_msgs_py.ros import qos
from patrol_msgs_py.ros.codecs import decode_protocol, encode_protocol

RESEND_AFTER_S = 1.0   # resend an unanswered round (discovery races, a restarted coordinator)
WARN_AFTER_S = 5.0     # then say what we are waiting for


def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in [0, 100])."""
    if not values:
        return float("nan")
    s = sorted(values)
    k = max(0, min(len(s) - 1, math.ceil(q / 100.0 * len(s)) - 1))
    return s[k]


class RunHost:
    """`check_action(robot, target)` -> a reason to refuse the decision, or None;
    `on_decisions(action)` applies a valid joint action; `on_ready()` runs after each new
    announcement (the owner may start the run)."""

    def __init__(self, node, session: str, team, drop, wait_for_metrics: bool,
                 check_action: Callable[[int, int], str | None], on_decisions: Callable,
                 on_ready: Callable[[], None]):
        self.node, self.session, self.team, self.drop = node, session, team, drop
        self.wait_for_metrics = wait_for_metrics
        self._check_action, self._on_decisions, self._on_ready = check_action, on_decisions, on_ready
        self.pub_map = node.create_publisher(String, names.MAP, qos.LATCHED)
        self.pub_round = node.create_publisher(String, names.ROUND, qos.PROTOCOL)
        self.pub_status = node.create_publisher(String, names.SIM_STATUS, qos.STATUS)
        node.create_subscription(String, names.READY, self._ready_msg, qos.LATCHED_READER)
        node.create_subscription(String, names.JOINT_ACTION, self._joint_action_msg, qos.PROTOCOL)
        self.state = "waiting"          # waiting -> running -> ended (the owner sets it)
        self.ready_coordinator = False
        self.ready_metrics = False
        self.ready_policies: set[int] = set()
        self.round = -1                 # id of the latest round sent
        self.pending: Snapshot | None = None  # that round's snapshot while unanswered
        self.round_text = ""
        self.round_sent = 0.0           # wall time of the last (re)send
        self.round_start = 0.0          # wall time the round was first sent
        self.latencies: list[float] = []
        self.fallback_decisions = 0     # decisions the coordinator's fallback made, not a policy node
        self._last_warn = time.monotonic()
        self._last_log = time.monotonic()

    def publish_run(self, info: RunInfo) -> None:
        self.pub_map.publish(encode_protocol(info))

    # -- readiness -----------------------------------------------------------------------------
    def _ready_msg(self, msg):
        try:
            ready = decode_protocol(msg, Ready, self.team)
        except WireError as exc:
            self.drop(names.READY, str(exc))
            return
        if ready.session != self.session:
            return  # an announcement for an earlier run: expected after a restart, not an error
        if ready.role == "coordinator":
            if self.state == "running" and self.ready_coordinator and self.pending is not None:
                self.node.get_logger().info("coordinator (re)announced: resending the pending round")
                self.send_round(resend=True)
            self.ready_coordinator = True
        elif ready.role == "metrics":
            self.ready_metrics = True
        else:
            self.ready_policies.add(ready.robot)
        self._on_ready()

    def missing(self, idleness_pub) -> list[str]:
        """The nodes (or matched readers) the run still waits for."""
        out = []
        if not self.ready_coordinator:
            out.append("coordinator_node")
        out += [f"robot_{r}/policy_node" for r in range(self.team.num_robots)
                if r not in self.ready_policies]
        if self.wait_for_metrics and not self.ready_metrics:
            out.append("metrics_node")
        if not out:  # announced, but our writers must also have matched their readers
            if self.pub_round.get_subscription_count() < 1:
                out.append(f"a subscriber on {names.ROUND}")
            if self.wait_for_metrics and idleness_pub.get_subscription_count() < 1:
                out.append(f"a subscriber on {names.IDLENESS}")
        return out

    # -- rounds --------------------------------------------------------------------------------
    def send_round(self, snapshot: Snapshot | None = None, resend: bool = False) -> None:
        now = time.perf_counter()
        if not resend:
            self.round += 1
            self.pending = snapshot
            self.round_text = encode_protocol(RoundRequest(self.session, self.round, snapshot))
            self.round_start = now
        self.round_sent = now
        self.pub_round.publish(self.round_text)

    def _joint_action_msg(self, msg):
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
                reason = self._check_action(r, g)
                if reason:
                    raise WireError(reason)
        except WireError as exc:
            self.drop(names.JOINT_ACTION, str(exc))
            return
        self.latencies.append(time.perf_counter() - self.round_start)
        self.fallback_decisions += len(action.fallback)
        self.pending = None
        self._on_decisions(action)

    def resend_if_unanswered(self) -> None:
        """Watchdog: resend the open round every RESEND_AFTER_S, and warn after WARN_AFTER_S."""
        if self.state != "running" or self.pending is None:
            return
        now = time.perf_counter()
        if now - self.round_sent < RESEND_AFTER_S:
            return
        if now - self.round_start >= WARN_AFTER_S and time.monotonic() - self._last_warn >= WARN_AFTER_S:
            self._last_warn = time.monotonic()
            self.node.get_logger().warning(
                f"round {self.round} (t={self.pending.t}) unanswered for "
                f"{now - self.round_start:.0f} s: is the coordinator running?")
        self.send_round(resend=True)

    def publish_status(self, status: SimStatus) -> None:
        self.pub_status.publish(encode_protocol(status))

    def watchdog(self, maybe_start: Callable[[], None], missing: Callable[[], list[str]],
                 end_status: Callable[[], SimStatus]) -> None:
        """The owner's 0.1 s timer: start when everyone is there (saying whom it waits for every
        WARN_AFTER_S), resend an unanswered round, repeat the `end` status every second."""
        now = time.monotonic()
        if self.state == "waiting":
            maybe_start()
            if self.state == "waiting" and now - self._last_log >= WARN_AFTER_S:
                self._last_log = now
                self.node.get_logger().info(f"waiting for {', '.join(missing())}")
        elif self.state == "running":
            self.resend_if_unanswered()
        elif self.state == "ended" and now - self._last_log >= 1.0:
            self._last_log = now
            self.publish_status(end_status())

    def stop(self, end: Callable[[str], None]) -> None:
        """The owner's `stop`: a running run ends as "stopped"."""
        if self.state == "running":
            end("stopped")
        elif self.state == "waiting":
            self.node.get_logger().info("stopped before the run started")

    def timing_stats(self, steps: int, wall: float, lockstep: bool) -> dict:
        """The wall-clock figures of the `end` status: steps/s, decision-round latency, and the
        decisions the coordinator's fallback made (a run with any is not the offline run)."""
        lat = self.latencies
        return {"wall_s": wall, "steps_per_s": steps / wall if wall > 0 else None,
                "rounds": len(lat), "lockstep": lockstep,
                "fallback_decisions": self.fallback_decisions,
                "round_latency_ms": {"p50": percentile(lat, 50) * 1e3, "p99": percentile(lat, 99) * 1e3,
                                     "max": max(lat) * 1e3} if lat else {}}

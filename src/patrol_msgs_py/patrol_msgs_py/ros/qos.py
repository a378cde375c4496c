"""QoS profiles of the patrol topics (one place; every node uses these)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Static data (the run description with the map; each node's ready announcement): reliable and
# transient local, so a node that starts late still gets it. Writers keep their last message;
# readers keep many, because a keyless topic's reader history is shared by all its writers:
# /patrol/ready has one per node, and on /patrol/map one other writer (a stray tool, a previous
# simulator) whose latched message arrived next could push the run description out of a
# one-slot history before the node took it (a fault-injection test saw a node left waiting).
LATCHED = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_READER = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)

# /patrol/idleness: one message per step, and the metrics node rebuilds the visits from them, so
# none may be lost. Lockstep publishes the steps between two rounds in a burst; a deep reliable
# history on both sides absorbs that burst.
STEP_STREAM = QoSProfile(depth=2000, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)

# Protocol request/answer topics: reliable; the protocol resends what might have been lost
# while discovery completes, and every message is idempotent on the receiving side.
PROTOCOL = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)

# /patrol/sim_status: the simulator's latest states, latched, so that a tool that joins late
# (the launcher, say, after a very short run) still gets the `end` status with the timings.
STATUS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Visualisation and live status (poses, markers, metrics, clock): the latest value matters.
# Reliable writers match both reliable (RViz default) and best-effort readers.
LATEST = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

# topic -> (writer QoS, reader QoS), for documentation and tools.
PROFILES = {
    "/patrol/map": (LATCHED, LATCHED_READER),
    "/patrol/ready": (LATCHED, LATCHED_READER),
    "/patrol/idleness": (STEP_STREAM, STEP_STREAM),
    "/patrol/round": (PROTOCOL, PROTOCOL),
    "/robot_<i>/decision_request": (PROTOCOL, PROTOCOL),
    "/patrol/decisions": (PROTOCOL, PROTOCOL),
    "/patrol/joint_action": (PROTOCOL, PROTOCOL),
    "/patrol/sim_status": (STATUS, PROTOCOL),  # the launcher reads it with STATUS
    "/patrol/robot_poses": (LATEST, LATEST),
    "/patrol/markers": (LATEST, LATEST),
    "/patrol/metrics": (LATEST, LATEST),
    "/clock": (LATEST, LATEST),
}

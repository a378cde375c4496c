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

# Poses, markers and metrics: the latest value, kept for a late joiner (RViz opened after the
# run ended, `ros2 topic echo /patrol/metrics` after the `complete` message): reliable and
# transient local, depth 1. Such a writer matches volatile and best-effort readers as well;
# a transient-local reader (the bundled RViz config, the launcher) also gets the last value.
FINAL_STATE = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

# The robots' topics, as Nav2 (Jazzy) has them. AMCL publishes amcl_pose reliable, transient
# local, depth 1 (nav2_amcl: KeepLast(1).transient_local().reliable()), so its last pose stays
# valid while a standing robot says nothing; bt_navigator reads goal_pose with the system-default
# QoS, reliable and volatile: a goal published before its reader matched never reaches it.
AMCL_POSE = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
NAV2_GOAL_READER = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)

# The fleet node's two pose readers per robot. No one reader can both match every publisher and
# get a latched pose: a transient-local reader does not match a volatile writer (DDS offers
# durability at least as strong as requested), and a reliable reader does not match a
# best-effort writer. So: POSE_STREAM (best effort, volatile) matches every publisher (AMCL's,
# odometry at a high rate, best-effort simulator topics) but gets no history; POSE_LATCHED
# (reliable, transient local, depth 1) matches only latched publishers such as AMCL and gets the
# pose an already-localised robot published before the fleet node started. With AMCL both
# match and each pose comes twice; the fleet node drops the second copy.
POSE_STREAM = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
POSE_LATCHED = AMCL_POSE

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
    "/patrol/counted": (PROTOCOL, PROTOCOL),
    "/patrol/robot_poses": (FINAL_STATE, FINAL_STATE),  # RViz's config: reliable, transient local
    "/patrol/markers": (FINAL_STATE, FINAL_STATE),
    "/patrol/metrics": (FINAL_STATE, FINAL_STATE),  # the launcher's reader
    "/clock": (LATEST, LATEST),
    # the robots' topics (fleet_node with Nav2 or fake_robots); goals are written latched, which
    # a volatile navigator reader ignores: the fleet node waits for it to match instead
    "<ns_i>/goal_pose": (LATCHED, NAV2_GOAL_READER),
    "<ns_i>/amcl_pose": (AMCL_POSE, POSE_STREAM),  # and POSE_LATCHED
}

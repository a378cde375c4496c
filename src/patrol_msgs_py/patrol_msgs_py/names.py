"""Topic, node and executable names of the patrol stack (DESIGN.md §7), in one place."""

from __future__ import annotations

# -- public topics (DESIGN.md §7) ---------------------------------------------------------------
IDLENESS = "/patrol/idleness"          # std_msgs/Float32MultiArray, one per step
ROBOT_POSES = "/patrol/robot_poses"    # geometry_msgs/PoseArray
MARKERS = "/patrol/markers"            # visualization_msgs/MarkerArray
METRICS = "/patrol/metrics"            # diagnostic_msgs/DiagnosticArray
CLOCK = "/clock"                       # rosgraph_msgs/Clock

# -- the stack's own protocol topics (std_msgs/String carrying versioned JSON, see protocol.py) --
MAP = "/patrol/map"                    # run description incl. the map document; transient local
READY = "/patrol/ready"                # every node announces itself for a run; transient local
ROUND = "/patrol/round"                # sim -> coordinator: a decision round (round-start snapshot)
DECISIONS = "/patrol/decisions"        # policy nodes -> coordinator: one robot's answer
JOINT_ACTION = "/patrol/joint_action"  # coordinator -> sim: the round's decisions, buffer order
SIM_STATUS = "/patrol/sim_status"      # sim -> all: progress per round, end of run, timings
COUNTED = "/patrol/counted"            # metrics -> sim: the steps counted so far (lockstep pacing)


def robot_namespace(robot: int) -> str:
    return f"/robot_{int(robot)}"


def decision_request_topic(robot: int) -> str:
    """coordinator -> robot's policy node: observation and buffer so far (absolute name, so it
    does not depend on the namespace the node was started in)."""
    return f"{robot_namespace(robot)}/decision_request"


# -- nodes ---------------------------------------------------------------------------------------
SIM_NODE = "sim_node"
FLEET_NODE = "fleet_node"     # in sim_node's place for robots that drive themselves
FAKE_ROBOTS = "fake_robots"   # kinematic stand-ins for Nav2 robots
METRICS_NODE = "metrics_node"
COORDINATOR_NODE = "coordinator_node"
POLICY_NODE = "policy_node"  # in namespace /robot_<i>

# `ros2 run` executable (lib/<pkg>/<exe>) -> console script on PATH after pip install.
EXECUTABLES = {
    ("patrol_sim", "sim_node"): "patrol_sim_node",
    ("patrol_sim", "metrics_node"): "patrol_metrics_node",
    ("patrol_sim", "fleet_node"): "patrol_fleet_node",
    ("patrol_sim", "fake_robots"): "patrol_fake_robots",
    ("patrol_policy", "coordinator_node"): "patrol_coordinator_node",
    ("patrol_policy", "policy_node"): "patrol_policy_node",
}

# The one DiagnosticStatus on /patrol/metrics and the keys of its values.
METRICS_STATUS_NAME = "patrol metrics"
METRICS_KEYS = ("step", "agi", "entropy", "worst_idleness")
ATTACK_KEY_PREFIX = "attack."  # final metrics status: attack.<d>.<figure> (docs/attacks.md)

"""Wire schema of the patrol stack: topic names, QoS, codecs.

`names` and `protocol` are plain Python (no rclpy) so that tools and tests can use them without
ROS; only the `patrol_msgs_py.ros` subpackage imports rclpy and the message packages.
"""

# Version of the stack's own protocol messages (the JSON payloads on /patrol/map, /patrol/ready,
# /patrol/round, /robot_<i>/decision_request, /patrol/decisions, /patrol/joint_action,
# /patrol/sim_status). A receiver drops a message of any other version with a log line.
SCHEMA_VERSION = 1

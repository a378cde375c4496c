"""patrol_sim: the ROS-free core of the patrol stack (maps, engine, metrics, policies, evaluation).

Nothing here imports rclpy except the node modules (`sim_node`, `metrics_node`).
"""

__version__ = "0.1.0"

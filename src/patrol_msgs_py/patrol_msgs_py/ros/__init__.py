"""The ROS side of the wire schema: QoS profiles, codecs to and from standard ROS messages, and
the start-up / shutdown runtime shared by the patrol nodes. Imports rclpy."""

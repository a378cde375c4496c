"""Wire schema of the patrol stack (topic names, QoS, codecs). Only its `ros` modules import rclpy."""

SCHEMA_VERSION = 1

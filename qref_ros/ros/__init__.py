"""The rclpy adapters: the nodes, topics, environment checks, launch data, conversions."""

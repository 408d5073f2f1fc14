"""Thin rclpy nodes of the qref_ros pipeline."""

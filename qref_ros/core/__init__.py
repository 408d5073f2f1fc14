"""Pure-numpy core of qref_ros: models, algorithms, drift; never imports rclpy."""

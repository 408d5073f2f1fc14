"""The pipeline's topics and their types (ARCHITECTURE.md), in one table."""
from __future__ import annotations

from typing import Dict

PIPELINE_TOPICS: Dict[str, str] = {
    'imu/data_raw': 'sensor_msgs/msg/Imu',
    'imu/delta_angle': 'geometry_msgs/msg/Vector3Stamped',
    'truth/orientation': 'geometry_msgs/msg/QuaternionStamped',
    'attitude/orientation': 'geometry_msgs/msg/QuaternionStamped',
    'imu/data': 'sensor_msgs/msg/Imu',
    'drift/error': 'geometry_msgs/msg/Vector3Stamped',
    'drift/status': 'diagnostic_msgs/msg/DiagnosticArray',
    'attitude/status': 'diagnostic_msgs/msg/DiagnosticArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
}
"""Relative topic name → message type."""

EVALUATOR_OUTPUTS = ('drift/error', 'drift/status')
"""Topics the drift evaluator writes to its bag itself instead of subscribing."""

DEFAULT_BAG_TOPICS = ('imu/data_raw', 'imu/delta_angle', 'truth/orientation',
                      'attitude/orientation', 'imu/data', 'drift/error', 'drift/status')
"""What a bag records unless told otherwise."""


def absolute(topic: str) -> str:
    """Topic name as a bag stores it: absolute, in the root namespace."""
    return topic if topic.startswith('/') else '/' + topic

"""The pipeline's topics, their types and QoS defaults (docs/conventions.md), in one table."""
from __future__ import annotations

from typing import Dict, List, Sequence

from qref_ros.checks import refuse

IMU_RAW = 'imu/data_raw'
DELTA_ANGLE = 'imu/delta_angle'
DELTA_VELOCITY = 'imu/delta_velocity'
TRUTH = 'truth/orientation'
ATTITUDE = 'attitude/orientation'
IMU_DATA = 'imu/data'
DRIFT_ERROR = 'drift/error'
DRIFT_STATUS = 'drift/status'
ATTITUDE_STATUS = 'attitude/status'
EMULATOR_STATUS = 'emulator/status'
EMULATOR_DESCRIPTION = 'emulator/description'
MAGNETIC_FIELD = 'imu/mag'
TIME_REFERENCE = 'imu/time_reference'
"""With timing faults: each sample's sensor stamp paired with the true instant it stands for."""
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
"""Absolute: diagnostic_aggregator, rqt_robot_monitor and Foxglove read exactly this name."""

PIPELINE_TOPICS: Dict[str, str] = {
    IMU_RAW: 'sensor_msgs/msg/Imu',
    DELTA_ANGLE: 'geometry_msgs/msg/Vector3Stamped',
    DELTA_VELOCITY: 'geometry_msgs/msg/Vector3Stamped',
    MAGNETIC_FIELD: 'sensor_msgs/msg/MagneticField',
    TIME_REFERENCE: 'sensor_msgs/msg/TimeReference',
    TRUTH: 'geometry_msgs/msg/QuaternionStamped',
    ATTITUDE: 'geometry_msgs/msg/QuaternionStamped',
    IMU_DATA: 'sensor_msgs/msg/Imu',
    DRIFT_ERROR: 'geometry_msgs/msg/Vector3Stamped',
    DRIFT_STATUS: 'diagnostic_msgs/msg/DiagnosticArray',
    ATTITUDE_STATUS: 'diagnostic_msgs/msg/DiagnosticArray',
    EMULATOR_STATUS: 'diagnostic_msgs/msg/DiagnosticArray',
    EMULATOR_DESCRIPTION: 'std_msgs/msg/String',
    CLOCK: 'rosgraph_msgs/msg/Clock',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
}
"""Relative topic name → message type."""

ESTIMATE_TYPES: Dict[str, str] = {name.split('/')[-1]: name for name in (
    'geometry_msgs/msg/QuaternionStamped', 'sensor_msgs/msg/Imu', 'geometry_msgs/msg/PoseStamped',
    'geometry_msgs/msg/PoseWithCovarianceStamped', 'nav_msgs/msg/Odometry')}
"""What an estimate may be (short name → type): any message with a stamped orientation."""

EVALUATOR_OUTPUTS = (DRIFT_ERROR, DRIFT_STATUS)
"""Topics the drift evaluator writes to its bag itself instead of subscribing."""

DEFAULT_BAG_TOPICS = (IMU_RAW, DELTA_ANGLE, DELTA_VELOCITY, TRUTH, ATTITUDE, IMU_DATA,
                      DRIFT_ERROR, DRIFT_STATUS, DIAGNOSTICS)
"""What a bag records unless told otherwise. Not ``imu/mag``: the emulator publishes it for
9-axis consumers, and a bag holding it is one more message per tact for every run (name it in
the evaluator's ``bag_topics`` or pass ``qref record --mag`` to record it)."""
RECORD_TOPICS = tuple(t for t in DEFAULT_BAG_TOPICS if t != DIAGNOSTICS)
"""What ``qref record`` writes (and ``--mag`` adds to): no node runs there, so no
``/diagnostics``."""

QOS_DEPTH = 1000
"""KEEP_LAST depth of the pipeline's publishers and subscriptions."""
QOS_RELIABILITY = 'reliable'
"""Reliable also serves best-effort subscribers (imu_tools, robot_localization)."""
STATUS_DEPTH = 10


def absolute(topic: str) -> str:
    """Topic name as a bag stores it: absolute, in the root namespace."""
    return topic if topic.startswith('/') else '/' + topic


def recorded_topics(truth_topic: str, estimate_topic: str, estimate_type: str,
                    bag_topics: Sequence[str]) -> Dict[str, str]:
    """
    Return topic → type of what drift_evaluator records, in its channel order.

    The truth, the estimate, then the other bag topics (pipeline topics only) in the order
    given.
    """
    topics = {truth_topic: PIPELINE_TOPICS[TRUTH], estimate_topic: estimate_type}
    for topic in bag_topics:
        if topic not in topics:
            if topic not in PIPELINE_TOPICS:
                raise refuse('bag_topics', topic,
                             f'must be pipeline topics ({", ".join(PIPELINE_TOPICS)}) or the '
                             'estimate topic')
            topics[topic] = PIPELINE_TOPICS[topic]
    return topics


def subscribed(topics: Dict[str, str]) -> List[str]:
    """Return the recorded topics the evaluator subscribes to (it writes its own outputs)."""
    return [t for t in topics if t not in EVALUATOR_OUTPUTS]

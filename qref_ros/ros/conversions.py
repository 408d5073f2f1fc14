"""
rclpy message objects ↔ numpy, by the field table of qref_ros.stream.cdr.

The nodes publish and take CDR bytes (qref_ros.stream.cdr); message objects are needed only to
read CDR that is not little-endian, and by tests as the independent (rclpy) encoder. Core
quaternions are scalar first [λ0, λ1, λ2, λ3]; ROS orders them (x, y, z, w). Stamps are
integer nanoseconds.
"""
from __future__ import annotations

from functools import reduce
from typing import Any, List, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, QuaternionStamped, Vector3, Vector3Stamped
import numpy as np
from numpy.typing import NDArray
from qref_ros.core.timegrid import NS_PER_S
from qref_ros.stream import cdr
from sensor_msgs.msg import Imu


def time_from_ns(stamp_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds since the epoch."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def ns_from_time(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def quaternion_to_msg(q: Sequence[float]) -> Quaternion:
    """geometry_msgs/Quaternion (x, y, z, w) from a scalar-first quaternion."""
    x, y, z, w = (float(v) for v in cdr.to_ros_order(q))
    return Quaternion(x=x, y=y, z=z, w=w)


def vector_to_msg(v: Sequence[float]) -> Vector3:
    """geometry_msgs/Vector3 from a 3-vector."""
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _values(value: Any) -> List[float]:
    """Return the doubles of a field: x, y, z (, w) of a vector or quaternion, or an array."""
    if hasattr(value, 'x'):
        return [value.x, value.y, value.z] + ([value.w] if hasattr(value, 'w') else [])
    return [float(v) for v in value]


def payload(msg: Any, type_name: str) -> NDArray[np.float64]:
    """Return a message's doubles in the cdr.MESSAGES layout, quaternions scalar first."""
    layout = cdr.MESSAGES[type_name]
    row = np.array([v for field, _ in layout.fields
                    for v in _values(reduce(getattr, field.split('.'), msg))])
    for field in layout.quaternions:
        row[layout[field]] = cdr.from_ros_order(row[layout[field]])
    return row


def quaternion_stamped(stamp_ns: int, frame_id: str, q: Sequence[float]) -> QuaternionStamped:
    """geometry_msgs/QuaternionStamped of a scalar-first quaternion."""
    msg = QuaternionStamped(quaternion=quaternion_to_msg(q))
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    return msg


def vector3_stamped(stamp_ns: int, frame_id: str, v: Sequence[float]) -> Vector3Stamped:
    """geometry_msgs/Vector3Stamped of a 3-vector."""
    msg = Vector3Stamped(vector=vector_to_msg(v))
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    return msg


def imu(stamp_ns: int, frame_id: str, q: Sequence[float], rate: Sequence[float],
        force: Sequence[float], orientation_covariance: Sequence[float] = cdr.UNKNOWN,
        rate_covariance: Sequence[float] = cdr.UNKNOWN,
        force_covariance: Sequence[float] = cdr.UNKNOWN) -> Imu:
    """sensor_msgs/Imu of a scalar-first orientation, a rate (rad/s) and a force (m/s²)."""
    msg = Imu(orientation=quaternion_to_msg(q), angular_velocity=vector_to_msg(rate),
              linear_acceleration=vector_to_msg(force),
              orientation_covariance=[float(v) for v in orientation_covariance],
              angular_velocity_covariance=[float(v) for v in rate_covariance],
              linear_acceleration_covariance=[float(v) for v in force_covariance])
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    return msg

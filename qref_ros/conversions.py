"""
numpy ↔ ROS messages: the only module that knows ROS field order.

Core quaternions are scalar first [λ0, λ1, λ2, λ3]; ROS orders them (x, y, z, w).
Stamps are integer nanoseconds.
"""
from __future__ import annotations

from typing import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, QuaternionStamped, Vector3, Vector3Stamped
import numpy as np
from numpy.typing import NDArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

NS_PER_S = 1_000_000_000


def time_from_ns(stamp_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds since the epoch."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def ns_from_time(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def quaternion_to_msg(q: Sequence[float]) -> Quaternion:
    """geometry_msgs/Quaternion (x, y, z, w) from a scalar-first quaternion."""
    return Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))


def quaternion_from_msg(msg: Quaternion) -> NDArray[np.float64]:
    """Scalar-first quaternion from a geometry_msgs/Quaternion (x, y, z, w)."""
    return np.array([msg.w, msg.x, msg.y, msg.z])


def vector_to_msg(v: Sequence[float]) -> Vector3:
    """geometry_msgs/Vector3 from a 3-vector."""
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def vector_from_msg(msg: Vector3) -> NDArray[np.float64]:
    """3-vector from a geometry_msgs/Vector3."""
    return np.array([msg.x, msg.y, msg.z])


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


def imu_raw(stamp_ns: int, frame_id: str, rate: Sequence[float],
            force: Sequence[float]) -> Imu:
    """
    sensor_msgs/Imu for ``imu/data_raw`` (REP-145).

    Angular velocity is the mean rate over the tact (rad/s), linear acceleration the specific
    force (m/s²), orientation unknown (``orientation_covariance[0] = -1``); the rate and force
    covariances are zero, i.e. unknown, as the data carry no noise model.
    """
    msg = Imu(angular_velocity=vector_to_msg(rate), linear_acceleration=vector_to_msg(force))
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    return msg


def imu_with_orientation(raw: Imu, q: Sequence[float]) -> Imu:
    """Copy of an Imu with the orientation filled in and its covariance marked as given."""
    msg = Imu(header=raw.header, angular_velocity=raw.angular_velocity,
              angular_velocity_covariance=raw.angular_velocity_covariance,
              linear_acceleration=raw.linear_acceleration,
              linear_acceleration_covariance=raw.linear_acceleration_covariance,
              orientation=quaternion_to_msg(q))
    return msg


def clock(stamp_ns: int) -> Clock:
    """rosgraph_msgs/Clock at the given time."""
    return Clock(clock=time_from_ns(stamp_ns))

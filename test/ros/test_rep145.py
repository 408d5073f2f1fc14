"""
REP-145 on ``imu/data_raw`` as streamed over DDS, and an accelerometer-aided filter keeps tilt.

The emulator runs in-process (fast clock) with a collector; the checks are against formulas
written out in the tests, not the core's: the rotation matrix of a Hamilton quaternion
(support.rotations), the midpoint rule for the mean rate, and what robot_localization
documents for a pitched IMU. Then the stream is fed to ``ahrs.filters.Madgwick`` (gyro +
accelerometer, no magnetometer) started from the true attitude; its gravity direction in body
axes must stay with the truth's.
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Tuple

from ahrs.filters import Madgwick
from geometry_msgs.msg import QuaternionStamped
import numpy as np
import pytest
from qref_ros.ros.nodes.gyro_emulator import GyroEmulator
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from support.probe import Probe
from support.rotations import rotation_matrix

pytestmark = pytest.mark.ros

EPS = np.finfo(float).eps
G = 9.80665
TIMEOUT_S = 30.0
MADGWICK_GAIN = 0.1
"""β of imu_filter_madgwick's default configuration (ahrs' own default is 0.033)."""


def _stream(values: Dict[str, Any]) -> Tuple[List[Imu], List[QuaternionStamped]]:
    """Run the emulator in fast mode to its end; return imu/data_raw and truth/orientation."""
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    imu: List[Imu] = []
    truth: List[QuaternionStamped] = []
    overrides = {'clock': 'fast', 'start_time': 1_700_000_000.0, 'batch': 100,
                 'start_on': 'min_subscribers', 'min_subscribers': [1, 0, 1],
                 **values}
    with Probe(name='rep145_collector', watch=False) as collector:
        collector.node.create_subscription(Imu, 'imu/data_raw', imu.append, qos)
        collector.node.create_subscription(QuaternionStamped, 'truth/orientation', truth.append,
                                           qos)
        emulator = collector.add(GyroEmulator(context=collector.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()]))
        steps = emulator.core.steps
        collector.wait_for(lambda: emulator.finished and len(imu) == steps
                           and len(truth) == steps + 1, timeout=TIMEOUT_S, what='the stream',
                           period=0.01)
    return imu, truth


def _v(v: Any) -> List[float]:
    return [v.x, v.y, v.z]


def _q(q: Any) -> List[float]:
    """Scalar-first from ROS (x, y, z, w)."""
    return [q.w, q.x, q.y, q.z]


def _ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _up_in_body(q: np.ndarray) -> np.ndarray:
    """R(q)ᵀ ẑ: the reference-frame up direction in body axes, i.e. what tilt is."""
    return rotation_matrix(q)[..., 2, :]


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles between unit vectors, accurate for small angles (atan2 of cross and dot)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


CONING = {'model': 'coning', 'half_angle': 0.5, 'coning_rate': 2.0, 'dt': 0.01,
          'duration': 10.0}
"""Tilt sweeping 0 … 0.5 rad at 2 rad/s: moderate, always changing, never at rest."""


@pytest.fixture(scope='module')
def coning():
    imu, truth = _stream(CONING)
    return imu, truth


def test_rep145_fields(coning):
    imu, truth = coning
    assert len(imu) == 1000
    for msg in imu:
        assert msg.header.frame_id == 'imu_link'
        assert msg.orientation_covariance[0] == -1.0
        # Rates and forces carry no noise model: covariance zero = unknown (REP-145).
        assert list(msg.angular_velocity_covariance) == [0.0] * 9
        assert list(msg.linear_acceleration_covariance) == [0.0] * 9
    assert [_ns(m) for m in imu] == [_ns(m) for m in truth[1:]]


def test_angular_velocity_is_the_mean_rate_over_the_interval_ending_at_the_stamp(coning):
    imu, truth = coning
    dt, big_omega, alpha = CONING['dt'], CONING['coning_rate'], CONING['half_angle']
    t_end = (np.array([_ns(m) for m in imu]) - _ns(truth[0])) * 1e-9
    t_mid = t_end - 0.5 * dt
    # Coning body rate (strapdown-algorithms.md 1.1), written out here.
    amplitude = big_omega * math.sin(alpha)
    omega_mid = np.stack([np.full_like(t_mid, -2 * big_omega * math.sin(0.5 * alpha) ** 2),
                          -amplitude * np.sin(big_omega * t_mid),
                          amplitude * np.cos(big_omega * t_mid)], -1)
    rate = np.array([_v(m.angular_velocity) for m in imu])
    # Midpoint rule: mean − ω(t_mid) = ω''(ξ)·Δt²/24 per axis, |ω''| ≤ Ω²·Ω sin α, in rad/s.
    # A stamp at the interval start, or deg/s, would be off by ≥ |ω'|·Δt ≈ 2e-2 rad/s.
    bound = big_omega ** 2 * amplitude * dt ** 2 / 24 + 64 * EPS
    assert np.all(np.abs(rate - omega_mid) <= bound)


def test_specific_force_is_gravity_up_rotated_into_the_body(coning):
    imu, truth = coning
    q = np.array([_q(m.quaternion) for m in truth[1:]])
    force = np.array([_v(m.linear_acceleration) for m in imu])
    expected = np.einsum('nji,j->ni', rotation_matrix(q), [0.0, 0.0, G])  # R(Λ)ᵀ (0, 0, g)
    # A few roundings of g-sized products (the truth is unit to rounding as well).
    assert np.all(np.abs(force - expected) <= 16 * EPS * G)
    assert np.allclose(np.linalg.norm(force, axis=1), G, rtol=8 * EPS, atol=0)


@pytest.mark.parametrize('values, expected', [
    # Nearly at rest, level: +g up along body z (REP-145), to within g·α.
    ({'model': 'coning', 'half_angle': 1e-6, 'coning_rate': 1e-6}, (0.0, 0.0, G)),
    # Pitched +90° about y (nose down): robot_localization expects −g on x.
    ({'model': 'coning', 'half_angle': math.pi / 2, 'coning_rate': 1e-6}, (-G, 0.0, 0.0)),
])
def test_specific_force_of_known_poses(values, expected):
    imu, _ = _stream({**values, 'dt': 0.01, 'duration': 0.05})
    assert len(imu) == 5
    force = np.array([_v(m.linear_acceleration) for m in imu])
    # The pose moves by at most max(half_angle, rate·t) = 1e-6 rad from the one named.
    assert np.all(np.abs(force - expected) <= 2e-6 * G)


def _madgwick(imu: List[Imu], truth: List[QuaternionStamped], sign: float = 1.0,
              force: np.ndarray = None) -> np.ndarray:
    """Madgwick IMU filter over the stream, Δt from the stamps as imu_filter_madgwick does."""
    flt = Madgwick(gain=MADGWICK_GAIN)
    q = np.array(_q(truth[0].quaternion))
    last = _ns(truth[0])
    out = []
    for k, msg in enumerate(imu):
        stamp = _ns(msg)
        acc = _v(msg.linear_acceleration) if force is None else force[k]
        q = flt.updateIMU(q, np.array(_v(msg.angular_velocity)), sign * np.asarray(acc),
                          dt=(stamp - last) * 1e-9)
        last = stamp
        out.append(q)
    return np.array(out)


def test_madgwick_keeps_the_true_tilt(coning):
    imu, truth = coning
    q_true = np.array([_q(m.quaternion) for m in truth[1:]])
    up_true = _up_in_body(q_true)
    tilt = _angle(up_true, [0.0, 0.0, 1.0])
    assert tilt.max() > 0.45 and tilt.min() < 0.05  # the motion does move gravity in body
    error = _angle(_up_in_body(_madgwick(imu, truth)), up_true)
    # Why this bound: each update steers R(q_{n-1})ᵀẑ toward the accelerometer of tact n,
    # i.e. toward where gravity is one tact later; it turns by |ω|Δt per tact, so the
    # estimate settles within about |ω|·Δt. The normalised gradient step moves q by βΔt per
    # update, 2βΔt in angle, the chatter on top. Yaw is not observable and not checked.
    dt = CONING['dt']
    omega_max = np.linalg.norm([_v(m.angular_velocity) for m in imu], axis=1).max()
    bound = (omega_max + 2 * MADGWICK_GAIN) * dt
    assert error.max() <= bound, (error.max(), bound)


@pytest.mark.parametrize('wrong', ['gravity down', 'R instead of Rᵀ', 'always level'])
def test_madgwick_tilt_check_fails_for_a_wrong_specific_force(coning, wrong):
    """The check above is not vacuous: the usual mistakes break it by far."""
    imu, truth = coning
    q_true = np.array([_q(m.quaternion) for m in truth[1:]])
    force = np.array([_v(m.linear_acceleration) for m in imu])
    if wrong == 'gravity down':
        force = -force
    elif wrong == 'R instead of Rᵀ':
        force = np.einsum('nij,j->ni', rotation_matrix(q_true), [0.0, 0.0, G])
    else:
        force = np.tile([0.0, 0.0, G], (len(imu), 1))
    error = _angle(_up_in_body(_madgwick(imu, truth, force=force)), _up_in_body(q_true))
    omega_max = np.linalg.norm([_v(m.angular_velocity) for m in imu], axis=1).max()
    assert error.max() > 10 * (omega_max + 2 * MADGWICK_GAIN) * CONING['dt']

"""
imu/data's orientation covariance (IntegratorCore): filled, never all zeros, as documented.

The rule (docs/nodes.md, attitude_integrator): diagonal orientation_stddev² plus Σ σ²_ω·Δt² of
the input's angular_velocity_covariance since the last alignment, off-diagonal zero; the
expected values are that sum formed here from the messages' own fields.
"""
from __future__ import annotations

import numpy as np
import pytest
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.models import make_model
from qref_ros.imu.sensor_errors import ImuErrorConfig, SensorTermConfig
from qref_ros.stream import cdr
from qref_ros.stream.processors import EmulatorCore, IntegratorCore

START_NS = 1_700_000_000_000_000_000
FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
DT = 0.01
IMU = cdr.MESSAGES['sensor_msgs/msg/Imu']
DIAGONAL = [0, 4, 8]


def _stream(imu_errors=None, steps: int = 200):
    core = EmulatorCore(make_model('precession', **FIG3), DT, steps * DT, start_ns=START_NS,
                        imu_errors=imu_errors)
    return core.initial_truth(), core.batch(1, steps)


def _published(integrator: IntegratorCore, initial: bytes, batch, input_kind: str):
    integrator.take_truth(*cdr.decode_quaternion_stamped([initial]))
    if input_kind == 'imu':
        stamps, rows = cdr.decode(batch.imu, 'sensor_msgs/msg/Imu')
        out = integrator.take_imu(stamps, rows, ['imu_link'] * len(stamps))
    else:
        stamps, rows = cdr.decode_vector3_stamped(batch.delta)
        out = integrator.take_increments(stamps, rows, ['imu_link'] * len(stamps))
    _, published = cdr.decode(out.imu, 'sensor_msgs/msg/Imu')
    return published


@pytest.mark.parametrize('input_kind', ['delta_angle', 'imu'])
def test_an_ideal_sensor_gives_the_algorithms_own_variance(input_kind):
    initial, batch = _stream()
    published = _published(IntegratorCore(make_algorithm('third_order'), input_kind=input_kind),
                           initial, batch, input_kind)
    covariance = published[:, IMU['orientation_covariance']]
    assert len(covariance) == 200
    assert np.all(covariance[:, DIAGONAL] == 1e-6 ** 2)  # the default orientation_stddev
    assert np.all(np.delete(covariance, DIAGONAL, axis=1) == 0.0)


def test_the_rate_noise_adds_its_random_walk_since_the_alignment():
    noise = ImuErrorConfig(seed=2, gyroscope=SensorTermConfig(noise_density=3e-4))
    initial, batch = _stream(noise)
    stddev = 2e-5
    published = _published(IntegratorCore(make_algorithm('third_order'), input_kind='imu',
                                          orientation_stddev=stddev), initial, batch, 'imu')
    _, raw = cdr.decode(batch.imu, 'sensor_msgs/msg/Imu')
    rate_variance = raw[:, IMU['angular_velocity_covariance']][:, DIAGONAL]
    assert np.all(rate_variance == (3e-4) ** 2 / DT)  # N²/Δt per sample
    # After k samples, each Δt apart: σ² + k·(N²/Δt)·Δt² = σ² + k·N²·Δt (angle random walk).
    k = np.arange(1, 201)[:, None]
    want = stddev ** 2 + np.cumsum(rate_variance * DT ** 2, axis=0)
    got = published[:, IMU['orientation_covariance']][:, DIAGONAL]
    np.testing.assert_allclose(got, want, rtol=64 * np.finfo(float).eps)
    np.testing.assert_allclose(got, np.broadcast_to(stddev ** 2 + k * (3e-4) ** 2 * DT, got.shape),
                               rtol=1e-9)


def test_a_gap_re_aligns_and_restarts_the_walk():
    noise = ImuErrorConfig(seed=2, gyroscope=SensorTermConfig(noise_density=3e-4))
    initial, batch = _stream(noise)
    integrator = IntegratorCore(make_algorithm('first_order'), input_kind='imu')
    integrator.set_tact(round(DT * 1e9))
    integrator.take_truth(*cdr.decode_quaternion_stamped([initial]))
    integrator.take_truth(*cdr.decode_quaternion_stamped(batch.truth))
    stamps, rows = cdr.decode(batch.imu, 'sensor_msgs/msg/Imu')
    kept = np.r_[0:100, 110:200]  # tacts 101 … 110 lost
    out = integrator.take_imu(stamps[kept], rows[kept], ['imu_link'] * len(kept))
    _, published = cdr.decode(out.imu, 'sensor_msgs/msg/Imu')
    walk = published[:, IMU['orientation_covariance']][:, 0] - 1e-12
    step = (3e-4) ** 2 * DT
    np.testing.assert_allclose(walk[99], 100 * step, rtol=1e-9)
    np.testing.assert_allclose(walk[100], 1 * step, rtol=1e-9)  # re-aligned at the truth
    assert integrator.status().realignments == 1


def test_not_reported_rate_covariance_adds_nothing_and_a_bad_stddev_is_refused():
    initial, batch = _stream(steps=20)
    stamps, rows = cdr.decode(batch.imu, 'sensor_msgs/msg/Imu')
    rows[:, IMU['angular_velocity_covariance']] = cdr.NOT_REPORTED  # REP-145: −1, not given
    integrator = IntegratorCore(make_algorithm('third_order'), input_kind='imu')
    integrator.take_truth(*cdr.decode_quaternion_stamped([initial]))
    out = integrator.take_imu(stamps, rows, ['imu_link'] * len(stamps))
    _, published = cdr.decode(out.imu, 'sensor_msgs/msg/Imu')
    assert np.all(published[:, IMU['orientation_covariance']][:, DIAGONAL] == 1e-12)
    for bad in (-1e-3, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='orientation_stddev = .* is not allowed'):
            IntegratorCore(make_algorithm('third_order'), orientation_stddev=bad)

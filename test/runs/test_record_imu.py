"""
``qref record``'s delta velocity, its accelerometer errors and an IMU off the rotation centre.

The bags are read back by ``rosbags`` and by ``mcap`` with ``mcap_ros2``'s decoder; the
references are written out here: the quaternion (3) and the body rate (6) of Plaksiy (2013)
with the derivative of (6) by hand, the specific force as the third row of the rotation matrix
(support.rotations) times g, every tact integral by scipy's adaptive quadrature (``quad_vec``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Tuple

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from qref_ros.cli import main as cli
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from scipy.integrate import quad_vec
from support.rotations import rotation_matrix

G = 9.80665
EPS = np.finfo(float).eps
DT, STEPS = 0.01, 300
START_NS = 1_000_000_000_000
FAST = {'k1': 0.7, 'k2': -1.3, 'k3': 0.4, 'xi': -0.28, 'eta': 0.96}
"""A fast precession (|ω| ≈ 3 rad/s): the lever arm's terms are large."""
LEVER_ARM = (0.3, -0.2, 0.1)
K1, K2, K3, XI, ETA = (FAST[k] for k in ('k1', 'k2', 'k3', 'xi', 'eta'))
A, B = ETA * (2 * K1 + XI * K2 + XI * K3), 0.5 * ETA * (K2 + K3)
FS, FM, FP = K2 - K3, 2 * K1 - K2 + K3, 2 * K1 + K2 - K3
W3, H3 = 2 * XI * K1 + K2 + XI ** 2 * K2 - ETA ** 2 * K3, K2 - XI ** 2 * K2 + ETA ** 2 * K3


def force_at(t: float) -> np.ndarray:
    """R(Λ(t))ᵀ (0, 0, g) of the quaternion (3): g times the third row of R(Λ)."""
    s1, c1, s2, c2 = np.sin(K1 * t), np.cos(K1 * t), np.sin(K2 * t), np.cos(K2 * t)
    q = [c1 * c2 - XI * s1 * s2, ETA * s1 * np.cos(K3 * t), ETA * s1 * np.sin(K3 * t),
         c1 * s2 + XI * s1 * c2]
    return G * rotation_matrix(np.array(q))[2]


def rate_at(t: float) -> Tuple[np.ndarray, np.ndarray]:
    """ω(t) of (6) and its derivative ω̇(t)."""
    bm, bp = B * (1 - XI), B * (1 + XI)
    omega = np.array([A * np.cos(FS * t) + bm * np.cos(FM * t) - bp * np.cos(FP * t),
                      -A * np.sin(FS * t) + bm * np.sin(FM * t) + bp * np.sin(FP * t),
                      W3 + H3 * np.cos(2 * K1 * t)])
    dot = np.array([-A * FS * np.sin(FS * t) - bm * FM * np.sin(FM * t) + bp * FP * np.sin(FP * t),
                    -A * FS * np.cos(FS * t) + bm * FM * np.cos(FM * t) + bp * FP * np.cos(FP * t),
                    -2 * K1 * H3 * np.sin(2 * K1 * t)])
    return omega, dot


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def lever_arm_term(t: float) -> np.ndarray:
    """ω̇ × r + ω × (ω × r) at t."""
    omega, dot = rate_at(t)
    return _cross(dot, LEVER_ARM) + _cross(omega, _cross(omega, LEVER_ARM))


def tact_integral(f, n: int, epsabs: float = 1e-17) -> np.ndarray:
    """∫ f over [t_{n−1}, t_n] (adaptive Gauss–Kronrod, to 1e-14 of its norm)."""
    return quad_vec(f, (n - 1) * DT, n * DT, epsabs=epsabs, epsrel=1e-14)[0]


def _record(bag: Path, *extra: str) -> Path:
    argv = ['record', '--bag', str(bag), '--dt', str(DT), '--duration', str(STEPS * DT),
            '--start-time', str(START_NS / 1e9), '--quiet',
            *sum(([f'--{k}', repr(v)] for k, v in FAST.items()), []), *extra]
    assert cli.main(argv) == 0
    return bag


def _rosbags(bag: Path) -> Dict[str, List]:
    store = get_typestore(Stores.ROS2_JAZZY)
    out: Dict[str, List] = {}
    with Reader(bag) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                store.deserialize_cdr(raw, connection.msgtype))
    return out


def _mcap(bag: Path) -> Dict[str, List]:
    (path,) = bag.glob('*.mcap')
    out: Dict[str, List] = {}
    with path.open('rb') as stream:
        for _, channel, _, decoded in make_reader(
                stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out.setdefault(channel.topic, []).append(decoded)
    return out


def _vectors(messages, field: str) -> np.ndarray:
    return np.array([[getattr(m, field).x, getattr(m, field).y, getattr(m, field).z]
                     for m in messages])


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    folder = tmp_path_factory.mktemp('record_imu')
    errors = folder / 'accelerometer.yaml'
    errors.write_text('seed: 5\naccelerometer:\n  noise_density: 4.0e-3\n  random_walk: 6.0e-3\n'
                      '  bias: [0.01, 0.0, -0.02]\n  scale_misalignment: [5e-4, 0, 0, 0, -3e-4,'
                      ' 0, 0, 0, 2e-4]\n  resolution: 1.0e-3\n')
    return {'ideal': _record(folder / 'ideal'),
            'lever': _record(folder / 'lever', '--lever-arm', ','.join(map(str, LEVER_ARM))),
            'errors': _record(folder / 'errors', '--imu', str(errors))}


@pytest.mark.parametrize('read', [_rosbags, _mcap], ids=['rosbags', 'mcap_ros2'])
def test_delta_velocity_of_an_ideal_sensor_is_the_integral_of_the_specific_force(bags, read):
    messages = read(bags['ideal'])
    velocity = messages['/imu/delta_velocity']
    assert len(velocity) == STEPS
    stamps = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m in velocity]
    assert stamps == [START_NS + n * 10 ** 7 for n in range(1, STEPS + 1)]
    assert {m.header.frame_id for m in velocity} == {'imu_link'}
    got = _vectors(velocity, 'vector')
    for n in range(1, STEPS + 1):
        want = tact_integral(force_at, n)
        assert np.max(np.abs(got[n - 1] - want)) <= 1e-12 * np.linalg.norm(want), n
    # linear_acceleration is the same tact mean, Δv/Δt.
    force = _vectors(messages['/imu/data_raw'], 'linear_acceleration')
    assert np.array_equal(force, got / DT)


def test_with_accelerometer_errors_delta_velocity_is_the_published_mean_force(bags):
    messages = _mcap(bags['errors'])
    velocity = _vectors(messages['/imu/delta_velocity'], 'vector')
    force = _vectors(messages['/imu/data_raw'], 'linear_acceleration')
    # Δṽ = f̃·Δt: one rounding each way.
    assert np.all(np.abs(velocity / DT - force) <= 2 * EPS * np.abs(force))
    ideal = _vectors(_mcap(bags['ideal'])['/imu/delta_velocity'], 'vector')
    error = velocity - ideal
    # The errors are there (white noise of 4e-3/√Δt m/s² per sample, bias 1e-2 m/s² on x)...
    assert np.std(error[:, 1] / DT) > 0.02 and abs(np.mean(error[:, 0] / DT) - 0.01) < 0.01
    # ... and quantised with the resolution 1e-3 m/s² on the mean force.
    assert np.allclose(force / 1e-3, np.round(force / 1e-3), rtol=0, atol=1e-6)
    # The truth and the gyro stay as the ideal run's.
    for topic in ('/truth/orientation', '/imu/delta_angle'):
        assert _vectors_or_quaternions(messages[topic]) == _vectors_or_quaternions(
            _mcap(bags['ideal'])[topic])


def _vectors_or_quaternions(messages) -> list:
    field = 'vector' if hasattr(messages[0], 'vector') else 'quaternion'
    return [(getattr(m, field).x, getattr(m, field).y, getattr(m, field).z) for m in messages]


def test_the_imu_at_a_lever_arm_reads_the_rigid_body_terms_more(bags):
    centred, lever = _rosbags(bags['ideal']), _rosbags(bags['lever'])
    difference = (_vectors(lever['/imu/data_raw'], 'linear_acceleration')
                  - _vectors(centred['/imu/data_raw'], 'linear_acceleration'))
    for n in range(1, STEPS + 1):
        # The tact mean of ω̇ × r + ω × (ω × r) (≈ 3 m/s²·Δt: 1e-15 is 3e-14 of it).
        want = tact_integral(lever_arm_term, n, epsabs=1e-15) / DT
        assert np.linalg.norm(difference[n - 1] - want) <= 1e-8 * np.linalg.norm(want), n
    assert np.linalg.norm(difference, axis=1).min() > 0.5  # |ω|²|r| ≈ 3 m/s²: not noise
    # The truth stays the body's, the gyro too (a rigid body turns alike everywhere).
    for topic in ('/truth/orientation', '/imu/delta_angle'):
        assert _vectors_or_quaternions(lever[topic]) == _vectors_or_quaternions(centred[topic])


def test_reproduce_takes_the_lever_arm_from_the_description_and_refuses_another(bags, tmp_path):
    from qref_ros.bag.description import bag_description

    source = bags['lever']
    assert bag_description(source).lever_arm == list(LEVER_ARM)
    copy = tmp_path / 'copy'
    assert cli.main(['record', '--reproduce', str(source), '--bag', str(copy), '--quiet']) == 0
    original, again = _rosbags(source), _rosbags(copy)
    for topic, field in (('/imu/data_raw', 'linear_acceleration'),
                         ('/imu/delta_velocity', 'vector')):
        assert np.array_equal(_vectors(again[topic], field), _vectors(original[topic], field))
    # The sensor is fixed by the bag: another lever arm is refused, nothing is written.
    assert cli.main(['record', '--reproduce', str(source), '--bag', str(tmp_path / 'x'),
                     '--lever-arm', '0,0,0', '--quiet']) == 2
    assert not (tmp_path / 'x').exists()

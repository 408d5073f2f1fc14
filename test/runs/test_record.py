"""qref record: vectorised CDR equals rclpy's, and the bag read back by rosbags equals the core."""
import json
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
import pytest
from qref_ros.cli import main as cli
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.drift import error_vector, summarize
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream
from qref_ros.ros import conversions
from qref_ros.stream import cdr
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores

FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
START_NS = 1_700_000_000_123_456_789
FRAMES = ['', 'a', 'imu_link', 'odom', 'inertial', 'body', 'base_link_7', 'x' * 13, 'ümlaut']


def _masked(layout: cdr.StampedLayout, data: bytes) -> bytes:
    """Zero the alignment padding (Fast CDR leaves it uninitialised)."""
    out = bytearray(data)
    header_end = 16 + len(layout.frame_id.encode()) + 1
    out[header_end:layout.data_offset] = bytes(layout.data_offset - header_end)
    return bytes(out)


@pytest.mark.parametrize('frame_id', FRAMES)
def test_cdr_equals_rclpy_serialization(frame_id):
    rng = np.random.default_rng(len(frame_id))
    n = 300
    stamps = rng.integers(0, 2 ** 31 * 10 ** 9, n)
    vec, q, force = rng.normal(size=(n, 3)), rng.normal(size=(n, 4)), rng.normal(size=(n, 3))
    cov = rng.normal(size=(n, 3, 9))
    v3 = cdr.encode_vector3_stamped(stamps, frame_id, vec)
    qs = cdr.encode_quaternion_stamped(stamps, frame_id, q)
    imu = cdr.encode_imu(stamps, frame_id, q, vec, force, cov[:, 0], cov[:, 1], cov[:, 2])
    layouts = [cdr.StampedLayout(frame_id, k) for k in (3, 4, cdr.IMU_DOUBLES)]
    for i in range(n):
        s = int(stamps[i])
        msg_imu = conversions.imu(s, frame_id, q[i], vec[i], force[i], cov[i, 0], cov[i, 1],
                                  cov[i, 2])
        refs = [conversions.vector3_stamped(s, frame_id, vec[i]),
                conversions.quaternion_stamped(s, frame_id, q[i]), msg_imu]
        for layout, ours, ref in zip(layouts, (v3[i], qs[i], imu[i]), refs):
            assert ours == _masked(layout, serialize_message(ref))
            assert deserialize_message(ours, type(ref)) == ref


def test_cdr_decode_round_trip():
    rng = np.random.default_rng(3)
    stamps = rng.integers(0, 2 ** 31 * 10 ** 9, 50)
    vec, q = rng.normal(size=(50, 3)), rng.normal(size=(50, 4))
    got_s, got_v = cdr.decode_vector3_stamped(cdr.encode_vector3_stamped(stamps, 'f', vec))
    assert np.array_equal(got_s, stamps) and np.array_equal(got_v, vec)
    mixed = [serialize_message(conversions.quaternion_stamped(int(s), 'x' * (i % 5), q[i]))
             for i, s in enumerate(stamps)]
    got_s, got_q = cdr.decode_quaternion_stamped(mixed)
    assert np.array_equal(got_s, stamps) and np.array_equal(got_q, q)


def test_diagnostic_array_cdr_equals_rclpy():
    rng = np.random.default_rng(5)
    for _ in range(200):
        statuses = [(int(rng.integers(0, 4)), *('n' * int(rng.integers(0, 6)) for _ in range(3)),
                     [('k' * int(rng.integers(0, 7)), 'ü' * int(rng.integers(0, 9)))
                      for _ in range(rng.integers(0, 5))]) for _ in range(rng.integers(0, 4))]
        stamp, frame_id = int(rng.integers(0, 2 ** 31 * 10 ** 9)), 'f' * int(rng.integers(0, 5))
        ref = DiagnosticArray(status=[DiagnosticStatus(
            level=bytes([level]), name=name, message=message, hardware_id=hardware,
            values=[KeyValue(key=k, value=v) for k, v in values])
            for level, name, message, hardware, values in statuses])
        ref.header.stamp = conversions.time_from_ns(stamp)
        ref.header.frame_id = frame_id
        ours = cdr.encode_diagnostic_array(stamp, frame_id, statuses)
        assert len(ours) == len(serialize_message(ref))
        assert deserialize_message(ours, DiagnosticArray) == ref


def test_cdr_refuses_out_of_range_stamps():
    with pytest.raises(ValueError, match='builtin_interfaces/Time'):
        cdr.encode_vector3_stamped([2 ** 31 * 10 ** 9], 'f', np.zeros((1, 3)))


def _record(capsys, bag: Path, *argv) -> dict:
    code = cli.main(['record', '--bag', str(bag), '--start-time', '1700000000.123456789',
                     '--quiet', '--json', *map(str, argv)])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Record 30 s at Δt = 0.01 s of the figure 3 case; return it with its core reference."""
    bag = tmp_path_factory.mktemp('rec') / 'bag'
    code = cli.main(['record', '--bag', str(bag), '--start-time', '1700000000.123456789',
                     '--dt', '0.01', '--duration', '30', '--quiet',
                     *sum(([f'--{k}', str(v)] for k, v in FIG3.items()), [])])
    assert code == 0
    model = make_model('precession', **FIG3)
    stream = GyroStream(model, 0.01, 1_700_000_000_123_456_789, 30.0)
    batch = stream.batch(1, 3000)
    q0 = stream.initial_truth()
    estimate = make_algorithm('third_order').integrate(batch.increment, q0)
    return bag, stream, batch, q0, estimate


def test_rosbags_reads_record(recorded):
    bag, stream, batch, q0, estimate = recorded
    store = get_typestore(Stores.ROS2_JAZZY)
    expected = {'/truth/orientation': 3001, '/attitude/orientation': 3000,
                '/imu/data_raw': 3000, '/imu/delta_angle': 3000, '/imu/data': 3000,
                '/drift/error': 3000, '/drift/status': 30}
    with Reader(bag) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgcount for t, c in conns.items()} == expected
        assert conns['/imu/data_raw'].msgtype == 'sensor_msgs/msg/Imu'
        assert conns['/drift/status'].msgtype == 'diagnostic_msgs/msg/DiagnosticArray'
        rows = {topic: [] for topic in expected}
        for conn, log_ns, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            assert stamp == log_ns
            rows[conn.topic].append(msg)
    truth = rows['/truth/orientation']
    stamps = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m in truth]
    assert stamps == [stream.stamp_ns(n) for n in range(3001)]
    xyzw = np.array([[m.quaternion.x, m.quaternion.y, m.quaternion.z, m.quaternion.w]
                     for m in truth])
    assert np.array_equal(xyzw[0], np.roll(q0, -1))
    assert np.array_equal(xyzw[1:], np.roll(batch.truth, -1, axis=1))
    delta = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in rows['/imu/delta_angle']])
    assert np.array_equal(delta, batch.increment)
    raw = rows['/imu/data_raw']
    assert np.array_equal([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                           for m in raw], batch.rate)
    assert np.array_equal([[m.linear_acceleration.x, m.linear_acceleration.y,
                            m.linear_acceleration.z] for m in raw], batch.specific_force)
    assert all(m.orientation_covariance[0] == -1.0 and m.header.frame_id == 'imu_link'
               for m in raw)
    att = np.array([[m.quaternion.w, m.quaternion.x, m.quaternion.y, m.quaternion.z]
                    for m in rows['/attitude/orientation']])
    assert np.array_equal(att, estimate)
    imu = rows['/imu/data']
    assert np.array_equal([[m.orientation.w, m.orientation.x, m.orientation.y,
                            m.orientation.z] for m in imu], estimate)
    assert imu[0].linear_acceleration_covariance[0] == -1.0
    error = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in rows['/drift/error']])
    np.testing.assert_allclose(error, error_vector(estimate, batch.truth), rtol=0, atol=1e-15)
    assert rows['/drift/error'][0].header.frame_id == 'inertial'
    status = rows['/drift/status']
    assert [s.header.stamp.sec for s in status] == [1_700_000_000 + k for k in range(1, 31)]
    values = {v.key: v.value for v in status[-1].status[0].values}
    assert int(values['matched']) == 3000 and int(values['pending_truth']) == 1
    assert values['recorded /drift/error'] == '3000'


def test_status_values_equal_an_independent_fit(recorded):
    """Each drift/status: counts of the tacts so far, drift = np.polyfit of the errors so far."""
    from qref_ros.bag import iter_messages

    bag, stream, batch, q0, estimate = recorded
    errors = error_vector(estimate, batch.truth)
    statuses = [deserialize_message(data, DiagnosticArray)
                for _, _, _, data in iter_messages(bag, ['/drift/status'])]
    assert len(statuses) == 30
    for k, msg in enumerate(statuses, start=1):
        got = {v.key: v.value for v in msg.status[0].values}
        n = 100 * k  # tacts (= updates of third_order) up to model second k
        assert (int(got['matched']), int(got['pending_truth']), int(got['segment_samples'])) \
            == (n, 1, n)
        assert got['unmatched_truth'] == got['unmatched_estimate'] == got['restarts'] == '0'
        assert int(got['recorded /imu/delta_angle']) == n
        assert int(got['recorded /drift/status']) == k - 1
        t = (batch.stamp_ns[:n] - batch.stamp_ns[0]) * 1e-9
        slope = np.polyfit(t, errors[:n], 1)[0]
        rates = np.array([float(got[f'drift_rate_{a}_rad_s']) for a in 'xyz'])
        # The fit's sums carry ~n ε relative rounding: compare to the largest slope component.
        np.testing.assert_allclose(rates, slope, rtol=0, atol=1e-9 * np.abs(slope).max())
        assert float(got['max_error_rad']) == pytest.approx(
            np.linalg.norm(errors[:n], axis=1).max(), rel=1e-12)
        assert msg.status[0].message == '%.6g deg/h' % float(got['drift_rate_deg_h'])


def test_bag_info_drift_equals_core(recorded, capsys):
    bag, stream, batch, q0, estimate = recorded
    assert cli.main(['bag-info', str(bag), '--json']) == 0
    info = json.loads(capsys.readouterr().out)
    assert info['message_count'] == 3001 + 5 * 3000 + 30 and info['complete']
    assert info['topics']['/imu/data']['type'] == 'sensor_msgs/msg/Imu'
    assert info['duration_ns'] == 30 * 10 ** 9
    ref = summarize(np.arange(1, 3001) * 0.01, error_vector(estimate, batch.truth))
    drift = info['drift']
    assert drift['frame'] == 'inertial' and drift['samples'] == 3000 and drift['steps'] == 3000
    np.testing.assert_allclose(drift['drift_rate_rad_s'], ref.drift_rate_rad_s, rtol=1e-7,
                               atol=1e-22)
    for key in ('max_error_rad', 'harmonic_amplitude_rad', 'drift_rate_deg_h'):
        assert drift[key] == pytest.approx(getattr(ref, key), rel=1e-7), key
    assert drift['duration'] == pytest.approx(30.0)
    assert cli.main(['bag-info', str(bag)]) == 0
    text = capsys.readouterr().out
    assert '/drift/error' in text and 'harmonic ampl.' in text


def test_window_algorithm_and_compression(tmp_path, capsys):
    got = _record(capsys, tmp_path / 'two', '--dt', 0.5, '--duration', 10, '--algorithm',
                  'two_sample', '--compression', 'zstd', '--frame', 'body')
    assert got['counts']['/attitude/orientation'] == 10
    assert got['counts']['/imu/delta_angle'] == 20
    assert got['counts']['/drift/status'] == 10
    with Reader(tmp_path / 'two') as reader:
        assert reader.message_count == got['messages'] == 21 + 20 + 20 + 10 * 3 + 10
        stamps = [log for conn, log, _ in reader.messages()
                  if conn.topic == '/attitude/orientation']
    assert stamps == [START_NS + k * 10 ** 9 for k in range(1, 11)]


def test_overwrite_and_repair(tmp_path, capsys):
    bag = tmp_path / 'cut'
    _record(capsys, bag, '--dt', 0.01, '--duration', 20)
    again = _record(capsys, bag, '--dt', 0.01, '--duration', 20, '--overwrite')
    mcap = bag / 'cut_0.mcap'
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size * 2 // 3])
    # A finished bag cut afterwards has lost data (metadata.yaml lists it all): exit 1.
    assert cli.main(['bag-repair', str(bag), '--json']) == 1
    report = json.loads(capsys.readouterr().out)
    assert 0 < report['recovered_messages'] < again['messages']
    assert report['messages_lost'] == again['messages'] - report['recovered_messages']
    assert report['complete'] and report['problems']
    assert report['drift']['samples'] == report['topics']['/drift/error']['count']
    assert cli.main(['bag-repair', str(bag)]) == 0
    assert 'nothing to repair' in capsys.readouterr().out

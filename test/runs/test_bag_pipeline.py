"""
``qref run`` end to end over DDS, its bag read back by two readers independent of this code.

One run (module fixture): paper figure 3's model, Δt = 0.01 s, 10 s of model time, fast
clock. The bag is opened with ``rosbags`` (rosbag2 reader, Jazzy typestore) and with the
``mcap`` reader plus ``mcap_ros2``'s decoder; topics, types, counts, metadata.yaml, QoS and
the numbers must be what was published, i.e. the core's.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
from typing import Any, Dict

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from qref_ros.config import load_parameter_file
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.drift import error_vector
from qref_ros.core.models import make_model
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
import yaml

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / 'config' / 'paper_fig3.yaml'
DT, DURATION = 0.01, 10.0
DT_NS = 10_000_000
STEPS = 1000
EPS = np.finfo(float).eps
SHARE = Path(sys.prefix) / 'share'
TYPES = {
    '/imu/data_raw': 'sensor_msgs/msg/Imu',
    '/imu/delta_angle': 'geometry_msgs/msg/Vector3Stamped',
    '/imu/delta_velocity': 'geometry_msgs/msg/Vector3Stamped',
    '/truth/orientation': 'geometry_msgs/msg/QuaternionStamped',
    '/attitude/orientation': 'geometry_msgs/msg/QuaternionStamped',
    '/imu/data': 'sensor_msgs/msg/Imu',
    '/drift/error': 'geometry_msgs/msg/Vector3Stamped',
    '/drift/status': 'diagnostic_msgs/msg/DiagnosticArray',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}
COUNTS = {'/imu/data_raw': STEPS, '/imu/delta_angle': STEPS, '/imu/delta_velocity': STEPS,
          '/truth/orientation': STEPS + 1, '/attitude/orientation': STEPS, '/imu/data': STEPS,
          '/drift/error': STEPS}
"""What the emulator and the nodes after it published; drift/status and /diagnostics are
once a second."""


def _installed_hash(type_name: str) -> str:
    """RIHS01 hash of a type from the .json its wheel installs (share/<pkg>/msg/<T>.json)."""
    package, _, name = type_name.split('/')
    data = json.loads((SHARE / package / 'msg' / f'{name}.json').read_text())
    return next(h['hash_string'] for h in data['type_hashes'] if h['type_name'] == type_name)


@pytest.fixture(scope='module')
def run(tmp_path_factory) -> Dict[str, Any]:
    out = tmp_path_factory.mktemp('qref_run')
    bag = out / 'bag'
    proc = subprocess.run(
        [sys.executable, '-m', 'qref_ros', 'run', '--config', str(CONFIG), '--dt', str(DT),
         '--duration', str(DURATION), '--clock', 'fast', '--bag', str(bag), '--quiet'],
        cwd=out, env=dict(os.environ), capture_output=True, text=True, timeout=180)
    return {'proc': proc, 'bag': bag, 'out': out}


@pytest.fixture(scope='module')
def rosbags_read(run) -> Dict[str, Any]:
    """Every message decoded by rosbags, by topic: (log time, message)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(run['bag']) as reader:
        connections = {c.topic: c for c in reader.connections}
        messages: Dict[str, list] = {topic: [] for topic in connections}
        for connection, stamp, raw in reader.messages():
            messages[connection.topic].append(
                (stamp, store.deserialize_cdr(raw, connection.msgtype)))
        summary = {'message_count': reader.message_count, 'start_time': reader.start_time,
                   'end_time': reader.end_time, 'duration': reader.duration}
    return {'connections': connections, 'messages': messages, 'summary': summary}


@pytest.fixture(scope='module')
def mcap_read(run) -> Dict[str, Any]:
    """Every message decoded by mcap_ros2, by topic, plus header, schemas and channels."""
    (path,) = sorted(run['bag'].glob('*.mcap'))
    with path.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        messages: Dict[str, list] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
    return {'header': header, 'summary': summary, 'messages': messages}


def _ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _v(v: Any) -> list:
    return [v.x, v.y, v.z]


def _q(q: Any) -> list:
    """Scalar first from the message's (x, y, z, w)."""
    return [q.w, q.x, q.y, q.z]


def test_qref_run_exits_0_and_reports(run):
    proc = run['proc']
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert str(run['bag']) in proc.stdout
    assert 'drift rate' in proc.stdout
    assert (run['out'] / 'bag_drift.png').stat().st_size > 0


def test_metadata_yaml(run, rosbags_read):
    meta = yaml.safe_load((run['bag'] / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert (info['compression_format'], info['compression_mode']) == ('', '')
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == set(TYPES)
    for name, entry in topics.items():
        topic = entry['topic_metadata']
        assert topic['type'] == TYPES[name]
        assert topic['serialization_format'] == 'cdr'
        assert topic['type_description_hash'] == _installed_hash(TYPES[name])
        qos = topic['offered_qos_profiles']
        assert isinstance(qos, list) and len(qos) == 1, name
        assert qos[0]['history'] == 'keep_last' and qos[0]['durability'] == 'volatile'
        assert qos[0]['reliability'] == 'reliable' and qos[0]['depth'] >= 1
        assert qos[0]['liveliness'] == 'automatic'
        assert qos[0]['avoid_ros_namespace_conventions'] is False
        if name in COUNTS:
            assert entry['message_count'] == COUNTS[name], name
    total = sum(t['message_count'] for t in topics.values())
    assert info['message_count'] == total == rosbags_read['summary']['message_count']
    assert topics['/drift/status']['message_count'] >= 1
    (file_entry,) = info['files']
    assert info['relative_file_paths'] == [file_entry['path']]
    assert (run['bag'] / file_entry['path']).is_file()
    assert file_entry['message_count'] == total
    log_times = [t for msgs in rosbags_read['messages'].values() for t, _ in msgs]
    assert info['starting_time']['nanoseconds_since_epoch'] == min(log_times)
    assert info['duration']['nanoseconds'] == max(log_times) - min(log_times)
    assert file_entry['starting_time'] == info['starting_time']
    assert file_entry['duration'] == info['duration']


def test_rosbags_topics_types_and_counts(rosbags_read):
    connections = rosbags_read['connections']
    assert {topic: c.msgtype for topic, c in connections.items()} == TYPES
    counts = {topic: len(m) for topic, m in rosbags_read['messages'].items()}
    assert {topic: counts[topic] for topic in COUNTS} == COUNTS
    for connection in connections.values():
        assert connection.msgcount == counts[connection.topic]
        qos = connection.ext.offered_qos_profiles
        assert len(qos) == 1 and qos[0].reliability.name.lower() == 'reliable'


def test_mcap_header_schemas_channels_and_counts(mcap_read, rosbags_read):
    assert mcap_read['header'].profile == 'ros2'
    summary = mcap_read['summary']
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == set(TYPES)
    for topic, channel in channels.items():
        schema = summary.schemas[channel.schema_id]
        assert (schema.name, schema.encoding) == (TYPES[topic], 'ros2msg')
        assert channel.message_encoding == 'cdr'
        assert channel.metadata['topic_type_hash'] == _installed_hash(TYPES[topic])
        qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
        assert isinstance(qos, list) and qos[0]['reliability'] == 'reliable'
        assert qos[0]['history'] == 'keep_last'
    counts = {topic: len(m) for topic, m in mcap_read['messages'].items()}
    assert counts == {topic: len(m) for topic, m in rosbags_read['messages'].items()}
    assert summary.statistics.message_count == sum(counts.values())
    assert {channels[t].id: n for t, n in counts.items()} == dict(
        summary.statistics.channel_message_counts)


@pytest.fixture(scope='module')
def core() -> Dict[str, Any]:
    """Compute the core's numbers for the run: increments, truth, third-order attitude."""
    params = load_parameter_file(CONFIG)
    model = make_model(params.pop('model'), **params)
    increments = model.increments(DT, STEPS)
    truth = model.quaternion(np.arange(STEPS + 1) * DT)
    attitude = make_algorithm('third_order').integrate(increments, truth[0])
    return {'increments': increments, 'truth': truth, 'attitude': attitude}


@pytest.mark.parametrize('reader', ['rosbags', 'mcap_ros2'])
def test_bag_numbers_equal_the_core(reader, rosbags_read, mcap_read, core):
    messages = (rosbags_read if reader == 'rosbags' else mcap_read)['messages']
    truth = [m for _, m in messages['/truth/orientation']]
    start = _ns(truth[0])
    stamps = start + np.arange(STEPS + 1) * DT_NS
    for topic in COUNTS:
        msgs = messages[topic]
        expected = stamps if topic == '/truth/orientation' else stamps[1:]
        # Header stamps start + n·Δt in exact ns; logged at the header stamp (model time).
        assert [_ns(m) for _, m in msgs] == expected.tolist(), topic
        assert [t for t, _ in msgs] == expected.tolist(), topic

    delta = np.array([_v(m.vector) for _, m in messages['/imu/delta_angle']])
    assert np.array_equal(delta, core['increments'])
    raw = [m for _, m in messages['/imu/data_raw']]
    assert np.array_equal([_v(m.angular_velocity) for m in raw], core['increments'] / DT)
    assert all(m.header.frame_id == 'imu_link' and m.orientation_covariance[0] == -1.0
               for m in raw)
    # (x, y, z, w) in the message, scalar first in the core.
    assert np.array_equal([_q(m.quaternion) for m in truth], core['truth'])

    attitude = np.array([_q(m.quaternion) for _, m in messages['/attitude/orientation']])
    bound = 4 * EPS * np.arange(1, STEPS + 1)[:, None]  # stepper vs batch, test_algorithms
    assert np.all(np.abs(attitude - core['attitude']) <= bound)
    imu = [m for _, m in messages['/imu/data']]
    assert np.array_equal([_q(m.orientation) for m in imu], attitude)

    error = np.array([_v(m.vector) for _, m in messages['/drift/error']])
    per_message = np.array([error_vector(a, b) for a, b in zip(attitude, core['truth'][1:])])
    assert np.array_equal(error, per_message)
    scratch = error_vector(core['attitude'], core['truth'][1:])
    assert np.all(np.abs(error - scratch) <= 2 * bound + 4 * EPS * np.abs(scratch))

    velocity = np.array([_v(m.vector) for _, m in messages['/imu/delta_velocity']])
    assert [m.header.frame_id for _, m in messages['/imu/delta_velocity']] == ['imu_link'] * STEPS
    # linear_acceleration is the tact mean Δv/Δt of the same message stream.
    assert np.array_equal([_v(m.linear_acceleration) for m in raw], velocity / DT)

    status = [m for _, m in messages['/drift/status']]
    last = {kv.key: kv.value for kv in status[-1].status[0].values}
    assert last['matched'] == str(STEPS)
    assert last['unmatched_truth'] == last['unmatched_estimate'] == '0'
    assert float(last['max_error_rad']) == pytest.approx(
        np.linalg.norm(error, axis=1).max(), rel=4 * EPS)


@pytest.mark.parametrize('reader', ['rosbags', 'mcap_ros2'])
def test_diagnostics_in_the_bag_name_each_node_as_diagnostic_updater_does(
        reader, rosbags_read, mcap_read):
    messages = (rosbags_read if reader == 'rosbags' else mcap_read)['messages']
    statuses: Dict[str, list] = {}
    for _, array in messages['/diagnostics']:
        for status in array.status:
            statuses.setdefault(status.name, []).append(status)
    # Each node reports once a wall second and the evaluator records only after the first
    # truth: a fast run of about a second may hold no report of the integrator or the
    # evaluator, but always the emulator's (its last one goes out as it finishes).
    assert 'gyro_emulator: imu stream' in statuses
    assert set(statuses) <= {'gyro_emulator: imu stream', 'attitude_integrator: attitude',
                             'drift_evaluator: drift'}
    emulator = statuses['gyro_emulator: imu stream']
    assert {s.hardware_id for s in emulator} == {'qref_ros/precession'}
    values = [{kv.key: kv.value for kv in s.values} for s in emulator]
    # Fast mode: a rate achieved, no rate to keep (expected 0), nothing late.
    assert all(float(v['rate_hz']) > 0 for v in values[1:])
    assert {v['expected_rate_hz'] for v in values} == {'0.0'} and {v['clock'] for v in values} \
        == {'fast'}
    levels = {int.from_bytes(s.level, 'little') if isinstance(s.level, bytes) else int(s.level)
              for group in statuses.values() for s in group}
    assert levels == {0}
    for evaluator in statuses.get('drift_evaluator: drift', [])[-1:]:
        drift = {kv.key for kv in messages['/drift/status'][-1][1].status[0].values}
        assert {kv.key for kv in evaluator.values} == drift
    for integrator in statuses.get('attitude_integrator: attitude', []):
        assert integrator.hardware_id == 'qref_ros/third_order'


def test_bag_info_names_what_ran_and_how_it_ended(run):
    """bag-info of a qref run bag: the estimates' algorithm, the planned and written span."""
    proc = subprocess.run([sys.executable, '-m', 'qref_ros', 'bag-info', str(run['bag']),
                           '--no-drift', '--json'], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info['description']['algorithm'] == 'third_order'
    assert info['description']['duration'] == DURATION and info['description']['dt'] == DT
    assert info['outcome'] == {'ended': 'completed', 'tacts': STEPS}

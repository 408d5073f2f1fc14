"""Round trips: BagWriter output read back by rosbags, by mcap-ros2-support and by our reader."""

from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from qref_ros.bag import BagWriter, iter_messages, QosProfile, read_bag_info
from qref_ros.bag.msgdef import message_definition, type_hash
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
import yaml

START_NS = 1_700_000_000_000_000_000
DT_NS = 5_000_000
N_IMU = 300
TOPICS = {
    'imu/data_raw': ('sensor_msgs/msg/Imu', QosProfile(depth=100)),
    'imu/delta_angle': ('geometry_msgs/msg/Vector3Stamped', QosProfile(reliability='best_effort')),
    'truth/orientation': ('geometry_msgs/msg/QuaternionStamped', QosProfile()),
    'drift/status': ('diagnostic_msgs/msg/DiagnosticArray',
                     QosProfile(history='keep_all', durability='transient_local')),
    '/clock': ('rosgraph_msgs/msg/Clock', QosProfile(depth=1, reliability='best_effort')),
}


def stamp(msg, t_ns: int) -> None:
    msg.sec, msg.nanosec = divmod(t_ns, 10**9)


def make_messages(n: int = N_IMU):
    """Return [(topic, t_ns, ros message)] over all five types, in time order."""
    out = []
    for i in range(n):
        t = START_NS + (i + 1) * DT_NS
        imu = Imu()
        stamp(imu.header.stamp, t)
        imu.header.frame_id = 'imu_link'
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = (
            0.1 * i, -0.2 * i, 1e-9 * i)
        imu.linear_acceleration.z = 9.80665 + i
        imu.orientation_covariance[0] = -1.0
        imu.angular_velocity_covariance[4] = 1e-6 * i
        out.append(('imu/data_raw', t, imu))
        delta = Vector3Stamped()
        stamp(delta.header.stamp, t)
        delta.vector.x = 1e-3 * i
        out.append(('imu/delta_angle', t, delta))
        truth = QuaternionStamped()
        stamp(truth.header.stamp, t)
        truth.quaternion.w, truth.quaternion.z = 0.6, 0.8
        out.append(('truth/orientation', t, truth))
        clock = Clock()
        stamp(clock.clock, t)
        out.append(('/clock', t, clock))
        if i % 100 == 0:
            diag = DiagnosticArray()
            stamp(diag.header.stamp, t)
            diag.status = [DiagnosticStatus(level=DiagnosticStatus.WARN, name='drift',
                                            message='ok', hardware_id='emu',
                                            values=[KeyValue(key='rate', value=str(i))])]
            out.append(('drift/status', t, diag))
    return out


@pytest.fixture(scope='module', params=['none', 'zstd', 'lz4'])
def bag(request, tmp_path_factory):
    """
    Write the bag; give its path, the messages, the compression, the writer and the bytes.

    The bytes are each message as it was serialised, once, and written: Fast CDR leaves the
    alignment padding uninitialised, so another serialisation may differ in those bytes.
    """
    path = tmp_path_factory.mktemp(request.param) / 'run'
    msgs = make_messages()
    written = [serialize_message(msg) for _, _, msg in msgs]
    with BagWriter(path, compression=request.param, chunk_size=16 * 1024) as writer:
        ids = {topic: writer.add_topic(topic, msgtype, qos)
               for topic, (msgtype, qos) in TOPICS.items()}
        for k, ((topic, t, _), data) in enumerate(zip(msgs, written)):
            key = topic if k % 2 else ids[topic]
            writer.write(key, t, data, publish_time_ns=t + 7)
    return path, msgs, request.param, writer, written


def expected_counts(msgs) -> dict[str, int]:
    counts: dict[str, int] = {}
    for topic, _, _ in msgs:
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def test_layout_and_counts(bag):
    path, msgs, _, writer, _ = bag
    assert sorted(p.name for p in path.iterdir()) == ['metadata.yaml', 'run_0.mcap']
    assert writer.counts == expected_counts(msgs)


def test_metadata_yaml(bag):
    path, msgs, _, _, _ = bag
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['ros_distro'] == 'jazzy'
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert info['custom_data'] is None
    assert info['message_count'] == len(msgs)
    first, last = msgs[0][1], msgs[-1][1]
    assert info['starting_time'] == {'nanoseconds_since_epoch': first}
    assert info['duration'] == {'nanoseconds': last - first}
    assert info['relative_file_paths'] == ['run_0.mcap']
    assert info['files'] == [{'path': 'run_0.mcap',
                              'starting_time': {'nanoseconds_since_epoch': first},
                              'duration': {'nanoseconds': last - first},
                              'message_count': len(msgs)}]
    counts = expected_counts(msgs)
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert list(topics) == list(TOPICS)
    for name, (msgtype, qos) in TOPICS.items():
        entry = topics[name]
        assert entry['message_count'] == counts[name]
        assert entry['topic_metadata']['type'] == msgtype
        assert entry['topic_metadata']['serialization_format'] == 'cdr'
        assert entry['topic_metadata']['type_description_hash'] == type_hash(msgtype)
        (profile,) = entry['topic_metadata']['offered_qos_profiles']
        assert profile == qos.to_dict()


def _compare(topic, ours, theirs) -> None:
    """Compare a deserialized message (rosbags or mcap_ros2 object) with the original."""
    if topic == 'imu/data_raw':
        assert theirs.header.frame_id == 'imu_link'
        assert theirs.header.stamp.sec == ours.header.stamp.sec
        assert theirs.header.stamp.nanosec == ours.header.stamp.nanosec
        for part in ('angular_velocity', 'linear_acceleration', 'orientation'):
            for axis in 'xyz':
                assert getattr(getattr(theirs, part), axis) == getattr(getattr(ours, part), axis)
        assert list(theirs.orientation_covariance) == list(ours.orientation_covariance)
        assert list(theirs.angular_velocity_covariance) == list(ours.angular_velocity_covariance)
    elif topic == 'imu/delta_angle':
        assert theirs.vector.x == ours.vector.x
    elif topic == 'truth/orientation':
        assert (theirs.quaternion.w, theirs.quaternion.z) == (0.6, 0.8)
    elif topic == '/clock':
        assert (theirs.clock.sec, theirs.clock.nanosec) == (ours.clock.sec, ours.clock.nanosec)
    else:
        (status,) = theirs.status
        assert (status.level, status.name, status.hardware_id) == (
            DiagnosticStatus.WARN[0], 'drift', 'emu')
        assert [(v.key, v.value) for v in status.values] == [
            (v.key, v.value) for v in ours.status[0].values]


def test_rosbags_reads_everything(bag):
    path, msgs, _, _, _ = bag
    store = get_typestore(Stores.ROS2_JAZZY)
    counts = expected_counts(msgs)
    with Reader(path) as reader:
        assert reader.message_count == len(msgs)
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == set(TOPICS)
        for topic, (msgtype, qos) in TOPICS.items():
            conn = conns[topic]
            assert conn.msgtype == msgtype
            assert conn.msgcount == counts[topic]
            assert conn.digest == type_hash(msgtype) == store.hash_rihs01(msgtype)
            (offered,) = conn.ext.offered_qos_profiles
            assert offered.history.name.lower() == qos.history
            assert offered.depth == qos.depth
            assert offered.reliability.name.lower() == qos.reliability
            assert offered.durability.name.lower() == qos.durability
        got = list(reader.messages())
    assert [(c.topic, t) for c, t, _ in got] == [(topic, t) for topic, t, _ in msgs]
    for (conn, _, raw), (topic, _, msg) in zip(got, msgs):
        _compare(topic, msg, store.deserialize_cdr(raw, conn.msgtype))


def test_mcap_ros2_decodes_everything(bag):
    path, msgs, compression, _, _ = bag
    with open(path / 'run_0.mcap', 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == 'ros2' and header.library.startswith('qref_ros/')
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(msgs)
        assert summary.statistics.chunk_count > 3
        assert {c.compression for c in summary.chunk_indexes} == {
            {'none': ''}.get(compression, compression)}
        for channel in summary.channels.values():
            msgtype, qos = TOPICS[channel.topic]
            schema = summary.schemas[channel.schema_id]
            assert (schema.name, schema.encoding) == (msgtype, 'ros2msg')
            assert schema.data.decode() == message_definition(msgtype)
            assert channel.message_encoding == 'cdr'
            assert yaml.safe_load(channel.metadata['offered_qos_profiles']) == [qos.to_dict()]
            assert channel.metadata['topic_type_hash'] == type_hash(msgtype)
        (record,) = [m for m in reader.iter_metadata() if m.name == 'rosbag2']
        inner = yaml.safe_load(record.metadata['serialized_metadata'])
        assert inner['version'] == 9 and inner['message_count'] == len(msgs)
        decoded = list(reader.iter_decoded_messages(log_time_order=False))
    assert len(decoded) == len(msgs)
    for (_, channel, message, ros_msg), (topic, t, msg) in zip(decoded, msgs):
        assert (channel.topic, message.log_time, message.publish_time) == (topic, t, t + 7)
        _compare(topic, msg, ros_msg)


def test_chunks_flushed_by_stamp_period(tmp_path: Path):
    """A chunk never spans more than flush_period_s of stamp time."""
    path = tmp_path / 'period'
    data = serialize_message(Imu())
    with BagWriter(path, flush_period_s=0.1, chunk_size=1 << 30) as writer:
        writer.add_topic('imu', 'sensor_msgs/msg/Imu')
        for i in range(1000):
            writer.write('imu', i * 1_000_000, data)
    with open(writer.mcap_path, 'rb') as stream:
        chunks = [r for r in StreamReader(stream, emit_chunks=True).records
                  if type(r).__name__ == 'Chunk']
    assert len(chunks) == 10
    assert all(c.message_end_time - c.message_start_time < 100_000_000 for c in chunks)


def test_our_reader(bag):
    path, msgs, _, _, written = bag
    info = read_bag_info(path)
    assert info.complete and info.message_count == len(msgs)
    assert info.start_ns == msgs[0][1] and info.end_ns == msgs[-1][1]
    assert {n: t.message_count for n, t in info.topics.items()} == expected_counts(msgs)
    got = list(iter_messages(path, topics=['imu/data_raw']))
    # Byte for byte what was written; and rclpy reads in those bytes the message written.
    want = [(topic, t, data) for (topic, t, _), data in zip(msgs, written)
            if topic == 'imu/data_raw']
    assert [(g[0], g[2], g[3]) for g in got] == want
    imus = [m for topic, _, m in msgs if topic == 'imu/data_raw']
    assert [deserialize_message(g[3], Imu) for g in got] == imus
    assert {g[1] for g in got} == {'sensor_msgs/msg/Imu'}


class _Bytes:
    """An in-memory sink with the file sink's write and tell."""

    def __init__(self) -> None:
        self.data = bytearray()

    def write(self, data: bytes) -> int:
        self.data += data
        return len(data)

    def tell(self) -> int:
        return len(self.data)


@pytest.mark.parametrize('compression', ['none', 'zstd', 'lz4'])
def test_mcap_file_writes_the_libraries_bytes(compression: str):
    """
    The McapFile against mcap's own Writer, same calls: byte for byte the same file.

    The calls cover what BagWriter does: schemas and channels before and after messages, a
    channel whose first message comes in a later chunk, out-of-order log times, metadata and
    an attachment between chunks and inside an open one, a flush with no messages, finish.
    """
    from io import BytesIO

    from mcap.writer import CompressionType, Writer
    from qref_ros.bag.mcap_file import McapFile

    ours = McapFile(_Bytes(), compression)
    stream = BytesIO()
    theirs = Writer(stream, chunk_size=2**62, compression={
        'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
        'lz4': CompressionType.LZ4}[compression])
    rng = np.random.default_rng(7)
    payloads = [rng.bytes(int(n)) for n in rng.integers(0, 300, size=400)]
    for w in (ours, theirs):
        w.start('ros2', 'qref_ros/test')
        s1 = w.register_schema('sensor_msgs/msg/Imu', 'ros2msg', b'imu definition')
        w.register_channel('/imu/data_raw', 'cdr', s1, {'offered_qos_profiles': 'q'})
        w.register_channel('/imu/other', 'cdr', s1, {})
        for i, data in enumerate(payloads[:150]):
            w.add_message(1 + i % 2, START_NS + 1000 * ((i * 7919) % 150), data, START_NS + i)
        w.add_metadata('first', {'a': 'b'})
        w.flush()
        w.flush()  # no messages: no chunk
        s2 = w.register_schema('geometry_msgs/msg/Vector3Stamped', 'ros2msg', b'v3')
        w.register_channel('/late', 'cdr', s2, {'k': 'v'})
        for i, data in enumerate(payloads[150:]):
            w.add_message(3 - i % 3, START_NS + 10**6 + i, data, START_NS + 10**6 + i)
            if i == 100:
                w.add_attachment(5, 6, 'calibration.yaml', 'text/yaml', b'x: 1\n')
        w.add_metadata('rosbag2', {'serialized_metadata': 'yaml'})
        w.finish()
    assert bytes(ours._sink.data) == stream.getvalue()


def test_mcap_file_with_schemas_only_matches_the_library():
    """No message at all: the data section has no chunk, the summary still lists schemas."""
    from io import BytesIO

    from mcap.writer import CompressionType, Writer
    from qref_ros.bag.mcap_file import McapFile

    ours, stream = McapFile(_Bytes()), BytesIO()
    theirs = Writer(stream, chunk_size=2**62, compression=CompressionType.NONE)
    for w in (ours, theirs):
        w.start('ros2', 'qref_ros/test')
        w.register_channel('/t', 'cdr', w.register_schema('a/msg/B', 'ros2msg', b'x'), {})
        w.finish()
    assert bytes(ours._sink.data) == stream.getvalue()

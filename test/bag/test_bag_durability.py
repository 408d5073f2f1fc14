"""A killed writer loses at most the last flush period; repair_bag rebuilds the rest."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
import pytest
from qref_ros.bag import BagWriter, iter_messages, QosProfile, read_bag_info, repair_bag
from qref_ros.bag.msgdef import type_hash
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import Imu
import yaml

FLUSH_PERIOD_S = 0.2
CHILD = r"""
import sys, time
from qref_ros.bag import BagWriter, QosProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from rosgraph_msgs.msg import Clock
writer = BagWriter(sys.argv[1], flush_period_s=float(sys.argv[2]), compression='zstd')
writer.add_topic('/imu/data_raw', 'sensor_msgs/msg/Imu', QosProfile(depth=50))
writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', QosProfile(reliability='best_effort'))
print('ready', flush=True)
msg = Imu()
i = 0
while True:
    t = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 10**9)
    msg.angular_velocity.x = float(i)
    writer.write('/imu/data_raw', t, serialize_message(msg))
    if i % 10 == 0:
        writer.write('/clock', t, serialize_message(Clock()))
    i += 1
    time.sleep(0.0005)
"""


def test_sigkill_loses_at_most_the_flush_period(tmp_path):
    path = tmp_path / 'killed'
    proc = subprocess.Popen([sys.executable, '-c', CHILD, str(path), str(FLUSH_PERIOD_S)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready', proc.stderr.read()
        time.sleep(1.5)
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    provisional = yaml.safe_load((path / 'metadata.yaml').read_text())
    assert provisional['rosbag2_bagfile_information']['message_count'] == 0
    before = read_bag_info(path)
    assert not before.complete
    cut = [m for m in iter_messages(path) if m[0] == '/imu/data_raw']

    info = repair_bag(path)
    assert info.complete and info.problems
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns['/imu/data_raw'].digest == type_hash('sensor_msgs/msg/Imu')
        (qos,) = conns['/clock'].ext.offered_qos_profiles
        assert qos.reliability.name == 'BEST_EFFORT'
        imu = [(t, store.deserialize_cdr(raw, c.msgtype).angular_velocity.x)
               for c, t, raw in reader.messages() if c.topic == '/imu/data_raw']
    assert info.topics['/imu/data_raw'].message_count == len(imu) == len(cut) > 500
    assert [x for _, x in imu] == [float(i) for i in range(len(imu))]  # a gapless prefix
    assert [t for t, _ in imu] == [m[2] for m in cut]
    newest = imu[-1][0]
    # Everything older than one flush period (plus scheduling slack) before the kill survived.
    assert kill_ns - newest < FLUSH_PERIOD_S * 1e9 + 100e6, (kill_ns - newest) / 1e9


@pytest.fixture(scope='module')
def complete_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('cut') / 'src'
    with BagWriter(path, chunk_size=8 * 1024, compression='lz4') as writer:
        writer.add_topic('imu', 'sensor_msgs/msg/Imu', QosProfile(depth=7))
        for i in range(2000):
            msg = Imu()
            msg.angular_velocity.z = float(i)
            writer.write('imu', 10**9 + i * 10**6, serialize_message(msg))
    return path


def test_repair_at_any_cut(complete_bag, tmp_path):
    """Cut anywhere: repair keeps exactly the messages of the chunks that end before the cut."""
    mcap_path = complete_bag / 'src_0.mcap'
    with open(mcap_path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    spans = [(c.chunk_start_offset + c.chunk_length, c.message_end_time)
             for c in summary.chunk_indexes]
    size = mcap_path.stat().st_size
    rng = random.Random(5)
    for cut in sorted(rng.sample(range(size), 15)) + [spans[3][0], spans[3][0] - 1]:
        work = tmp_path / f'cut{cut}'
        shutil.copytree(complete_bag, work)
        with open(work / 'src_0.mcap', 'r+b') as stream:
            stream.truncate(cut)
        expected = [t for end, t in spans if end <= cut]
        last = expected[-1] if expected else None
        info = repair_bag(work)
        want = (last - 10**9) // 10**6 + 1 if last is not None else 0
        assert info.message_count == want, cut
        with Reader(work) as reader:
            assert [t for _, t, _ in reader.messages()] == [
                10**9 + i * 10**6 for i in range(want)]
            assert reader.connections[0].ext.offered_qos_profiles[0].depth == 7


def test_repair_of_a_complete_bag_changes_nothing(complete_bag, tmp_path):
    work = tmp_path / 'again'
    shutil.copytree(complete_bag, work)
    before = list(iter_messages(work))
    info = repair_bag(work)
    assert info.complete and not info.problems and info.message_count == 2000
    assert list(iter_messages(work)) == before


def test_open_bag_on_disk_is_repairable(tmp_path):
    """The files of a bag still being written (what a kill leaves) repair to what was flushed."""
    path = tmp_path / 'open'
    writer = BagWriter(path, flush_period_s=3600)
    writer.add_topic('imu', 'sensor_msgs/msg/Imu', QosProfile(depth=3))
    writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    data = serialize_message(Imu())
    for i in range(10):
        writer.write('imu', i, data)
    snapshot = tmp_path / 'before_flush'
    shutil.copytree(path, snapshot)
    writer.flush()
    for i in range(10, 15):
        writer.write('imu', i, data)
    flushed = tmp_path / 'after_flush'
    shutil.copytree(path, flushed)
    writer.close()

    info = repair_bag(snapshot)
    assert info.message_count == 0
    assert {n: t.msgtype for n, t in info.topics.items()} == {
        'imu': 'sensor_msgs/msg/Imu', '/clock': 'rosgraph_msgs/msg/Clock'}
    assert info.topics['imu'].offered_qos_profiles[0]['depth'] == 3
    info = repair_bag(flushed)
    assert info.message_count == 10 and set(info.topics) == {'imu', '/clock'}
    with Reader(flushed) as reader:
        assert [t for _, t, _ in reader.messages()] == list(range(10))

"""Refusals and failures of BagWriter: clear messages, no silent loss, repairable leftovers."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path
import subprocess
import sys

import pytest
from qref_ros.bag import BagError, BagWriter, iter_messages, QosProfile, read_bag_info
from qref_ros.bag import repair_bag
from qref_ros.bag import writer as writer_module
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import Imu
import yaml


def imu_bytes(i: int) -> bytes:
    msg = Imu()
    msg.header.stamp.sec = i
    msg.angular_velocity.x = float(i)
    return serialize_message(msg)


def write_small_bag(path: Path, n: int = 10) -> None:
    with BagWriter(path) as writer:
        writer.add_topic('imu', 'sensor_msgs/msg/Imu')
        for i in range(n):
            writer.write('imu', i * 1000, imu_bytes(i))


def test_refuses_existing_directory(tmp_path):
    path = tmp_path / 'bag'
    path.mkdir()
    with pytest.raises(BagError, match=f'{path}.*already exists'):
        BagWriter(path)


def test_overwrite_replaces_a_bag(tmp_path):
    path = tmp_path / 'bag'
    write_small_bag(path, 10)
    write_small_bag_over = BagWriter(path, overwrite=True)
    write_small_bag_over.add_topic('other', 'rosgraph_msgs/msg/Clock')
    write_small_bag_over.close()
    info = read_bag_info(path)
    assert list(info.topics) == ['other'] and info.message_count == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bag']


def test_overwrite_never_deletes_a_foreign_directory(tmp_path):
    path = tmp_path / 'home'
    (path / 'src').mkdir(parents=True)
    (path / 'notes.txt').write_text('keep me')
    with pytest.raises(BagError, match=f'{path} exists and is not a bag directory'):
        BagWriter(path, overwrite=True)
    assert (path / 'notes.txt').read_text() == 'keep me'


def test_refuses_parent_that_is_a_file(tmp_path):
    parent = tmp_path / 'file'
    parent.write_text('')
    with pytest.raises(BagError, match=f'{parent / "bag"} cannot be created: '):
        BagWriter(parent / 'bag')


@pytest.mark.skipif(os.geteuid() == 0, reason='root ignores directory permissions')
def test_refuses_read_only_parent(tmp_path):
    parent = tmp_path / 'ro'
    parent.mkdir(mode=0o500)
    with pytest.raises(BagError, match=f'{parent / "bag"} cannot be created: '):
        BagWriter(parent / 'bag')


@pytest.mark.skipif(not os.path.isdir('/sys/kernel'), reason='needs sysfs')
def test_refuses_unwritable_filesystem():
    with pytest.raises(BagError, match='/sys/qref_bag cannot be created: '):
        BagWriter('/sys/qref_bag')


def test_bad_arguments_name_the_value(tmp_path):
    with pytest.raises(BagError, match="compression 'gzip'"):
        BagWriter(tmp_path / 'a', compression='gzip')
    with pytest.raises(BagError, match="reliability 'sure'"):
        QosProfile(reliability='sure')
    with BagWriter(tmp_path / 'b') as writer:
        writer.add_topic('imu', 'sensor_msgs/msg/Imu')
        with pytest.raises(BagError, match="'imu' is empty or already added"):
            writer.add_topic('imu', 'sensor_msgs/msg/Imu')
        with pytest.raises(BagError, match="topic 'nope' was not added"):
            writer.write('nope', 0, b'')
        with pytest.raises(BagError, match='negative stamp'):
            writer.write('imu', -1, b'')
        with pytest.raises(TypeError):
            writer.write('imu', 1.5, b'')
    with pytest.raises(BagError, match='is closed'):
        writer.write('imu', 0, imu_bytes(0))


def test_provisional_metadata_at_start(tmp_path):
    path = tmp_path / 'bag'
    writer = BagWriter(path)
    writer.add_topic('imu', 'sensor_msgs/msg/Imu')
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['message_count'] == 0
    assert info['topics_with_message_count'][0]['topic_metadata']['name'] == 'imu'
    writer.close()


def test_disk_full_is_clear_and_repairable(tmp_path, monkeypatch):
    """ENOSPC after some chunks: a clear error, the stored part intact and repairable."""
    limit = 200_000
    real_write = writer_module._FileSink.write

    def full_write(self, data):
        if self.offset + len(data) > limit:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(self, data)

    monkeypatch.setattr(writer_module._FileSink, 'write', full_write)
    path = tmp_path / 'full'
    writer = BagWriter(path, chunk_size=20_000)
    writer.add_topic('imu', 'sensor_msgs/msg/Imu')
    with pytest.raises(BagError) as excinfo:
        for i in range(100_000):
            writer.write('imu', i * 1000, imu_bytes(i))
    written = i + 1
    text = str(excinfo.value)
    stored = int(text.split('messages are stored')[0].split()[-3])
    assert 'the disk is full' in text and str(path) in text and 'repair_bag' in text
    assert f'{stored} of {written} messages' in text
    assert 0 < stored < written
    assert path.joinpath('full_0.mcap').stat().st_size <= limit
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == stored
    writer.close()  # a no-op after the failure
    monkeypatch.undo()
    assert len(list(iter_messages(path))) == stored
    info = repair_bag(path)
    assert info.complete and info.message_count == stored
    with Reader(path) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert stamps == [i * 1000 for i in range(stored)]


FSIZE_CHILD = r"""
import json, resource, signal, sys
from qref_ros.bag import BagError, BagWriter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))
data = serialize_message(Imu())
writer = BagWriter(sys.argv[1], compression='zstd', chunk_size=30_000)
writer.add_topic('imu', 'sensor_msgs/msg/Imu')
try:
    for i in range(10**6):
        writer.write('imu', i, data)
except BagError as err:
    print(json.dumps({'written': i + 1, 'error': str(err)}))
"""


def test_file_size_limit_in_a_real_process(tmp_path):
    """EFBIG from RLIMIT_FSIZE (the kernel's own refusal) is handled like a full disk."""
    path = tmp_path / 'limited'
    proc = subprocess.run([sys.executable, '-c', FSIZE_CHILD, str(path)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert 'the file size limit is reached' in result['error']
    stored = int(result['error'].split(' of ')[0].split()[-1])
    assert 0 < stored < result['written']
    info = repair_bag(path)
    assert info.message_count == stored
    with Reader(path) as reader:
        assert [t for _, t, _ in reader.messages()] == list(range(stored))

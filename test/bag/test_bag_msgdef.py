"""Schema text and type hashes against rosbags, rclpy and the rosbag2 rules."""

from __future__ import annotations

import os
import re
import sys

import pytest
from qref_ros.bag import BagError, message_definition, type_hash
from qref_ros.bag.msgdef import find_definition_file
from rosbags.typesys import get_typestore, Stores

TYPES = [
    'sensor_msgs/msg/Imu',
    'geometry_msgs/msg/Vector3Stamped',
    'geometry_msgs/msg/QuaternionStamped',
    'diagnostic_msgs/msg/DiagnosticArray',
    'rosgraph_msgs/msg/Clock',
]
DELIMITER = '\n' + '=' * 80 + '\nMSG: '


PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string'}


def _qualify(line: str, pkg: str) -> str:
    """Spell a bare field type as ``pkg/Type`` and drop a default value, as rosbags does."""
    if '=' not in line:
        line = ' '.join(line.split()[:2])
    typ, _, rest = line.partition(' ')
    base = re.split(r'[\[<]', typ)[0]
    if '/' in typ or base in PRIMITIVES:
        return line
    return f'{pkg}/{typ} {rest}'


def sections(text: str, root_pkg: str) -> dict[str, list[str]]:
    """Split a ros2msg text into {type: field lines without comments and blank lines}."""
    parts = re.split(r'(?:^|\n)={80}\nMSG: ', text)
    out = {'': (root_pkg, parts[0])}
    for part in parts[1:]:
        name, _, body = part.partition('\n')
        out[name] = (name.split('/')[0], body)
    return {name: [_qualify(' '.join(line.split('#')[0].split()), pkg)
                   for line in body.splitlines() if line.split('#')[0].strip()]
            for name, (pkg, body) in out.items()}


@pytest.mark.parametrize('msgtype', TYPES)
def test_matches_rosbags_modulo_comments_and_order(msgtype):
    pkg = msgtype.split('/')[0]
    ours = sections(message_definition(msgtype), pkg)
    theirs = sections(get_typestore(Stores.ROS2_JAZZY).generate_msgdef(msgtype, 2)[0], pkg)
    assert len(ours) > 1
    assert ours == theirs


@pytest.mark.parametrize('msgtype', TYPES)
def test_rosbag2_layout(msgtype):
    """Root .msg verbatim first; each dependency once, each .msg verbatim after its delimiter."""
    text = message_definition(msgtype)
    root = find_definition_file(msgtype).read_text()
    assert text.startswith(root)
    names = re.findall(r'\n={80}\nMSG: (\S+)\n', text)
    assert len(names) == len(set(names)) == text.count(DELIMITER)
    rest = text[len(root):]
    for name, body in zip(names, rest.split(DELIMITER)[1:]):
        pkg, typ = name.split('/')
        assert body == name + '\n' + find_definition_file(f'{pkg}/msg/{typ}').read_text()


def test_imu_order_is_rosbag2s():
    """Sorted set per level, depth first (rosbag2's std::set), names spelled as in the field."""
    text = message_definition('sensor_msgs/msg/Imu')
    assert re.findall(r'\nMSG: (\S+)\n', text) == [
        'geometry_msgs/Quaternion', 'geometry_msgs/Vector3', 'std_msgs/Header',
        'builtin_interfaces/Time']
    diag = message_definition('diagnostic_msgs/msg/DiagnosticArray')
    assert re.findall(r'\nMSG: (\S+)\n', diag) == [
        'diagnostic_msgs/DiagnosticStatus', 'diagnostic_msgs/KeyValue', 'std_msgs/Header',
        'builtin_interfaces/Time']


@pytest.mark.parametrize('msgtype', TYPES)
def test_type_hash_matches_rosbags(msgtype):
    assert re.fullmatch(r'RIHS01_[0-9a-f]{64}', type_hash(msgtype))
    assert type_hash(msgtype) == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(msgtype)


def test_type_hash_matches_rclpy_graph():
    """The hash rclpy reports for a live publisher is the one we record."""
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu
    from support.probe import Probe

    with Probe(name='qref_bag_hash_probe', watch=False) as probe:
        for topic, cls, msgtype in [('probe_imu', Imu, 'sensor_msgs/msg/Imu'),
                                    ('probe_clock', Clock, 'rosgraph_msgs/msg/Clock')]:
            probe.node.create_publisher(cls, topic, 10)
            (info,) = probe.node.get_publishers_info_by_topic('/' + topic)
            assert str(info.topic_type_hash) == type_hash(msgtype)


def test_definitions_come_from_the_install():
    path = find_definition_file('sensor_msgs/msg/Imu')
    if not os.environ.get('AMENT_PREFIX_PATH'):
        assert path == type(path)(sys.prefix, 'share', 'sensor_msgs', 'msg', 'Imu.msg')


def test_short_type_name_is_accepted():
    assert message_definition('sensor_msgs/Imu') == message_definition('sensor_msgs/msg/Imu')


@pytest.mark.parametrize('msgtype', ['nonexistent_msgs/msg/Thing', 'sensor_msgs/msg/NoSuch'])
def test_missing_definition_names_the_type(msgtype):
    with pytest.raises(BagError, match=msgtype):
        message_definition(msgtype)


def test_bad_type_name():
    with pytest.raises(BagError, match='pkg/msg/Type'):
        message_definition('Imu')

"""
The player's events without DDS: start offset, restamping, /clock, loops, the description.

BagEvents is driven as the paced thread drives it (prepare, begin, next_event, publish) on a
bag ``qref record`` wrote, its publishers replaced by lists; the stamps are checked against
the bag's own, read with the ``mcap`` library.
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys
from typing import Dict, List

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from mcap.reader import make_reader
import pytest
from qref_ros.bag.description import bag_description
from qref_ros.bag.playback import play_plan
from qref_ros.core.description import RunDescription
from qref_ros.ros.nodes.player_support import BagEvents, restamper
from qref_ros.stream import cdr, stamping
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import TimeReference

TOPICS = {'/imu/delta_angle': Vector3Stamped, '/truth/orientation': QuaternionStamped}


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> Path:
    """Give a 0.2 s bag at 1 kHz with a fixed start stamp."""
    path = tmp_path_factory.mktemp('player') / 'bag'
    run = subprocess.run([sys.executable, '-m', 'qref_ros', 'record', '--dt', '0.001',
                          '--duration', '0.2', '--start-time', '1700000000', '--bag', str(path),
                          '--quiet'], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return path


def _recorded(bag: Path, topic: str) -> List[int]:
    (file,) = bag.glob('*.mcap')
    with open(file, 'rb') as stream:
        return [cdr.header_stamp_ns(bytes(m.data)) for _, _, m in
                make_reader(stream).iter_messages(topics=[topic])]


def _drive(bag: Path, stamp_ns: int, events: int, **options) -> Dict[str, list]:
    got: Dict[str, list] = {'clock': [], 'description': [], 'offsets': [],
                            **{topic: [] for topic in TOPICS}}
    source = BagEvents(
        str(bag), play_plan(bag, list(TOPICS)), {t: got[t].append for t in TOPICS},
        {t: restamper(kind) for t, kind in TOPICS.items()}, ready=lambda: True,
        publish_clock=got['clock'].append, description=bag_description(bag),
        publish_description=got['description'].append, **options)
    source.prepare()
    source.begin(stamp_ns)
    for _ in range(events):
        event = source.next_event()
        if event is None:
            break
        got['offsets'].append(event[0])
        source.publish(event[1])
    got['source'] = source
    return got


def test_restamped_from_a_start_offset_with_clock_and_the_description_moved(bag):
    start = 1_700_000_000_000_000_000
    got = _drive(bag, 1_800_000_000_000_000_000, 1000, restamp=True, message_order='received',
                 start_offset_ns=50_000_000, loop=False)
    offset = 1_800_000_000_000_000_000 - (start + 50_000_000)
    assert [cdr.header_stamp_ns(m) for m in got['/truth/orientation']] == [
        s + offset for s in _recorded(bag, '/truth/orientation') if s >= start + 50_000_000]
    assert got['offsets'][:3] == [0, 1_000_000, 2_000_000] and len(got['offsets']) == 151
    assert [cdr.header_stamp_ns(c) for c in got['clock']] == [
        start + 50_000_000 + o + offset for o in got['offsets']]
    moved = RunDescription.from_json(got['description'][0])
    assert moved.start_ns == start + offset
    assert got['source'].played['/imu/delta_angle'] == 151


def test_a_loop_goes_on_a_step_after_the_end_and_keep_repeats_the_stamps(bag):
    recorded = _recorded(bag, '/truth/orientation')
    for restamp in (True, False):
        got = _drive(bag, 1_800_000_000_000_000_000, 2 * 201 + 1, restamp=restamp,
                     message_order='received', start_offset_ns=0, loop=True)
        stamps = [cdr.header_stamp_ns(m) for m in got['/truth/orientation']]
        assert got['source'].loops == 2 and got['offsets'][201] == 201 * 1_000_000
        if restamp:  # the bag's span and one step later, the stamps go on: tact 0 again
            assert all(b - a == 1_000_000 for a, b in zip(stamps, stamps[1:]))
        else:
            assert stamps[:201] == recorded == stamps[201:402]


def test_time_references_and_clock_are_restamped_as_a_whole():
    reference = stamping.encode_time_reference([10 ** 18], 'imu_link', [10 ** 18 - 5], 'x')[0]
    moved = restamper(TimeReference)(reference, 7)
    assert stamping.decode_time_reference([moved]) == ([10 ** 18 + 7], [10 ** 18 + 2])
    assert cdr.header_stamp_ns(restamper(Clock)(cdr.encode_clock(10 ** 18), 3)) == 10 ** 18 + 3
    from std_msgs.msg import String
    assert restamper(String) is None

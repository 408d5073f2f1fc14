"""
``qref play`` as an outside subscriber sees it: every message, in order, its bytes, on time.

A 20 s, 1 kHz bag written by ``qref record`` is played to an rclpy subscriber of
/imu/data_raw and /imu/delta_angle taking raw CDR, which is compared with the bag's own bytes
(read with the ``mcap`` library) outside the 8 stamp bytes. A cut bag plays what is readable
and says what is not; SIGINT stops a playback with the line of what was played.
"""
from __future__ import annotations

import json
from pathlib import Path
import shutil
import signal
import subprocess
from typing import Dict, List, Tuple

from geometry_msgs.msg import Vector3Stamped
from mcap.reader import make_reader
import numpy as np
import pytest
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu
from support import PYTHON
from support.domains import node_env
from support.probe import Probe

pytestmark = pytest.mark.ros

TOPICS = {'/imu/data_raw': Imu, '/imu/delta_angle': Vector3Stamped}


def _record(path: Path, duration: float) -> None:
    run = subprocess.run([PYTHON, '-m', 'qref_ros', 'record', '--dt', '0.001',
                          '--duration', str(duration), '--bag', str(path), '--quiet'],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr


def _bag_messages(bag: Path, topic: str) -> List[bytes]:
    (file,) = bag.glob('*.mcap')
    with open(file, 'rb') as stream:
        return [bytes(m.data) for _, _, m in
                make_reader(stream).iter_messages(topics=[topic], log_time_order=False)]


def _stamp(data: bytes) -> int:
    return int.from_bytes(data[4:8], 'little', signed=True) * 10 ** 9 + int.from_bytes(
        data[8:12], 'little')


def _subscribed(probe: Probe) -> Dict[str, List[Tuple[bytes, int]]]:
    """Subscribe the probe to TOPICS (raw CDR); return the lists of (bytes, arrival ns)."""
    got: Dict[str, List[Tuple[bytes, int]]] = {topic: [] for topic in TOPICS}
    for topic, kind in TOPICS.items():
        probe.node.create_subscription(kind, topic, lambda m, i, t=topic: got[t].append(
            (bytes(m), i['received_timestamp'])), QoSProfile(depth=30000), raw=True)
    return got


def _qref_play(args: List[str], domain: int) -> subprocess.Popen:
    return subprocess.Popen([PYTHON, '-m', 'qref_ros', 'play', *args], env=node_env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _play(args: List[str], domain: int, expected: int, timeout_s: float
          ) -> Tuple[subprocess.CompletedProcess, Dict[str, List[Tuple[bytes, int]]]]:
    """Subscribe (raw CDR) to TOPICS, then run ``qref play``; take everything it sends."""
    with Probe(domain, name='outside_player_subscriber', watch=False) as probe:
        got = _subscribed(probe)
        play = _qref_play(args, domain)
        try:
            probe.wait_for(lambda: play.poll() is not None, timeout_s, 'qref play to end')
            probe.wait_for(lambda: min(map(len, got.values())) >= expected, 5.0,
                           f'{expected} messages on each topic')
        finally:
            if play.poll() is None:
                play.kill()
            out, err = play.communicate()
    return subprocess.CompletedProcess(play.args, play.returncode, out, err), got


def test_a_20_s_record_bag_reaches_an_outside_subscriber_whole_in_order_and_fresh(
        domain, tmp_path):
    bag = tmp_path / 'dataset'
    _record(bag, 20.0)
    run, got = _play([str(bag), '--report', str(tmp_path / 'play.json')], domain, 20000, 60.0)
    assert run.returncode == 0, run.stdout + run.stderr
    offsets = []
    for topic in TOPICS:
        recorded = _bag_messages(bag, topic)
        received = [data for data, _ in got[topic]]
        assert len(received) == len(recorded) == 20000
        # the bag's bytes, in the bag's order, outside the stamp (bytes 4 to 12)
        assert [d[:4] + d[12:] for d in received] == [d[:4] + d[12:] for d in recorded]
        stamps = np.array([_stamp(d) for d in received])
        assert np.all(np.diff(stamps) == 1_000_000), 'not 1 kHz stamps'
        offsets.append(stamps - np.array([_stamp(d) for d in recorded]))
        assert np.all(offsets[-1] == offsets[0][0]), 'not one offset on every topic'
        arrivals = np.array([a for _, a in got[topic]])
        rate_hz = (len(arrivals) - 1) / ((arrivals[-1] - arrivals[0]) * 1e-9)
        age_ms = (arrivals - stamps) * 1e-6
        assert rate_hz == pytest.approx(1000.0, rel=0.01)
        assert np.median(age_ms) < 2.0, np.median(age_ms)
        print(f'{topic}: {rate_hz:.2f} Hz, age p50 {np.median(age_ms):.3f} ms, p99 '
              f'{np.percentile(age_ms, 99):.3f} ms')
    report = json.loads((tmp_path / 'play.json').read_text())
    assert report['finished'] and report['events'] == 20001
    assert report['played']['/imu/data_raw'] == 20000
    assert report['lateness']['tacts_timed'] == 20000
    lines = [line for line in run.stdout.splitlines() if 'lateness over 20000 events' in line]
    assert len(lines) == 1 and lines[0].startswith('qref play: lateness over'), run.stdout
    print(lines[0])


def test_a_cut_bag_plays_what_is_readable_and_says_what_is_skipped(domain, tmp_path):
    bag = tmp_path / 'cut'
    _record(bag, 3.0)
    (file,) = bag.glob('*.mcap')
    data = file.read_bytes()
    file.write_bytes(data[:len(data) * 2 // 3])  # a writer killed two thirds in
    readable = len(_bag_messages_scanned(bag, '/imu/delta_angle'))
    assert 0 < readable < 3000
    run, got = _play([str(bag), '--restamp', 'keep', '--start-on', 'now', '--report',
                      str(tmp_path / 'cut.json')], domain, 0, 30.0)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'damaged bag, skipped:' in run.stderr and 'is cut' in run.stderr, run.stderr
    report = json.loads((tmp_path / 'cut.json').read_text())
    assert report['played']['/imu/delta_angle'] == readable
    assert report['restamp_offset_ns'] == 0 and report['skipped']


def _bag_messages_scanned(bag: Path, topic: str) -> List[bytes]:
    from qref_ros.bag import iter_messages

    return [data for _, _, _, data in iter_messages(bag, [topic])]


def test_sigint_stops_a_playback_and_says_what_was_played(domain, tmp_path):
    bag = tmp_path / 'long'
    _record(bag, 10.0)
    copy = tmp_path / 'copy'
    shutil.copytree(bag, copy)
    with Probe(domain, name='outside_player_subscriber', watch=False) as probe:
        got = _subscribed(probe)
        play = _qref_play([str(bag), '--topics', 'imu/delta_angle'], domain)
        try:  # SIGINT once a second of the 10 s bag has arrived: mid-playback
            probe.wait_for(lambda: len(got['/imu/delta_angle']) >= 1000, 30.0,
                           'a second of playback', nodes=[play])
            play.send_signal(signal.SIGINT)
            out, err = play.communicate(timeout=20)
        finally:
            if play.poll() is None:
                play.kill()
                play.communicate()
    assert play.returncode == 130, out + err
    assert err.strip().splitlines()[-1].startswith(
        'qref play: interrupted by SIGINT; played '), err
    played = int(err.strip().splitlines()[-1].split('played ')[1].split()[0])
    assert 0 < played < 10000
    assert _bag_messages(bag, '/imu/delta_angle') == _bag_messages(copy, '/imu/delta_angle')

"""
Outside stacks judged under timing faults, and on a recorded bag played back to them.

The stack under test is the ``ahrs`` Madgwick filter of test/support/madgwick_node.py (the
``stack`` fixture). Its tilt error is recomputed here from the bag with an independent reader
(rosbags) and rotation matrices (support.rotations): each estimate's sensor stamp is mapped
to the true instant its /imu/time_reference pairs with it, and compared with the recorded
truth of that instant. The fault counts of the report are
recounted from the recorded sensor stream in the order it arrived (the MCAP file's order,
read with the ``mcap`` library; rosbags hands messages over in log-time order).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
from typing import Dict, List, Tuple

import numpy as np
import pytest
from qref_ros.bag.description import description_mapping
from qref_ros.checks import Refusal
from qref_ros.testing import hil_session
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from support import PYTHON
from support.rotations import rotation_matrix

pytestmark = pytest.mark.ros

TYPES = get_typestore(Stores.ROS2_JAZZY)
FAULTS = {'stamp_jitter': 1e-3, 'drop_probability': 0.03, 'duplicate_probability': 0.03,
          'delay': 0.005, 'clock_offset': 3.0, 'clock_drift': 100.0, 'clock_jump_at': 1.5,
          'clock_jump': -0.05}


def _stamp(time) -> int:
    return time.sec * 1_000_000_000 + time.nanosec


def _messages(bag: Path, topic: str) -> List[Tuple[bytes, object]]:
    with Reader(bag) as reader:
        chosen = [c for c in reader.connections if c.topic == topic]
        return [(bytes(raw), TYPES.deserialize_cdr(raw, c.msgtype))
                for c, _, raw in reader.messages(connections=chosen)]


def _arrival_order(bag: Path, topic: str) -> List[bytes]:
    from mcap.reader import make_reader

    (file,) = bag.glob('*.mcap')
    with open(file, 'rb') as stream:
        return [bytes(message.data) for _, channel, message in
                make_reader(stream).iter_messages(topics=[topic], log_time_order=False)]


def _matrix(q: np.ndarray) -> np.ndarray:
    return rotation_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))


def _independent_tilt_deg(bag: Path) -> Tuple[float, int]:
    """Largest tilt of the estimates against the truth at the instants their stamps stand for."""
    instant: Dict[int, int] = {}
    for _, m in _messages(bag, '/imu/time_reference'):
        instant[_stamp(m.header.stamp)] = _stamp(m.time_ref)
    truths = {_stamp(m.header.stamp): [m.quaternion.w, m.quaternion.x, m.quaternion.y,
                                       m.quaternion.z]
              for _, m in _messages(bag, '/truth/orientation')}
    pairs = [([m.orientation.w, m.orientation.x, m.orientation.y, m.orientation.z],
              truths[instant[_stamp(m.header.stamp)]]) for _, m in _messages(bag, '/imu/data')]
    estimate, truth = (np.array(side) for side in zip(*pairs))
    up_est, up_ref = _matrix(estimate)[:, 2, :], _matrix(truth)[:, 2, :]
    cos = np.clip(np.einsum('ij,ij->i', up_est, up_ref), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)).max()), len(pairs)


def test_qref_hil_with_timing_faults_judges_madgwick_exactly_and_counts_the_faults(
        stack, tmp_path):
    stack()
    faults = tmp_path / 'faults.yaml'
    faults.write_text('seed: 7\ntiming:\n' + ''.join(f'  {k}: {v!r}\n' for k, v in
                                                     FAULTS.items()))
    run = subprocess.run(
        [PYTHON, '-m', 'qref_ros', 'hil', '--config', 'paper_fig3', '--dt', '0.01',
         '--duration', '3', '--timing', str(faults), '--max-tilt-deg', '0.5', '--bag',
         str(tmp_path / 'hil'), '--report', str(tmp_path / 'hil.json'), '--quiet'],
        env=dict(os.environ), capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads((tmp_path / 'hil.json').read_text())
    assert report['passed'] and report['tacts'] == 300
    tilt, judged = _independent_tilt_deg(tmp_path / 'hil')
    # Same estimates, two computations: equal to rounding (arccos near 1 loses ~1e-8 rad).
    assert report['tilt_error_deg_max'] == pytest.approx(tilt, rel=1e-6, abs=1e-6)
    assert judged == report['estimates_judged'] == report['samples_sent']
    sent = _arrival_order(tmp_path / 'hil', '/imu/delta_angle')
    stamps = np.array([_stamp(TYPES.deserialize_cdr(raw, 'geometry_msgs/msg/Vector3Stamped')
                              .header.stamp) for raw in sent])
    values = {raw[-24:] for raw in sent}  # the increment's three doubles
    assert report['samples_sent'] == len(sent)
    assert report['duplicated_samples'] == sum(a == b for a, b in zip(sent, sent[1:])) > 0
    assert report['dropped_samples'] == 300 - len(values) > 0
    assert report['late_samples'] == int(np.count_nonzero(
        stamps[1:] < np.maximum.accumulate(stamps)[:-1])) > 0
    assert report['unanswered_percent'] == 0.0
    assert 'timing faults: ' in run.stdout and 'qref hil: PASS' in run.stdout


def test_a_recorded_bag_with_faults_played_to_madgwick_is_judged_exactly(stack, tmp_path):
    """Record the dataset with faults (qref record --timing), judge Madgwick on it played."""
    stack()
    faults = tmp_path / 'faults.yaml'
    faults.write_text('seed: 3\ntiming:\n  stamp_jitter: 0.0005\n  drop_probability: 0.02\n'
                      '  burst_size: 2\n  clock_offset: -1.5\n')
    record = subprocess.run(
        [PYTHON, '-m', 'qref_ros', 'record', '--config', 'paper_fig3', '--dt', '0.01',
         '--duration', '2', '--timing', str(faults), '--bag', str(tmp_path / 'dataset'),
         '--quiet'], capture_output=True, text=True, timeout=60)
    assert record.returncode == 0, record.stderr
    with hil_session(tmp_path / 'judged', play=tmp_path / 'dataset',
                     thresholds={'max_tilt_deg': 0.5}) as session:
        report = session.run()
    assert report.passed, report.verdict()
    recorded = len(_messages(tmp_path / 'dataset', '/imu/data_raw'))
    assert report.samples_sent == recorded == report.estimates_judged
    tilt, judged = _independent_tilt_deg(tmp_path / 'judged')
    assert judged == recorded
    assert report.tilt_error_deg_max == pytest.approx(tilt, rel=1e-6, abs=1e-6)


def test_hil_session_with_timing_faults_judges_the_stack_and_counts_what_it_saw(
        stack, tmp_path):
    """The Python entry point takes the faults as a mapping, seeded by ``seed``."""
    stack()
    faults = {'stamp_jitter': 5e-4, 'drop_probability': 0.05, 'duplicate_probability': 0.05}
    with hil_session(tmp_path / 'hil', config='paper_fig3', duration=1.0, timing=faults,
                     seed=4, thresholds={'max_tilt_deg': 0.5}) as session:
        report = session.run()
    assert report.passed, report.verdict()
    written = {**dict.fromkeys(FAULTS, 0.0), 'drop_burst_length': 0.0, 'burst_size': 1,
               **faults, 'seed': 4}
    assert description_mapping(tmp_path / 'hil')['timing'] == written
    sent = _arrival_order(tmp_path / 'hil', '/imu/delta_angle')
    assert report.samples_sent == len(sent) == report.estimates_judged
    assert report.dropped_samples == 100 - len({raw[-24:] for raw in sent}) > 0
    assert report.duplicated_samples == sum(a == b for a, b in zip(sent, sent[1:])) > 0
    tilt, _ = _independent_tilt_deg(tmp_path / 'hil')
    assert report.tilt_error_deg_max == pytest.approx(tilt, rel=1e-6, abs=1e-6)


def test_hil_session_takes_timing_faults_and_names_a_bad_one_as_written(tmp_path):
    with pytest.raises(Refusal) as refused:
        with hil_session(tmp_path / 'bag', timing={'drop_probability': 1.5}):
            pass
    assert str(refused.value).startswith("timing['drop_probability'] = 1.5 is not allowed")
    assert not (tmp_path / 'bag').exists()

"""
Outside stacks judged as a real sensor serves them: a standalone emulator, qref hil, testing.

The stack under test is the ``ahrs`` package's Madgwick filter in a small rclpy node
(test/support/madgwick_node.py, the ``stack`` fixture), a process on the test's ROS domain.
Its tilt error is recomputed here from the recorded estimates and truths with rotation
matrices (not with the quaternion formulas the evaluator uses) and must equal what qref hil
reports.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Dict, List

import numpy as np
import pytest
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream
from qref_ros.stream import cdr
from qref_ros.testing import hil_session
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu
from support import PYTHON, ROOT
from support.nodes import NodeProcess
from support.probe import Probe
from support.rotations import rotation_matrix

pytestmark = pytest.mark.ros

FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}


def _matrix(q: np.ndarray) -> np.ndarray:
    return rotation_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))


def _recorded(bag: Path, topic: str, type_name: str) -> Dict[int, np.ndarray]:
    from qref_ros.bag import iter_messages

    rows = {}
    for _, _, _, data in iter_messages(bag, [topic]):
        stamps, values = cdr.decode([data], type_name)
        layout = cdr.MESSAGES[type_name]
        rows[int(stamps[0])] = values[0, layout[layout.quaternions[0]]]
    return rows


def _independent_tilt_deg(bag: Path) -> float:
    """Largest angle between the body-frame up vectors of estimate and truth, from the bag."""
    estimates = _recorded(bag, '/imu/data', 'sensor_msgs/msg/Imu')
    truths = _recorded(bag, '/truth/orientation', 'geometry_msgs/msg/QuaternionStamped')
    stamps = sorted(set(estimates) & set(truths))
    assert len(stamps) == len(estimates) > 100
    up_est = _matrix(np.array([estimates[s] for s in stamps]))[:, 2, :]
    up_ref = _matrix(np.array([truths[s] for s in stamps]))[:, 2, :]
    cos = np.clip(np.einsum('ij,ij->i', up_est, up_ref), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)).max())


def _hil(tmp_path: Path, name: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PYTHON, '-m', 'qref_ros', 'hil', '--config', str(ROOT / 'config' / 'paper_fig3.yaml'),
         '--dt', '0.01', '--duration', '6', '--bag', str(tmp_path / name), '--report',
         str(tmp_path / f'{name}.json'), '--quiet', *extra],
        env=dict(os.environ), capture_output=True, text=True, timeout=120)


def test_qref_hil_passes_madgwick_and_its_tilt_is_the_recorded_one(stack, tmp_path):
    stack()
    good = _hil(tmp_path, 'good', '--max-tilt-deg', '0.5')
    assert good.returncode == 0, good.stdout + good.stderr
    assert 'qref hil: PASS' in good.stdout
    report = json.loads((tmp_path / 'good.json').read_text())
    assert report['passed'] and report['estimates'] == report['tacts'] == 600
    assert report['latency_ms_p50'] is not None and report['latency_ms_p50'] > 0
    assert report['estimate_rate_hz'] == pytest.approx(100.0, rel=1e-9)
    independent = _independent_tilt_deg(tmp_path / 'good')
    assert 0 < independent < 0.5
    # Same estimates, two computations: equal to rounding (arccos near 1 loses ~1e-8 rad).
    assert report['tilt_error_deg_max'] == pytest.approx(independent, rel=1e-6, abs=1e-6)
    bad = _hil(tmp_path, 'bad', '--max-tilt-deg', '1e-9')
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert 'qref hil: FAIL: tilt_error_deg_max' in bad.stdout
    assert not json.loads((tmp_path / 'bad.json').read_text())['passed']


def test_qref_hil_without_a_stack_says_so(domain, tmp_path):
    run = _hil(tmp_path, 'nobody', '--wait', '2')
    assert run.returncode == 1
    verdict = [line for line in run.stdout.splitlines() if line.startswith('qref hil: ')]
    assert verdict == [
        'qref hil: FAIL: no stack within 2 s: nothing publishes imu/data and subscribes to '
        'imu/data_raw or imu/delta_angle (0 of 0 tacts answered and judged (0 % unanswered), '
        'tilt max n/a deg, heading max n/a deg, drift n/a deg/h, latency p99 n/a ms)']
    report = json.loads((tmp_path / 'nobody.json').read_text())
    assert not report['passed'] and report['tacts'] == 0


def test_the_testing_helper_judges_an_estimator_stamped_by_its_own_clock(stack, tmp_path):
    """Estimates stamped with the filter's clock: judged at their own stamps by the model."""
    with hil_session(tmp_path / 'own', duration=4.0, thresholds={'max_tilt_deg': 0.5}) as run:
        stack('--own-clock')
        report = run.run()
    assert report.passed, report.failures
    assert report.estimates == report.estimates_judged == 400
    assert report.not_judged['outside_span'] == 0 and report.unanswered_percent == 0.0
    status = report.status
    assert status['matched'] == 400 and status['unmatched_estimate'] == 0
    # Stamped on arrival at the filter: the evaluator's latency is only the last hop.
    assert 0 < report.latency_ms_p50 < 50


def test_a_standalone_realtime_emulator_serves_a_late_subscriber_fresh_exact_data(
        domain, tmp_path):
    """Defaults, 1 kHz, subscriber 3 s late: every tact, exact, stamped when published."""
    emulator = NodeProcess('gyro_emulator', {'dt': 0.001}, domain, tmp_path)
    try:
        time.sleep(3.0)  # the subscriber comes 3 s late: the emulator waits, stamping nothing
        got: List[tuple] = []
        with Probe(domain, 'late_stack', watch=False) as probe:
            probe.node.create_subscription(
                Imu, 'imu/data_raw',
                lambda msg, info: got.append((msg, info['received_timestamp'])),
                QoSProfile(depth=5000))
            probe.wait_for(lambda: len(got) >= 3000, what='3000 Imu', nodes=[emulator],
                           period=0.01)
    finally:
        assert emulator.end(signal.SIGINT, timeout=15) == 0, emulator.output()
    assert len(got) >= 3000
    stamps = np.array([m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec for m, _ in got])
    assert np.all(np.diff(stamps) == 1_000_000), 'a tact is missing or out of order'
    start_ns = stamps[0] - 1_000_000  # tact 1 is the first Imu
    stream = GyroStream(make_model('precession', **FIG3), 0.001, int(start_ns), 0.0)
    core = stream.batch(1, len(got))
    rates = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                      for m, _ in got])
    np.testing.assert_array_equal(stamps, core.stamp_ns)
    np.testing.assert_array_equal(rates, core.rate)
    age_ms = (np.array([r for _, r in got]) - stamps) * 1e-6
    print(f'message age at the subscriber: p50 {np.median(age_ms):.3f} ms, '
          f'p99 {np.percentile(age_ms, 99):.3f} ms, max {age_ms.max():.3f} ms')
    # Stale stamps (start taken before the 3 s wait) would be ≥ 3000 ms old; the age itself
    # is a timing figure (benchmarks/message_age.py, README), not asserted to the ms here.
    assert np.median(age_ms) < 500.0, 'the stamps are not taken when tact 0 is published'
    assert age_ms.min() > -0.5, 'stamped in the future: not the wall clock of publication'

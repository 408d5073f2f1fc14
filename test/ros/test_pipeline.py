"""
Each node as its own process (``python -m qref_ros.ros.nodes.<name> --ros-args …``).

A bad parameter ends the process with code 2 and one line on stderr; SIGINT ends a running
node with code 0; the evaluator's bag is complete and readable after SIGINT or SIGTERM. The
test talks to the processes over DDS from a node of its own.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
from typing import Dict, List

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from qref_ros.core import quaternion as quat
from qref_ros.ros import conversions
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_typestore, Stores
from support.nodes import NodeProcess
from support.probe import Probe
import yaml

pytestmark = pytest.mark.ros

EPS = np.finfo(float).eps
TIMEOUT_S = 30.0
EXIT_TIMEOUT_S = 15.0
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _start(name: str, params: Dict[str, str], logs: Path) -> NodeProcess:
    """Start a node on this process's domain; only its stderr goes to its log."""
    return NodeProcess(name, params, None, logs, stdout=False)


def _end(node: NodeProcess, signum: int = signal.SIGINT) -> int:
    return node.end(signum, timeout=EXIT_TIMEOUT_S)


@pytest.fixture
def probe():
    """Give the test a node of its own (no status subscriptions) on this process's domain."""
    with Probe(name='pipeline_probe', watch=False) as p:
        yield p


def _spin_until(probe: Probe, done, nodes: List[NodeProcess]) -> None:
    probe.wait_for(done, timeout=TIMEOUT_S, what='the nodes', nodes=nodes, period=0.02)


@pytest.mark.parametrize('name, param, reason', [
    ('gyro_emulator', 'clock:=sometimes', "clock = 'sometimes' is not allowed: must be one of"),
    ('attitude_integrator', 'input:=twice', "input = 'twice' is not allowed: must be one of"),
    ('drift_evaluator', 'flush_period:=0.0', 'flush_period = 0.0 is not allowed: must be a'),
])
def test_bad_parameter_exits_2_with_one_line(name, param, reason, tmp_path):
    node = _start(name, dict([param.split(':=')]), tmp_path)
    code = node.wait(timeout=TIMEOUT_S)
    err = node.output()
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f'{name}: error: {reason}'), err


def test_emulator_ends_on_sigint(probe, tmp_path):
    got: List[QuaternionStamped] = []
    sub = probe.node.create_subscription(QuaternionStamped, 'truth/orientation', got.append,
                                         RELIABLE)
    proc = _start('gyro_emulator', {'clock': 'realtime', 'dt': '0.01', 'duration': '0.0',
                                    'start_time': '1700000000.5', 'start_on': 'min_subscribers',
                                    'min_subscribers': '[0,0,1]'}, tmp_path)
    try:
        _spin_until(probe, lambda: sub.get_publisher_count() >= 1, [proc])
        _spin_until(probe, lambda: len(got) >= 10, [proc])
    finally:
        code = _end(proc)
    assert code == 0, proc.output()
    stamps = np.array([conversions.ns_from_time(m.header.stamp) for m in got])
    # Late joiners miss the first tacts; what arrives is on the grid start + n·dt.
    assert np.all((stamps - 1_700_000_000_500_000_000) % 10_000_000 == 0)
    assert np.all(np.diff(stamps) == 10_000_000)


def test_integrator_ends_on_sigint(probe, tmp_path):
    proc = _start('attitude_integrator', {'algorithm': 'rotation_vector'}, tmp_path)
    try:
        _spin_until(probe, lambda: probe.node.count_publishers('/attitude/orientation') >= 1
                    and probe.node.count_subscribers('/imu/delta_angle') >= 1, [proc])
    finally:
        code = _end(proc)
    assert code == 0, proc.output()


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_evaluator_bag_is_complete_after_signal(probe, tmp_path: Path, signum):
    """Publish n truth/estimate pairs with a known error; the signal finalises the bag."""
    n, dt_ns, start_ns = 50, 20_000_000, 1_700_000_000_000_000_000
    bag = tmp_path / 'bag'
    errors: List[Vector3Stamped] = []
    error_sub = probe.node.create_subscription(Vector3Stamped, 'drift/error', errors.append,
                                               RELIABLE)
    truth_pub = probe.node.create_publisher(QuaternionStamped, 'truth/orientation', RELIABLE)
    estimate_pub = probe.node.create_publisher(QuaternionStamped, 'attitude/orientation',
                                               RELIABLE)
    proc = _start('drift_evaluator', {'bag': str(bag), 'flush_period': '0.05'}, tmp_path)
    try:
        _spin_until(probe, lambda: truth_pub.get_subscription_count() >= 1
                    and estimate_pub.get_subscription_count() >= 1
                    and error_sub.get_publisher_count() >= 1, [proc])
        t = np.arange(n + 1) * dt_ns * 1e-9
        q_ref = quat.from_rotation_vector(np.outer(t, [0.3, -0.2, 0.1]))
        phi = np.array([1e-3, 2e-3, -3e-3])
        q_est = quat.multiply(quat.from_rotation_vector(phi), q_ref)  # inertial error = φ
        for k in range(n + 1):
            stamp = start_ns + k * dt_ns
            truth_pub.publish(conversions.quaternion_stamped(stamp, 'odom', q_ref[k]))
            if k:
                estimate_pub.publish(conversions.quaternion_stamped(stamp, 'odom', q_est[k]))
        _spin_until(probe, lambda: len(errors) == n, [proc])
    finally:
        code = _end(proc, signum)
    assert code == 0, proc.output()
    got = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in errors])
    # δΛ = Λ_est ∘ Λ̃_ref of unit quaternions: ~4 roundings of O(1) terms per component, and
    # φ ≈ 2·vec δΛ, so 8ε absolute.
    assert np.all(np.abs(got - phi) <= 8 * EPS)

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts['/truth/orientation'] == n + 1
    assert counts['/attitude/orientation'] == n
    assert counts['/drift/error'] == n
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        read = {c.topic: 0 for c in reader.connections}
        recorded = []
        for connection, stamp, raw in reader.messages():
            read[connection.topic] += 1
            if connection.topic == '/drift/error':
                msg = store.deserialize_cdr(raw, connection.msgtype)
                recorded.append((stamp, msg.header.stamp.sec, msg.header.stamp.nanosec,
                                 msg.vector.x, msg.vector.y, msg.vector.z))
        total = reader.message_count
    assert read == counts and total == meta['message_count'] == sum(counts.values())
    assert [r[0] for r in recorded] == [start_ns + k * dt_ns for k in range(1, n + 1)]
    assert [r[1] * 1_000_000_000 + r[2] for r in recorded] == [r[0] for r in recorded]
    assert np.array_equal([r[3:] for r in recorded], got)


def test_a_typo_and_a_foreign_params_file_section_are_warned_about(tmp_path: Path):
    """Both are ignored by rcl in silence; the node names what it ignores."""
    params = tmp_path / 'params.yaml'
    params.write_text('gyro_emulatr:\n  ros__parameters:\n    dt: 0.5\n'
                      '/**:\n  ros__parameters:\n    k1: -0.015\n')
    proc = subprocess.run(
        [sys.executable, '-m', 'qref_ros.ros.nodes.gyro_emulator', '--ros-args', '--params-file',
         str(params), '-p', 'durration:=5.0', '-p', 'duration:=0.05', '-p', 'clock:=fast',
         '-p', 'start_on:=now'], capture_output=True, text=True, timeout=60,
        env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    log = proc.stdout + proc.stderr
    assert ('parameter durration is not a parameter of this node and is ignored (did you mean '
            'duration?)') in log
    assert (f"--params-file {params}: section 'gyro_emulatr' names no node of qref_ros "
            '(gyro_emulator, attitude_integrator, drift_evaluator); its parameters are '
            'ignored') in log
    assert 'configuration: model=' in log and 'published 50 tacts (51 truths)' in log

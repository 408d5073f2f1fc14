"""
Sim time beside a fast emulator: an outside node's /clock never lags a stamp it receives.

gyro_emulator (``clock:=fast``, its own /clock) feeds attitude_integrator and drift_evaluator,
both started with ``use_sim_time:=true``, and an outside rclpy node of this test on
``use_sim_time`` that takes every stamped topic of the emulator and reads its own clock in
each callback. Stamps start at 1000 s, far from the wall clock, so a status stamped by the
wall clock instead of the node's sim-time clock shows at once. The same holds for a recorded
bag replayed by ``qref play --clock``.
"""
from __future__ import annotations

from typing import Dict, List, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, MagneticField
from support import FIG3
from support.bags import run_cli
from support.nodes import NodeProcess, qref_process
from support.probe import Probe

pytestmark = pytest.mark.ros

S = 1_000_000_000
START_S, DT, DURATION = 1000.0, 0.01, 20.0
STEPS = 2000
TOPICS = {'imu/data_raw': Imu, 'imu/delta_angle': Vector3Stamped,
          'imu/delta_velocity': Vector3Stamped, 'imu/mag': MagneticField,
          'truth/orientation': QuaternionStamped}


def _ns(stamp) -> int:
    return stamp.sec * S + stamp.nanosec


class OutsideNode:
    """An rclpy node on sim time taking the emulator's topics: (stamp, clock) per message."""

    def __init__(self, probe: Probe) -> None:
        self.node = probe.add(rclpy.create_node(
            'outside_stack', context=probe.context,
            parameter_overrides=[Parameter('use_sim_time', value=True)]))
        self.seen: Dict[str, List[Tuple[int, int]]] = {topic: [] for topic in TOPICS}
        self.statuses: Dict[str, List[int]] = {}
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, kind in TOPICS.items():
            self.node.create_subscription(kind, topic, self._taker(topic), qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_status, 100)

    def _taker(self, topic: str):
        def take(msg) -> None:
            self.seen[topic].append((_ns(msg.header.stamp),
                                     self.node.get_clock().now().nanoseconds))
        return take

    def _on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.statuses.setdefault(status.name, []).append(_ns(msg.header.stamp))


def test_an_outside_node_on_sim_time_never_holds_a_stamp_ahead_of_its_clock(domain, tmp_path):
    sim = {'use_sim_time': True, 'poll_period': 0.005}
    with Probe(domain, watch=False) as probe:
        outside = OutsideNode(probe)
        nodes = [NodeProcess('attitude_integrator', sim, domain, tmp_path),
                 NodeProcess('drift_evaluator', {**sim, 'bag': str(tmp_path / 'bag')}, domain,
                             tmp_path)]
        try:
            # The evaluator records imu/data_raw, delta_angle, truth; the integrator takes
            # delta and truth; this test's node takes all three.
            emulator = NodeProcess('gyro_emulator', {
                **FIG3, 'clock': 'fast', 'dt': DT, 'duration': DURATION,
                'start_time': START_S, 'start_on': 'min_subscribers',
                'min_subscribers': [2, 3, 3], 'flow_control_topic': 'drift/error',
                'flow_control_window': 400, 'poll_period': 0.005}, domain, tmp_path)
            nodes.append(emulator)

            def all_taken() -> bool:
                code = emulator.poll()
                assert code in (None, 0), emulator.output()
                return code == 0 and all(len(v) >= STEPS for v in outside.seen.values()) \
                    and len(outside.seen['truth/orientation']) == STEPS + 1

            probe.wait_for(all_taken, 60.0, 'every tact on every topic', nodes[:2], 0.02)
            for node in nodes[:2]:
                assert node.end() == 0, node.output()
            probe.spin_for(0.1)  # the nodes' last statuses
        finally:
            for node in nodes:
                node.stop()
    seen, statuses = outside.seen, outside.statuses
    end_ns = round((START_S + DURATION) * S)
    for topic, pairs in seen.items():
        assert len(pairs) == (STEPS + 1 if topic == 'truth/orientation' else STEPS), topic
        behind = [(stamp, clock) for stamp, clock in pairs if clock < stamp]
        assert not behind, (topic, len(behind), behind[:3])
        assert all(clock <= end_ns for _, clock in pairs), topic  # sim time, not the wall's
    # Our nodes on use_sim_time stamp their /diagnostics with sim time: model seconds.
    for name in ('attitude_integrator: attitude', 'drift_evaluator: drift'):
        assert statuses.get(name), (name, list(statuses))
        assert all(START_S * S <= stamp <= end_ns for stamp in statuses[name]), name
    # The emulator stays on the wall clock: it is the source of model time.
    assert min(statuses['gyro_emulator: imu stream']) > end_ns


def test_qref_play_clock_keeps_a_sim_time_node_ahead_of_the_stamps_it_replays(
        domain, tmp_path, capsys):
    """``qref play --clock --restamp keep`` of a recorded bag: the same rule on a replay."""
    bag = tmp_path / 'rec'
    code, _, err = run_cli(capsys, ['record', '--bag', bag, '--dt', DT, '--duration', DURATION,
                                    '--start-time', START_S, '--mag', '--quiet'])
    assert code == 0, err
    with Probe(domain, watch=False) as probe:
        outside = OutsideNode(probe)
        integrator = NodeProcess('attitude_integrator', {'use_sim_time': True}, domain,
                                 tmp_path)
        player = qref_process(['play', str(bag), '--clock', '--restamp', 'keep', '--rate', '10'],
                              domain)
        try:
            probe.wait_for(lambda: player.poll() is not None and all(
                len(v) >= STEPS for v in outside.seen.values()), 60.0,
                'every replayed message', [integrator], 0.02)
            out, err = player.communicate(timeout=30)
            assert player.returncode == 0, out + err
            probe.spin_for(0.2)
        finally:
            if player.poll() is None:
                player.kill()
            integrator.stop()
    end_ns = round((START_S + DURATION) * S)
    for topic, pairs in outside.seen.items():
        assert len(pairs) == (STEPS + 1 if topic == 'truth/orientation' else STEPS), topic
        assert not [(stamp, clock) for stamp, clock in pairs if clock < stamp], topic
        assert all(clock <= end_ns for _, clock in pairs), topic
    stamps = outside.statuses.get('attitude_integrator: attitude')
    assert stamps and all(START_S * S <= stamp <= end_ns for stamp in stamps)

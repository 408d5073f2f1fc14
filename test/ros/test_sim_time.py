"""
Sim time beside a fast emulator: an outside node's /clock never lags a stamp it receives.

gyro_emulator (``clock:=fast``, its own /clock) feeds attitude_integrator and drift_evaluator,
both started with ``use_sim_time:=true``, and an outside rclpy node of this test on
``use_sim_time`` that takes every stamped topic of the emulator and reads its own clock in
each callback. Stamps start at 1000 s, far from the wall clock, so a status stamped by the
wall clock instead of the node's sim-time clock shows at once.
"""
from __future__ import annotations

import time
from typing import Dict, List, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu, MagneticField
from test_faults_support import FIG3, new_domain, NodeProcess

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

    def __init__(self, domain: int) -> None:
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('outside_stack', context=self.context,
                                      parameter_overrides=[Parameter('use_sim_time',
                                                                     value=True)])
        self.seen: Dict[str, List[Tuple[int, int]]] = {topic: [] for topic in TOPICS}
        self.statuses: Dict[str, List[int]] = {}
        qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, kind in TOPICS.items():
            self.node.create_subscription(kind, topic, self._taker(topic), qos)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_status, 100)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _taker(self, topic: str):
        def take(msg) -> None:
            self.seen[topic].append((_ns(msg.header.stamp),
                                     self.node.get_clock().now().nanoseconds))
        return take

    def _on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.statuses.setdefault(status.name, []).append(_ns(msg.header.stamp))

    def spin_until(self, done, timeout: float, nodes: List[NodeProcess]) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, {t: len(v) for t, v in self.seen.items()}
            dead = [n for n in nodes if not n.alive() and n.proc.returncode]
            assert not dead, dead[0].output()
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_an_outside_node_on_sim_time_never_holds_a_stamp_ahead_of_its_clock(tmp_path):
    domain = new_domain()
    outside = OutsideNode(domain)
    sim = {'use_sim_time': True, 'poll_period': 0.005}
    nodes = [NodeProcess('attitude_integrator', sim, domain, tmp_path),
             NodeProcess('drift_evaluator', {**sim, 'bag': str(tmp_path / 'bag')}, domain,
                         tmp_path)]
    try:
        # The evaluator records imu/data_raw, delta_angle, truth; the integrator takes delta
        # and truth; this test's node takes all three.
        nodes.append(NodeProcess('gyro_emulator', {
            **FIG3, 'clock': 'fast', 'dt': DT, 'duration': DURATION,
            'start_time': START_S, 'start_on': 'min_subscribers', 'min_subscribers': [2, 3, 3],
            'flow_control_topic': 'drift/error', 'flow_control_window': 400,
            'poll_period': 0.005}, domain, tmp_path))
        outside.spin_until(lambda: all(len(v) >= STEPS for v in outside.seen.values())
                           and len(outside.seen['truth/orientation']) == STEPS + 1
                           and nodes[2].proc.poll() is not None, 60.0, nodes)
        assert nodes[2].wait() == 0, nodes[2].output()
        for node in nodes[:2]:
            node.signal(2)
            assert node.wait() == 0, node.output()
        outside.executor.spin_once(timeout_sec=0.1)  # the nodes' last statuses
    finally:
        for node in nodes:
            node.stop()
        seen, statuses = outside.seen, outside.statuses
        outside.close()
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

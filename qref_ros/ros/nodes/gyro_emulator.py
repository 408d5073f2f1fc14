"""
gyro_emulator: a reference model published as a delta-angle IMU with exact truth.

Topics: ``imu/data_raw`` (sensor_msgs/Imu, REP-145), ``imu/delta_angle`` (Vector3Stamped,
θ*_n in rad), ``imu/delta_velocity`` (Vector3Stamped, Δv_n in m/s), ``imu/mag``
(MagneticField, T), ``truth/orientation`` (QuaternionStamped, Λ(t_n)), ``emulator/description``
(latched JSON, core.description), ``/clock`` in fast mode, ``emulator/status`` and
``/diagnostics`` at 1 Hz. IMU errors (ros.nodes.emulator_support) corrupt the sensor topics;
timing faults (``timing.<key>``) time and stamp them, with ``imu/time_reference``.
``realtime`` publishes tact n at start + n·Δt/rate_factor (ros.nodes.realtime), ``fast`` as the
consumers take (ros.nodes.fast); tact 0 as ``start_on`` says; EmulatorCore's messages.
"""
from __future__ import annotations

import time
from typing import Any, Dict, List, Optional, Sequence, Union

from qref_ros.core.models import make_model, model_parameter_names
from qref_ros.core.timegrid import check_end, stamp_ns_from_seconds
from qref_ros.ros import topics
from qref_ros.ros.nodes.common import (LATCHED, message_class, publisher, qos_profile, run_node,
                                       subscribe_batches, write_report)
from qref_ros.ros.nodes.emulator_support import (lever_arm_of, loop_status, Reports,
                                                 sensor_line, sensor_models, sensor_specs,
                                                 StartGate, steady_clock, timing_topics)
from qref_ros.ros.nodes.fast import FAST_SPECS, FAST_TICK_S, FastLoop
from qref_ros.ros.nodes.parameters import configuration_line, declare, model_specs, qos_specs
from qref_ros.ros.nodes.parameters import Spec
from qref_ros.ros.nodes.periodic import periodic
from qref_ros.ros.nodes.realtime import REALTIME_SPECS, RealtimeLoop
from qref_ros.stream import cdr
from qref_ros.stream.pacing import START_POLICIES, StartPolicy
from qref_ros.stream.processors import EmulatorCore
from qref_ros.stream.processors.emulator import REFERENCE_FRAME, SENSOR_FRAME
from qref_ros.stream.status import EmulatorStatus
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import String

SENSOR_TOPICS = (topics.IMU_RAW, topics.DELTA_ANGLE, topics.TRUTH, topics.MAGNETIC_FIELD,
                 topics.DELTA_VELOCITY)
"""In the order of EmulatorBatch.messages()."""

SPECS: List[Spec] = [
    *model_specs(),
    Spec('dt', 0.001, 'tact Δt, s (a whole number of ns)', low=0.0, high=10.0, low_open=True),
    Spec('duration', 0.0, 'model time to publish, s (0 = unbounded)', low=0.0),
    Spec('clock', 'realtime', 'realtime (paced, absolute schedule) or fast (as consumers take)',
         choices=('realtime', 'fast')),
    Spec('start_time', 0.0, 'stamp of tact 0, s since the epoch (0 = the wall clock when '
         'tact 0 is published)', low=0.0),
    Spec('frame_id', SENSOR_FRAME, 'sensor frame of the IMU messages (REP-145)'),
    Spec('reference_frame_id', REFERENCE_FRAME, 'frame of the truth quaternion'),
    Spec('gravity', 9.80665, 'gravity magnitude for the specific force, m/s²', low=0.0,
         high=100.0),
    *qos_specs(),
    Spec('start_on', START_POLICIES[0], 'when tact 0 goes out: subscriber (the first '
         'subscriber on imu/data_raw or imu/delta_angle), min_subscribers, or now',
         choices=START_POLICIES),
    Spec('min_subscribers', [1, 1, 1], 'start_on=min_subscribers: matched subscriptions to '
         'wait for on imu/data_raw, imu/delta_angle, truth/orientation'),
    Spec('batch', 50, 'tacts computed per batch (vectorised core call)', low=1, high=10000),
    *FAST_SPECS,
    *REALTIME_SPECS,
    Spec('report_file', '', 'write the closing report (JSON: counts, span, lateness) here'),
    *sensor_specs(),
]


class GyroEmulator(Node):
    """Publishes the increments, mean rates, specific force and truth of a reference model."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('gyro_emulator', **kwargs)
        self.values: Dict[str, Any] = declare(self, SPECS, on_change=self._on_change)
        v = self.values
        model = make_model(v['model'], **{k: v[k] for k in model_parameter_names(v['model'])})
        self.gate = StartGate(StartPolicy(v['start_on'], tuple(v['min_subscribers'])),
                              self.get_logger().info)
        fixed = stamp_ns_from_seconds('start_time', v['start_time']) if v['start_time'] else None
        fast = v['clock'] == 'fast'
        given = getattr(self, '_parameter_overrides', {})
        errors, timing = sensor_models(v, given)
        self.core = EmulatorCore(model, v['dt'], v['duration'], gravity=v['gravity'],
                                 sensor_frame=v['frame_id'], imu_errors=errors, start_ns=fixed,
                                 reference_frame=v['reference_frame_id'],
                                 lever_arm=lever_arm_of(v, given), timing=timing)
        if fixed is None:  # stamps from the wall clock: now (fast) or at tact 0 (realtime)
            now = time.time_ns()
            last = now + (self.core.steps or 0) * self.core.dt_ns
            check_end('duration', v['duration'], now, last)
            if fast:
                self.core.start(now)
        qos = qos_profile(v)
        self.description_pub = publisher(self, topics.EMULATOR_DESCRIPTION, LATCHED)
        self.sensor_pubs = [publisher(self, t, qos) for t in SENSOR_TOPICS + timing_topics(timing)]
        self.imu_pub, self.delta_pub, self.truth_pub, self.mag_pub = self.sensor_pubs[:4]
        self.clock_pub = publisher(self, topics.CLOCK, QoSProfile(depth=10)) if fast else None
        self.exit_code = 0
        self.reports = Reports(self, self.status, self.gate.log_start)
        self.loop: Union[FastLoop, RealtimeLoop]
        if fast:
            self.loop = FastLoop(
                self.core, self._ready, self._publish_tact, self._publish_initial,
                self.clock_pub.publish, self._wait_acked, batch=v['batch'],
                window=v['flow_control_window'], flow_control=bool(v['flow_control_topic']),
                timeout_s=v['flow_control_timeout'])
            periodic(self, FAST_TICK_S, self.loop.tick, clock=steady_clock())
        else:
            self.loop = RealtimeLoop(
                self.core, self._ready, self._publish_tact, self._publish_initial,
                rate_factor=v['rate_factor'], batch=v['batch'], spin_before_s=v['spin_before'],
                priority=v['realtime_priority'], lateness_file=v['lateness_file'],
                warn=self.get_logger().warn)
        if v['flow_control_topic']:
            subscribe_batches(self, message_class(v['flow_control_type']),
                              v['flow_control_topic'], self._on_flow, qos,
                              poll_period_s=v['poll_period'])
        self.get_logger().info('configuration: ' + configuration_line(v, [
            'model', *model_parameter_names(v['model']), 'dt', 'duration', 'clock', 'start_on',
            'start_time', 'rate_factor', 'qos_reliability', 'qos_depth', 'imu_errors', 'seed'])
            + ', ' + sensor_line(errors, timing)
            + f', lever_arm={list(self.core.stream.lever_arm)}')

    @property
    def finished(self) -> bool:
        """Whether everything was published (or publishing failed)."""
        if self.loop.error and not self.exit_code:
            self.get_logger().error(self.loop.error)
            self.exit_code = 1
        return self.loop.finished

    def _on_change(self, updates: Dict[str, Any]) -> None:
        self.values.update(updates)
        if isinstance(self.loop, RealtimeLoop) and 'rate_factor' in updates:
            self.loop.rate_factor, self.loop.rate_changed = updates['rate_factor'], True

    def _on_flow(self, batch: List[bytes]) -> None:
        if isinstance(self.loop, FastLoop):
            self.loop.on_flow(max(map(cdr.header_stamp_ns, batch)))

    def _publish_tact(self, messages: Sequence[Optional[bytes]]) -> None:
        for pub, data in zip(self.sensor_pubs, messages):
            if data is not None:
                pub.publish(data)

    def _wait_acked(self) -> None:
        for pub in self.sensor_pubs:
            pub.wait_for_all_acked(Duration(seconds=1))

    def _ready(self) -> bool:
        """Tact 0 may go (start_on); the gate logs what is missing until then."""
        topic = self.values['flow_control_topic']
        return self.gate.ready(tuple(p.get_subscription_count() for p in self.sensor_pubs[:3]),
                               topic, self.count_publishers(topic) if topic else 1)

    def _publish_initial(self, truth: bytes) -> None:
        """Publish tact 0's truth Λ(t_0) and the description (the evaluator's model)."""
        self.truth_pub.publish(truth)
        v = self.values
        settings = {k: v[k] for k in ('clock', 'rate_factor', 'start_on')}
        self.description_pub.publish(String(data=self.core.description(
            extra={'emulator': settings}).to_json()))
        self.gate.started(f'publishing ({self.values["clock"]}): tact 0 at stamp '
                          f'{self.core.stamp_ns(0)} ns, dt {self.values["dt"]!r} s')
        if self.values['clock'] == 'fast':  # on this node's own loop: say it now
            self.gate.log_start()

    def status(self, health: Any = None, stopping: bool = False) -> EmulatorStatus:
        """Return what emulator/status, /diagnostics and the report file carry."""
        return loop_status(self.loop, self.values['clock'], self.finished,
                           self.gate.waiting_for, health, stopping, self.values['model'])

    def close(self) -> None:
        """Stop publishing, report, let reliable subscribers acknowledge the tail."""
        self.loop.stop()
        self.gate.log_start()  # in real time the start line comes from the 1 Hz report
        status = self.reports.close()
        write_report(self.values['report_file'], status.as_dict())
        if self.loop.lateness and self.loop.lateness.count:
            print(f'gyro_emulator: {self.loop.lateness.line(status.scheduling)}', flush=True)
        print(f'gyro_emulator: {status.exit_line()}', flush=True)
        if self.context.ok():
            for pub in (*self.sensor_pubs, self.reports.diagnostics_pub):
                pub.wait_for_all_acked(Duration(seconds=2))

    def destroy_node(self) -> None:
        """Stop the realtime thread first: it must not publish on destroyed publishers."""
        self.loop.stop()
        super().destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run qref_ros gyro_emulator``."""
    return run_node('gyro_emulator', GyroEmulator, args, lambda node: node.finished)


if __name__ == '__main__':
    raise SystemExit(main())

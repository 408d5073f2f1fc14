"""
gyro_emulator: a reference model published as a delta-angle IMU with exact truth.

Topics: ``imu/data_raw`` (sensor_msgs/Imu, REP-145), ``imu/delta_angle`` (Vector3Stamped,
θ*_n in rad), ``truth/orientation`` (QuaternionStamped, Λ(t_n)) and, in ``fast`` mode,
``/clock``; ``emulator/status`` once a second. ``realtime`` publishes tact n at
start + n·Δt/rate_factor on the monotonic clock (nodes.realtime); ``fast`` publishes as fast
as the consumers take, at most ``flow_control_window`` tacts ahead of the last stamp seen on
``flow_control_topic``. Both start once ``min_subscribers`` are matched. The numbers and
messages are EmulatorCore's (docs/architecture.md).
"""
from __future__ import annotations

import time
from typing import Any, Dict, List, Optional, Sequence, Union

from qref_ros import topics
from qref_ros.core import cdr
from qref_ros.core.lateness import LatenessStats
from qref_ros.core.models import make_model, model_parameter_names
from qref_ros.core.processors import EmulatorCore
from qref_ros.core.processors.emulator import REFERENCE_FRAME, SENSOR_FRAME
from qref_ros.core.status import EmulatorStatus
from qref_ros.core.timegrid import check_end, stamp_ns_from_seconds
from qref_ros.nodes.common import (FLOW_CONTROL_TYPES, message_class, qos_profile, run_node,
                                   subscribe_batches, write_report)
from qref_ros.nodes.fast import FastLoop
from qref_ros.nodes.parameters import declare, model_specs, qos_specs, Spec
from qref_ros.nodes.realtime import RealtimeLoop
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile

SENSOR_TOPICS = (topics.IMU_RAW, topics.DELTA_ANGLE, topics.TRUTH)

SPECS: List[Spec] = [
    *model_specs(),
    Spec('dt', 0.001, 'tact Δt, s (a whole number of ns)', low=0.0, high=10.0, low_open=True),
    Spec('duration', 0.0, 'model time to publish, s (0 = unbounded)', low=0.0),
    Spec('clock', 'realtime', 'realtime (paced, absolute schedule) or fast (as consumers take)',
         choices=('realtime', 'fast')),
    Spec('rate_factor', 1.0, 'realtime only: model seconds per wall second', read_only=False,
         low=1e-3, high=1e3),
    Spec('start_time', 0.0, 'stamp of tact 0, s since the epoch (0 = the wall clock when '
         'tact 0 is published)', low=0.0),
    Spec('frame_id', SENSOR_FRAME, 'sensor frame of the IMU messages (REP-145)'),
    Spec('reference_frame_id', REFERENCE_FRAME, 'frame of the truth quaternion'),
    Spec('gravity', 9.80665, 'gravity magnitude for the specific force, m/s²', low=0.0,
         high=100.0),
    *qos_specs(),
    Spec('flow_control_topic', '', 'fast only: stamped topic whose progress paces publishing'),
    Spec('flow_control_type', FLOW_CONTROL_TYPES[0], 'type of flow_control_topic',
         choices=FLOW_CONTROL_TYPES),
    Spec('flow_control_window', 200, 'fast only: tacts allowed ahead of flow_control_topic',
         low=1, high=100000),
    Spec('min_subscribers', [1, 1, 1], 'matched subscriptions to wait for before tact 0 on '
         'imu/data_raw, imu/delta_angle, truth/orientation ([0, 0, 0]: start at once)'),
    Spec('batch', 50, 'tacts computed per batch (vectorised core call)', low=1, high=10000),
    Spec('spin_before', 0.0002, 'realtime only: busy-wait this long before a tact is due '
         'instead of sleeping, s (0 = sleep only)', low=0.0, high=0.01),
    Spec('realtime_priority', 0, 'realtime only: SCHED_FIFO priority of the publishing thread '
         '(0 = normal; refused by the system: a warning, normal priority)', low=0, high=99),
    Spec('lateness_file', '', 'realtime only: write the lateness of every tact (int64 ns) here'),
    Spec('report_file', '', 'write the closing report (JSON: counts, span, lateness) here'),
]


class GyroEmulator(Node):
    """Publishes the increments, mean rates, specific force and truth of a reference model."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('gyro_emulator', **kwargs)
        self.values: Dict[str, Any] = declare(self, SPECS, on_change=self._on_change)
        v = self.values
        model = make_model(v['model'], **{k: v[k] for k in model_parameter_names(v['model'])})
        need = list(v['min_subscribers'])
        if len(need) != 3 or any(n < 0 for n in need):
            raise ValueError(f'min_subscribers = {need} is not allowed: must be 3 integers >= 0 '
                             '(imu/data_raw, imu/delta_angle, truth/orientation)')
        fixed = stamp_ns_from_seconds('start_time', v['start_time']) if v['start_time'] else None
        fast = v['clock'] == 'fast'
        self.core = EmulatorCore(model, v['dt'], v['duration'], gravity=v['gravity'],
                                 sensor_frame=v['frame_id'],
                                 reference_frame=v['reference_frame_id'], start_ns=fixed)
        if fixed is None:  # stamps from the wall clock: now (fast) or at tact 0 (realtime)
            now = time.time_ns()
            last = now + (self.core.steps or 0) * self.core.dt_ns
            check_end('duration', v['duration'], now, last)
            if fast:
                self.core.start(now)
        qos = qos_profile(v)
        self.sensor_pubs = [self.create_publisher(message_class(topics.PIPELINE_TOPICS[t]), t,
                                                  qos) for t in SENSOR_TOPICS]
        self.imu_pub, self.delta_pub, self.truth_pub = self.sensor_pubs
        self.clock_pub = (self.create_publisher(message_class(topics.PIPELINE_TOPICS[
            topics.CLOCK]), topics.CLOCK, QoSProfile(depth=10)) if fast else None)
        self.status_pub = self.create_publisher(message_class(topics.PIPELINE_TOPICS[
            topics.EMULATOR_STATUS]), topics.EMULATOR_STATUS, topics.STATUS_DEPTH)
        self.exit_code = 0
        self.lateness = LatenessStats('' if fast else v['lateness_file'])
        self.create_timer(1.0, self._report)
        self.loop: Union[FastLoop, RealtimeLoop]
        if fast:
            self.loop = FastLoop(
                self.core, self._ready, self._publish_tact, self.truth_pub.publish,
                self.clock_pub.publish, self._wait_acked, batch=v['batch'],
                window=v['flow_control_window'], flow_control=bool(v['flow_control_topic']))
            self.create_timer(0.005, self.loop.tick)
        else:
            self.loop = RealtimeLoop(
                self.core, self._ready, self._publish_tact, self.truth_pub.publish,
                rate_factor=v['rate_factor'], batch=v['batch'], spin_before_s=v['spin_before'],
                priority=v['realtime_priority'], lateness=self.lateness,
                warn=self.get_logger().warn)
        if v['flow_control_topic']:
            subscribe_batches(self, message_class(v['flow_control_type']),
                              v['flow_control_topic'], self._on_flow, qos)

    @property
    def finished(self) -> bool:
        """Whether everything was published (or publishing failed)."""
        if self.loop.error and not self.exit_code:
            self.get_logger().error(self.loop.error)
            self.exit_code = 1
        return self.loop.finished

    def published_tacts(self) -> int:
        """Increments published so far."""
        return max(0, self.loop.next_index - 1)

    def _on_change(self, updates: Dict[str, Any]) -> None:
        self.values.update(updates)
        if isinstance(self.loop, RealtimeLoop) and 'rate_factor' in updates:
            self.loop.rate_factor = updates['rate_factor']
            self.loop.rate_changed = True

    def _on_flow(self, batch: List[bytes]) -> None:
        if isinstance(self.loop, FastLoop):
            self.loop.on_flow(max(map(cdr.header_stamp_ns, batch)))

    def _publish_tact(self, messages: Sequence[bytes]) -> None:
        for publisher, data in zip(self.sensor_pubs, messages):
            publisher.publish(data)

    def _wait_acked(self) -> None:
        for publisher in self.sensor_pubs:
            publisher.wait_for_all_acked(Duration(seconds=1))

    def _ready(self) -> bool:
        """Every topic has its subscribers and the flow-control topic a publisher."""
        if any(p.get_subscription_count() < need
               for p, need in zip(self.sensor_pubs, self.values['min_subscribers'])):
            return False
        topic = self.values['flow_control_topic']
        return not topic or self.count_publishers(topic) > 0

    def status(self) -> EmulatorStatus:
        """Return what emulator/status and the report file carry."""
        started = self.loop.started_ns
        truths = self.published_tacts() + 1 if started else 0
        status = EmulatorStatus(self.values['clock'], self.published_tacts(), truths,
                                self.finished, (time.monotonic_ns() - started) * 1e-9
                                if started else 0.0)
        if isinstance(self.loop, RealtimeLoop):
            status.lateness = self.lateness.summary()
        status.scheduling = self.loop.scheduling
        return status

    def _report(self) -> None:
        self.status_pub.publish(self.status().cdr(self.get_clock().now().nanoseconds))

    def close(self) -> None:
        """Stop publishing, report, let reliable subscribers acknowledge the tail."""
        self.loop.stop()
        self.lateness.close()
        status = self.status()
        write_report(self.values['report_file'], status.as_dict())
        if self.lateness.count:
            print(f'gyro_emulator: {self.lateness.line(status.scheduling)}', flush=True)
        span = f' in {status.span_s:.3f} s from tact 0' if status.truths else ''
        print(f'gyro_emulator: published {status.published_tacts} tacts ({status.truths} '
              f'truths){span}', flush=True)
        if self.context.ok():
            for publisher in self.sensor_pubs:
                publisher.wait_for_all_acked(Duration(seconds=2))

    def destroy_node(self) -> None:
        """Stop the realtime thread first: it must not publish on destroyed publishers."""
        self.loop.stop()
        super().destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run qref_ros gyro_emulator``."""
    return run_node('gyro_emulator', GyroEmulator, args, lambda node: node.finished)


if __name__ == '__main__':
    raise SystemExit(main())

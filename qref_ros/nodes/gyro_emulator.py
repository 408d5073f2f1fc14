"""
gyro_emulator: a reference model published as a delta-angle IMU with exact truth.

Topics: ``imu/data_raw`` (sensor_msgs/Imu, REP-145), ``imu/delta_angle`` (Vector3Stamped,
θ*_n in rad), ``truth/orientation`` (QuaternionStamped, Λ(t_n)) and, in ``fast`` mode,
``/clock``. Stamps are start + n·Δt in integer ns. ``realtime`` publishes tact n at
start + n·Δt/rate_factor on the monotonic clock, from its own thread (an absolute schedule:
no cumulative drift; a late tact goes out late, never skipped). ``fast`` publishes as fast as
the consumers take: with ``flow_control_topic`` set it stays at most ``flow_control_window``
tacts ahead of the last stamp seen there (e.g. ``drift/error``, the end of the pipeline).
"""
from __future__ import annotations

from decimal import Decimal
import threading
import time
from typing import Any, Dict, List, Optional

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
from qref_ros import conversions
from qref_ros.bag.cdr import encode_tacts
from qref_ros.core.models import make_model, model_parameter_names, MODELS
from qref_ros.core.stream import GyroStream, StreamBatch
from qref_ros.nodes.common import (FLOW_CONTROL_TYPES, message_class, qos_profile, run_node,
                                   stamp_ns_of_cdr, subscribe_draining)
from qref_ros.nodes.parameters import declare, qos_specs, Spec
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

SPECS: List[Spec] = [
    Spec('model', 'precession', 'reference model', choices=tuple(MODELS)),
    Spec('k1', -0.015, 'precession/three_frequency frequency k1, rad/s', low=-1e4, high=1e4),
    Spec('k2', 0.025, 'precession/three_frequency frequency k2, rad/s', low=-1e4, high=1e4),
    Spec('k3', 0.005, 'precession/three_frequency frequency k3, rad/s', low=-1e4, high=1e4),
    Spec('xi', 0.6, 'precession xi (xi² + eta² = 1)', low=-1.0, high=1.0),
    Spec('eta', 0.8, 'precession eta (xi² + eta² = 1)', low=-1.0, high=1.0),
    Spec('half_angle', 0.01, 'coning half-angle, rad', low=0.0, high=3.14159265358979,
         low_open=True),
    Spec('coning_rate', 6.283185307179586, 'coning rate, rad/s', low=-1e4, high=1e4),
    Spec('dt', 0.001, 'tact Δt, s (a whole number of ns)', low=0.0, high=10.0, low_open=True),
    Spec('duration', 0.0, 'model time to publish, s (0 = unbounded)', low=0.0),
    Spec('clock', 'realtime', 'realtime (paced, absolute schedule) or fast (as consumers take)',
         choices=('realtime', 'fast')),
    Spec('rate_factor', 1.0, 'realtime only: model seconds per wall second', read_only=False,
         low=1e-3, high=1e3),
    Spec('start_time', 0.0, 'stamp of tact 0, s since the epoch (0 = now)', low=0.0),
    Spec('frame_id', 'imu_link', 'sensor frame of the IMU messages (REP-145)'),
    Spec('reference_frame_id', 'odom', 'frame of the truth quaternion'),
    Spec('gravity', 9.80665, 'gravity magnitude for the specific force, m/s²', low=0.0,
         high=100.0),
    *qos_specs(),
    Spec('flow_control_topic', '', 'fast only: stamped topic whose progress paces publishing'),
    Spec('flow_control_type', FLOW_CONTROL_TYPES[0], 'type of flow_control_topic',
         choices=FLOW_CONTROL_TYPES),
    Spec('flow_control_window', 200, 'fast only: tacts allowed ahead of flow_control_topic',
         low=1, high=100000),
    Spec('min_subscribers', [1, 1, 1], 'fast only: matched subscriptions to wait for on '
         'imu/data_raw, imu/delta_angle, truth/orientation'),
    Spec('batch', 50, 'tacts computed per batch (vectorised core call)', low=1, high=10000),
]


def _start_ns(seconds: float) -> int:
    """
    Stamp of tact 0 in integer ns from the ``start_time`` parameter (s since the epoch).

    ``seconds * 1e9`` would round to 256 ns near today's epoch seconds (doubles there are 256
    apart), so the decimal text of the double, i.e. what was written, is scaled exactly.
    """
    return int((Decimal(repr(seconds)) * 10 ** 9).to_integral_value())


class GyroEmulator(Node):
    """Publishes the increments, mean rates, specific force and truth of a reference model."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('gyro_emulator', **kwargs)
        self.values: Dict[str, Any] = declare(self, SPECS, on_change=self._on_change)
        v = self.values
        name = v['model']
        model = make_model(name, **{k: v[k] for k in model_parameter_names(name)})
        need = list(v['min_subscribers'])
        if len(need) != 3 or any(n < 0 for n in need):
            raise ValueError(f'min_subscribers = {need} is not allowed: must be 3 integers >= 0 '
                             '(imu/data_raw, imu/delta_angle, truth/orientation)')
        start_ns = _start_ns(v['start_time']) if v['start_time'] > 0 else time.time_ns()
        self.stream = GyroStream(model, v['dt'], start_ns, v['duration'], v['gravity'])
        qos = qos_profile(v)
        self.imu_pub = self.create_publisher(Imu, 'imu/data_raw', qos)
        self.delta_pub = self.create_publisher(Vector3Stamped, 'imu/delta_angle', qos)
        self.truth_pub = self.create_publisher(QuaternionStamped, 'truth/orientation', qos)
        self.clock_pub = (self.create_publisher(Clock, '/clock', QoSProfile(depth=10))
                          if v['clock'] == 'fast' else None)
        self.next_index = 0
        """Next tact to publish; tact 0 is the truth at t_0 alone."""
        self.flow_stamp_ns = -1
        self.finished = False
        self.lateness_ns: List[int] = []
        self._stop = threading.Event()
        self._rate_changed = False
        if v['flow_control_topic']:
            subscribe_draining(self, message_class(v['flow_control_type']),
                               v['flow_control_topic'], self._on_flow, qos)
        if v['clock'] == 'fast':
            self.create_timer(0.005, self._fast_tick)
            self._thread: Optional[threading.Thread] = None
        else:
            self._thread = threading.Thread(target=self._realtime_loop, daemon=True)
            self._thread.start()

    def _on_change(self, updates: Dict[str, Any]) -> None:
        self.values.update(updates)
        self._rate_changed = True

    def _on_flow(self, cdr: bytes) -> None:
        self.flow_stamp_ns = max(self.flow_stamp_ns, stamp_ns_of_cdr(cdr))
        self._pump()

    def _publish(self, batch: StreamBatch) -> None:
        imu, delta, truth = encode_tacts(batch.stamp_ns, batch.rate, batch.specific_force,
                                         batch.increment, batch.truth, self.values['frame_id'],
                                         self.values['reference_frame_id'])
        for k in range(batch.index.size):
            self.imu_pub.publish(imu[k])
            self.delta_pub.publish(delta[k])
            self.truth_pub.publish(truth[k])
        if self.clock_pub is not None and batch.index.size:
            self.clock_pub.publish(conversions.clock(int(batch.stamp_ns[-1])))

    def _publish_initial_truth(self) -> None:
        stamp = self.stream.stamp_ns(0)
        self.truth_pub.publish(conversions.quaternion_stamped(
            stamp, self.values['reference_frame_id'], self.stream.initial_truth()))
        if self.clock_pub is not None:
            self.clock_pub.publish(conversions.clock(stamp))
        self.next_index = 1

    def _ready(self) -> bool:
        """Fast mode: every topic has its subscribers and the flow-control topic a publisher."""
        publishers = (self.imu_pub, self.delta_pub, self.truth_pub)
        if any(p.get_subscription_count() < need
               for p, need in zip(publishers, self.values['min_subscribers'])):
            return False
        topic = self.values['flow_control_topic']
        return not topic or self.count_publishers(topic) > 0

    def _done(self) -> bool:
        return self.stream.steps is not None and self.next_index > self.stream.steps

    def _fast_tick(self) -> None:
        """Start once the graph is ready; without flow control, one acknowledged batch a tick."""
        if self.finished:
            return
        if self.next_index == 0:
            if not self._ready():
                return
            self._publish_initial_truth()
        if not self.values['flow_control_topic'] and not self._done():
            self._publish_next(self.values['batch'])
            for publisher in (self.imu_pub, self.delta_pub, self.truth_pub):
                publisher.wait_for_all_acked(Duration(seconds=1))
        self._pump()

    def _pump(self) -> None:
        """Publish as far ahead of the flow-control stamp as the window allows."""
        if self.next_index == 0 or self.finished:
            return
        if self.values['flow_control_topic']:
            window = self.values['flow_control_window']
            acked = max(0, (self.flow_stamp_ns - self.stream.start_ns) // self.stream.dt_ns)
            # Publish only whole batches (or the tail): one vectorised core call per batch.
            room = acked + window - self.next_index + 1
            remaining = (self.stream.steps - self.next_index + 1 if self.stream.steps is not None
                         else room)
            while not self._done() and room >= min(self.values['batch'], remaining):
                count = min(self.values['batch'], room)
                self._publish_next(count)
                room -= count
                remaining -= count
        if self._done():
            self.finished = self._flow_caught_up()

    def _publish_next(self, count: int) -> None:
        batch = self.stream.batch(self.next_index, count)
        self._publish(batch)
        self.next_index += batch.index.size

    def _flow_caught_up(self) -> bool:
        if not self.values['flow_control_topic']:
            return True
        return self.flow_stamp_ns >= self.stream.stamp_ns(self.next_index - 1)

    def _realtime_loop(self) -> None:
        """Publish tact n at t0 + n·Δt/rate_factor on the monotonic clock, from this thread."""
        anchor_index, anchor_ns = 0, time.monotonic_ns()
        period_ns = self.stream.dt_ns / self.values['rate_factor']
        self._publish_initial_truth()
        while not self._stop.is_set() and not self._done():
            if self._rate_changed:
                self._rate_changed = False
                anchor_ns += round((self.next_index - anchor_index) * period_ns)
                anchor_index = self.next_index
                period_ns = self.stream.dt_ns / self.values['rate_factor']
            due_ns = anchor_ns + round((self.next_index - anchor_index) * period_ns)
            wait_ns = due_ns - time.monotonic_ns()
            if wait_ns > 0:
                self._stop.wait(wait_ns * 1e-9)
                continue
            self.lateness_ns.append(-wait_ns)
            self._publish(self.stream.batch(self.next_index, 1))
            self.next_index += 1
        self.finished = True

    def published_tacts(self) -> int:
        """Return the number of increments published so far."""
        return max(0, self.next_index - 1)

    def _stop_thread(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        """Stop publishing and give reliable subscribers a moment to acknowledge the tail."""
        self._stop_thread()
        for publisher in (self.imu_pub, self.delta_pub, self.truth_pub):
            publisher.wait_for_all_acked(Duration(seconds=2))

    def destroy_node(self) -> None:
        """Stop the realtime thread first: it must not publish on destroyed publishers."""
        self._stop_thread()
        super().destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run qref_ros gyro_emulator``."""
    return run_node('gyro_emulator', GyroEmulator, args, lambda node: node.finished)


if __name__ == '__main__':
    raise SystemExit(main())

"""
gyro_emulator: a reference model published as a delta-angle IMU with exact truth.

Topics: ``imu/data_raw`` (sensor_msgs/Imu, REP-145), ``imu/delta_angle`` (Vector3Stamped,
θ*_n in rad), ``truth/orientation`` (QuaternionStamped, Λ(t_n)) and, in ``fast`` mode,
``/clock``. Stamps are start + n·Δt in integer ns. ``realtime`` publishes tact n at
start + n·Δt/rate_factor on the monotonic clock, from its own thread (an absolute schedule:
no cumulative drift; a late tact goes out late, never skipped). ``fast`` publishes as fast as
the consumers take: with ``flow_control_topic`` set it stays at most ``flow_control_window``
tacts ahead of the last stamp seen there (e.g. ``drift/error``, the end of the pipeline).
Both modes start once ``min_subscribers`` are matched, so no tact goes into an empty graph.

Real-time pacing: the messages of ``batch`` tacts are computed and encoded ahead, right after
a tact went out; the thread sleeps until ``spin_before`` before a tact is due and spins on the
monotonic clock for the rest, optionally at SCHED_FIFO ``realtime_priority``. Lateness (send
time − due time, per tact) is published on ``emulator/status`` once a second (p50/p99/max and
the mean of the first and last windows: cumulative lag shows as a growing last window),
printed as one line at exit, and written raw to ``lateness_file`` (int64 ns) when set.
"""
from __future__ import annotations

from decimal import Decimal
import gc
import os
import threading
import time
from typing import Any, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
from qref_ros import conversions
from qref_ros.bag.cdr import encode_tacts
from qref_ros.core.models import make_model, model_parameter_names, MODELS
from qref_ros.core.stream import GyroStream, StreamBatch
from qref_ros.nodes.common import (FLOW_CONTROL_TYPES, message_class, qos_profile, run_node,
                                   stamp_ns_of_cdr, subscribe_batches)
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
    Spec('min_subscribers', [1, 1, 1], 'matched subscriptions to wait for before tact 0 on '
         'imu/data_raw, imu/delta_angle, truth/orientation ([0, 0, 0]: start at once)'),
    Spec('batch', 50, 'tacts computed per batch (vectorised core call)', low=1, high=10000),
    Spec('spin_before', 0.0002, 'realtime only: busy-wait this long before a tact is due '
         'instead of sleeping, s (0 = sleep only)', low=0.0, high=0.01),
    Spec('realtime_priority', 0, 'realtime only: SCHED_FIFO priority of the publishing thread '
         '(0 = normal; refused by the system: a warning, normal priority)', low=0, high=99),
    Spec('lateness_file', '', 'realtime only: write the lateness of every tact (int64 ns) here'),
]

HISTOGRAM_FINE_NS = 1000
"""Lateness histogram: 1 µs bins up to 20 ms, then 100 µs bins up to 2 s, then one overflow."""
HISTOGRAM_FINE_BINS = 20000
HISTOGRAM_COARSE_NS = 100_000
HISTOGRAM_COARSE_BINS = 19800
WINDOW = 1000
"""Tacts in the first and in the last window of the lateness statistics."""


class LatenessStats:
    """
    Per-tact lateness in constant memory: histogram percentiles, max, first and last window.

    Percentiles are exact to the bin (1 µs below 20 ms). The mean of the first and of the
    last ``WINDOW`` tacts shows cumulative lag: on an absolute schedule it does not grow.
    """

    def __init__(self, path: str = '') -> None:
        self.count = 0
        self.max_ns = 0
        self.total_ns = 0
        self.over_1ms = 0
        self.bins = np.zeros(HISTOGRAM_FINE_BINS + HISTOGRAM_COARSE_BINS + 1, dtype=np.int64)
        self.first: List[int] = []
        self.last = np.zeros(WINDOW, dtype=np.int64)
        self._raw = np.zeros(4096, dtype=np.int64)
        self._raw_used = 0
        self._file = open(path, 'wb') if path else None

    def add(self, lateness_ns: int) -> None:
        """Take the lateness of one tact."""
        late = max(0, int(lateness_ns))
        index = late // HISTOGRAM_FINE_NS
        if index >= HISTOGRAM_FINE_BINS:
            index = min(HISTOGRAM_FINE_BINS + (late - HISTOGRAM_FINE_BINS * HISTOGRAM_FINE_NS)
                        // HISTOGRAM_COARSE_NS, self.bins.size - 1)
        self.bins[index] += 1
        if len(self.first) < WINDOW:
            self.first.append(late)
        self.last[self.count % WINDOW] = late
        self.count += 1
        self.total_ns += late
        self.over_1ms += late >= 1_000_000
        self.max_ns = max(self.max_ns, late)
        if self._file is not None:
            self._raw[self._raw_used] = late
            self._raw_used += 1
            if self._raw_used == self._raw.size:
                self._dump()

    def _dump(self) -> None:
        self._file.write(self._raw[:self._raw_used].tobytes())
        self._raw_used = 0

    def percentile_ns(self, q: float) -> int:
        """Upper edge of the bin holding the q-th percentile (0 < q ≤ 100), at most the max."""
        if self.count == 0:
            return 0
        rank = max(1, int(np.ceil(q / 100.0 * self.count)))
        index = int(np.searchsorted(np.cumsum(self.bins), rank))
        if index < HISTOGRAM_FINE_BINS:
            upper = (index + 1) * HISTOGRAM_FINE_NS
        else:
            upper = (HISTOGRAM_FINE_BINS * HISTOGRAM_FINE_NS
                     + (index - HISTOGRAM_FINE_BINS + 1) * HISTOGRAM_COARSE_NS)
        return min(upper, self.max_ns)

    def windows_ns(self) -> Tuple[float, float]:
        """Mean lateness of the first and of the last ``WINDOW`` tacts, ns."""
        if self.count == 0:
            return 0.0, 0.0
        last = self.last if self.count >= WINDOW else self.last[:self.count]
        return float(np.mean(self.first)), float(np.mean(last))

    def summary(self) -> Dict[str, Any]:
        """Figures of ``emulator/status`` and of the exit line, in µs."""
        first, last = self.windows_ns()
        return {'tacts_timed': self.count,
                'lateness_p50_us': self.percentile_ns(50) / 1e3,
                'lateness_p99_us': self.percentile_ns(99) / 1e3,
                'lateness_max_us': self.max_ns / 1e3,
                'lateness_mean_us': self.total_ns / max(1, self.count) / 1e3,
                'lateness_first_window_mean_us': first / 1e3,
                'lateness_last_window_mean_us': last / 1e3,
                'late_over_1ms': self.over_1ms}

    def close(self) -> None:
        """Write what is buffered to ``lateness_file`` and close it."""
        if self._file is not None:
            self._dump()
            self._file.close()
            self._file = None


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
        self.exit_code = 0
        self.started_ns = 0
        self.lateness = LatenessStats(v['lateness_file'] if v['clock'] == 'realtime' else '')
        self.scheduling = 'normal'
        self.status_pub = self.create_publisher(DiagnosticArray, 'emulator/status', 10)
        self.create_timer(1.0, self._report)
        self._stop = threading.Event()
        self._rate_changed = False
        if v['flow_control_topic']:
            subscribe_batches(self, message_class(v['flow_control_type']),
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

    def _on_flow(self, batch: List[bytes]) -> None:
        self.flow_stamp_ns = max(self.flow_stamp_ns, *(stamp_ns_of_cdr(cdr) for cdr in batch))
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
        self.started_ns = time.monotonic_ns()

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
        try:
            while not self._ready():
                if self._stop.wait(0.01):
                    return
            self._raise_priority()
            self._realtime_schedule()
        except Exception as error:  # noqa: B902 - one line in the log, the node exits 1
            if not self._stop.is_set():
                self.get_logger().error(f'realtime publishing failed: {error!r}')
                self.exit_code = 1
        finally:
            self.finished = True

    def _raise_priority(self) -> None:
        """SCHED_FIFO for this thread; and the start-up objects out of the collector's way."""
        priority = self.values['realtime_priority']
        if priority <= 0:
            return
        # A full collection of everything imported and built so far took 1-20 ms here, in
        # whichever thread triggered it; frozen objects are not scanned again.
        gc.collect()
        gc.freeze()
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            self.scheduling = f'SCHED_FIFO {priority}'
        except (OSError, AttributeError) as error:
            self.get_logger().warn(f'realtime_priority = {priority} refused by the system '
                                   f'({error}); publishing at normal priority')

    def _encoded(self, first: int) -> List[Tuple[bytes, bytes, bytes]]:
        """Messages of the ``batch`` tacts from ``first`` on, ready to publish."""
        batch = self.stream.batch(first, self.values['batch'])
        imu, delta, truth = encode_tacts(batch.stamp_ns, batch.rate, batch.specific_force,
                                         batch.increment, batch.truth, self.values['frame_id'],
                                         self.values['reference_frame_id'])
        return list(zip(imu, delta, truth))[::-1]

    def _realtime_schedule(self) -> None:
        """Sleep until ``spin_before`` ahead of each due time, spin, publish, compute ahead."""
        spin_ns = round(self.values['spin_before'] * 1e9)
        ahead = [] if self._done_at(1) else self._encoded(1)
        stop, clock = self._stop, time.monotonic_ns
        anchor_index, anchor_ns = 0, clock()
        period_ns = self.stream.dt_ns / self.values['rate_factor']
        self._publish_initial_truth()
        while not stop.is_set() and not self._done():
            if self._rate_changed:
                self._rate_changed = False
                anchor_ns += round((self.next_index - anchor_index) * period_ns)
                anchor_index = self.next_index
                period_ns = self.stream.dt_ns / self.values['rate_factor']
            due_ns = anchor_ns + round((self.next_index - anchor_index) * period_ns)
            wait_ns = due_ns - clock()
            if wait_ns > spin_ns:
                stop.wait((wait_ns - spin_ns) * 1e-9)
                continue
            now = clock()
            while now < due_ns:
                now = clock()
            imu, delta, truth = ahead.pop()
            self.imu_pub.publish(imu)
            self.delta_pub.publish(delta)
            self.truth_pub.publish(truth)
            self.lateness.add(now - due_ns)
            self.next_index += 1
            if not ahead and not self._done():
                ahead = self._encoded(self.next_index)

    def _done_at(self, index: int) -> bool:
        return self.stream.steps is not None and index > self.stream.steps

    def _report(self) -> None:
        """Publish emulator/status once a second: progress and, in realtime, lateness."""
        pairs: Dict[str, Any] = {'clock': self.values['clock'],
                                 'published_tacts': self.published_tacts(),
                                 'finished': self.finished}
        if self.values['clock'] == 'realtime':
            pairs.update(self.lateness.summary())
            pairs['scheduling'] = self.scheduling
        status = DiagnosticStatus(name='gyro_emulator', hardware_id='qref_ros',
                                  message='finished' if self.finished else 'publishing')
        status.values = [KeyValue(key=k, value=str(x)) for k, x in pairs.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(array)

    def lateness_line(self) -> str:
        """Return one line with the realtime lateness figures of the run."""
        s = self.lateness.summary()
        return (f'gyro_emulator: lateness over {s["tacts_timed"]} tacts: '
                f'p50 {s["lateness_p50_us"]:.0f} us, p99 {s["lateness_p99_us"]:.0f} us, '
                f'max {s["lateness_max_us"]:.0f} us; mean of the first/last {WINDOW} '
                f'{s["lateness_first_window_mean_us"]:.0f}/'
                f'{s["lateness_last_window_mean_us"]:.0f} us; {s["late_over_1ms"]} over 1 ms '
                f'({self.scheduling} scheduling)')

    def published_tacts(self) -> int:
        """Return the number of increments published so far."""
        return max(0, self.next_index - 1)

    def _stop_thread(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        """Stop publishing, report the lateness, let reliable subscribers acknowledge the tail."""
        self._stop_thread()
        self.lateness.close()
        if self.lateness.count:
            print(self.lateness_line(), flush=True)
        truths = self.published_tacts() + 1 if self.next_index else 0
        span = (f' in {(time.monotonic_ns() - self.started_ns) * 1e-9:.3f} s from tact 0'
                if self.next_index else '')
        print(f'gyro_emulator: published {self.published_tacts()} tacts ({truths} truths){span}',
              flush=True)
        if self.context.ok():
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

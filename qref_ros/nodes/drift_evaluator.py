"""
drift_evaluator: the drift of any attitude estimate against the truth, recorded to a bag.

Matches ``estimate_topic`` (QuaternionStamped or Imu, so any ROS attitude stack can be
judged) and ``truth/orientation`` by exact stamp; publishes ``drift/error`` (Vector3Stamped,
φ in rad) per match and ``drift/status`` (DiagnosticArray) once a second; records
``bag_topics`` and its own outputs to a rosbag2 MCAP bag directory. Messages are logged at
their header stamp (model time), so the bag plays back at the model's pace; the publish time
is the receive time. SIGINT or SIGTERM finalise the bag; a full disk ends the node with exit
code 1 and a bag finalised up to what fit.
"""
from __future__ import annotations

import time
from typing import Any, Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped
from qref_ros import conversions
from qref_ros.bag import BagError, BagWriter, QosProfile
from qref_ros.bag.cdr import encode_vector3_stamped
from qref_ros.core.evaluation import StampMatcher
from qref_ros.nodes.common import (decode, message_class, qos_profile, run_node,
                                   stamp_ns_of_cdr, subscribe_batches)
from qref_ros.nodes.parameters import declare, qos_specs, Spec
from qref_ros.topics import absolute, DEFAULT_BAG_TOPICS, EVALUATOR_OUTPUTS, PIPELINE_TOPICS
from rclpy.node import Node
from rclpy.serialization import serialize_message

ESTIMATE_TYPES = {'QuaternionStamped': 'geometry_msgs/msg/QuaternionStamped',
                  'Imu': 'sensor_msgs/msg/Imu'}

SPECS: List[Spec] = [
    Spec('estimate_topic', 'attitude/orientation', 'attitude estimate to judge'),
    Spec('estimate_type', 'QuaternionStamped', 'type of estimate_topic',
         choices=tuple(ESTIMATE_TYPES)),
    Spec('truth_topic', 'truth/orientation', 'exact attitude (QuaternionStamped)'),
    Spec('frame', 'inertial', 'error frame: inertial (Λ_est ∘ Λ̃_ref) or body (Λ̃_ref ∘ Λ_est)',
         choices=('inertial', 'body')),
    Spec('bag', '', 'bag directory to record (empty: no recording)'),
    Spec('bag_topics', list(DEFAULT_BAG_TOPICS), 'topics to record (pipeline topic names)'),
    Spec('overwrite', False, 'replace an existing bag directory'),
    Spec('compression', 'none', 'MCAP chunk compression', choices=('none', 'zstd', 'lz4')),
    Spec('flush_period', 1.0, 'seconds of data a SIGKILL can cost at most (chunk period)',
         low=0.01, high=3600.0),
    Spec('buffer_limit', 10000, 'stamps buffered per stream while waiting for a match',
         low=1, high=10 ** 7),
    Spec('restart_after', 1.0, 'a truth stamp jump of this many seconds is a restart',
         low=0.0, high=1e9, low_open=True),
    *qos_specs(),
]


class DriftEvaluator(Node):
    """Matches, publishes the error, and records."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('drift_evaluator', **kwargs)
        self.values: Dict[str, Any] = declare(self, SPECS)
        v = self.values
        self.exit_code = 0
        self.matcher = StampMatcher(frame=v['frame'], buffer_limit=v['buffer_limit'],
                                    restart_after_ns=round(v['restart_after'] * 1e9))
        qos = qos_profile(v)
        self.error_pub = self.create_publisher(message_class(PIPELINE_TOPICS['drift/error']),
                                               'drift/error', qos)
        self.status_pub = self.create_publisher(DiagnosticArray, 'drift/status', 10)
        self.estimate_class = message_class(ESTIMATE_TYPES[v['estimate_type']])
        self.writer: Optional[BagWriter] = None
        self.channels: Dict[str, int] = {}
        self.subscriptions_by_topic: Dict[str, Any] = {}
        topics = self._topics()
        if v['bag']:
            self.writer = self._open_bag(topics)
        for topic, type_name in topics.items():
            if topic in EVALUATOR_OUTPUTS:
                continue
            self.subscriptions_by_topic[topic] = subscribe_batches(
                self, message_class(type_name), topic, self._handler(topic), qos)
        self.create_timer(1.0, self._report)
        if self.writer is not None:
            self.create_timer(v['flush_period'], self._flush)

    def _topics(self) -> Dict[str, str]:
        """Topics to subscribe or record: truth, estimate, and the bag topics."""
        v = self.values
        topics = {v['truth_topic']: PIPELINE_TOPICS['truth/orientation'],
                  v['estimate_topic']: ESTIMATE_TYPES[v['estimate_type']]}
        if v['bag']:
            for topic in v['bag_topics']:
                if topic not in topics:
                    if topic not in PIPELINE_TOPICS:
                        raise ValueError(f'bag_topics = {topic!r} is not allowed: must be '
                                         f'pipeline topics ({", ".join(PIPELINE_TOPICS)}) '
                                         'or the estimate topic')
                    topics[topic] = PIPELINE_TOPICS[topic]
        return topics

    def _open_bag(self, topics: Dict[str, str]) -> BagWriter:
        v = self.values
        try:
            writer = BagWriter(v['bag'], overwrite=v['overwrite'], compression=v['compression'],
                               flush_period_s=v['flush_period'])
        except BagError as error:
            raise ValueError(f'bag = {v["bag"]!r} is not allowed: {error}') from None
        offered = QosProfile(depth=v['qos_depth'], reliability=v['qos_reliability'])
        recorded = [t for t in topics if t in v['bag_topics'] or t == v['estimate_topic']
                    or t == v['truth_topic']]
        for topic in recorded:
            name = absolute(self.resolve_topic_name(topic))
            self.channels[topic] = writer.add_topic(name, topics[topic], offered)
        return writer

    def _handler(self, topic: str):
        channel = self.channels.get(topic)
        is_truth = topic == self.values['truth_topic']
        is_estimate = topic == self.values['estimate_topic']

        def handle(batch: List[bytes]) -> None:
            if channel is not None:
                for cdr in batch:
                    self._record(channel, stamp_ns_of_cdr(cdr), cdr)
            if is_truth:
                stamps, quaternions, _ = decode(batch, QuaternionStamped)
                for stamp, q in zip(stamps.tolist(), quaternions):
                    self.matcher.add_truth(stamp, q)
            if is_estimate:
                stamps, values, _ = decode(batch, self.estimate_class)
                for stamp, q in zip(stamps.tolist(), values[:, :4]):
                    self.matcher.add_estimate(stamp, q)
            self._publish_matches()
        return handle

    def _publish_matches(self) -> None:
        """Publish (and record) drift/error of the pairs matched in one drained batch."""
        stamps, errors = self.matcher.flush()
        if not stamps.size:
            return
        channel = self.channels.get('drift/error')
        for stamp, cdr in zip(stamps.tolist(),
                              encode_vector3_stamped(stamps, self.values['frame'], errors)):
            self.error_pub.publish(cdr)
            if channel is not None:
                self._record(channel, stamp, cdr)

    def _record(self, channel: int, stamp_ns: int, cdr: bytes) -> None:
        if self.writer is None:
            return
        try:
            self.writer.write(channel, stamp_ns, cdr, time.time_ns())
        except BagError as error:
            self.get_logger().error(str(error))
            self._close_bag()
            self.exit_code = 1

    def _flush(self) -> None:
        if self.writer is not None:
            try:
                self.writer.flush()
            except BagError as error:
                self.get_logger().error(str(error))
                self._close_bag()
                self.exit_code = 1

    def status_values(self) -> Dict[str, Any]:
        """Return what drift/status reports: the matcher's figures and the recorded counts."""
        values: Dict[str, Any] = dict(self.matcher.status())
        if self.writer is not None:
            values.update({f'recorded {t}': n for t, n in self.writer.counts.items()})
        values.update({f'publishers {t}': s.get_publisher_count()
                       for t, s in self.subscriptions_by_topic.items()})
        return values

    def _report(self) -> None:
        values = self.status_values()
        status = DiagnosticStatus(name='drift_evaluator', hardware_id='qref_ros')
        lost = values['unmatched_truth'] + values['unmatched_estimate']
        status.level = DiagnosticStatus.OK if lost == 0 else DiagnosticStatus.WARN
        status.message = ('%.6g deg/h' % values['drift_rate_deg_h']
                          if 'drift_rate_deg_h' in values else 'waiting for matches')
        status.values = [KeyValue(key=k, value=repr(x)) for k, x in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = conversions.time_from_ns(
            self.matcher.truth_tracker.last_ns or time.time_ns())
        self.status_pub.publish(array)
        channel = self.channels.get('drift/status')
        if channel is not None and self.matcher.truth_tracker.last_ns is not None:
            # Recorded in model time only: a status before the first truth has no model stamp.
            self._record(channel, conversions.ns_from_time(array.header.stamp),
                         serialize_message(array))

    def _close_bag(self) -> None:
        writer, self.writer = self.writer, None
        if writer is not None:
            try:
                writer.close()
            except BagError as error:
                self.get_logger().error(str(error))
                self.exit_code = 1

    @property
    def finished(self) -> bool:
        """Tell whether the node must stop on its own: only when its bag failed."""
        return self.exit_code != 0

    def close(self) -> None:
        """Finalise the bag (called on SIGINT/SIGTERM and at normal exit)."""
        self._close_bag()


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run qref_ros drift_evaluator``."""
    return run_node('drift_evaluator', DriftEvaluator, args, lambda node: node.finished)


if __name__ == '__main__':
    raise SystemExit(main())

"""
drift_evaluator: the drift of any attitude estimate against the exact truth, recorded to a bag.

Judges ``estimate_topic`` (Imu, QuaternionStamped, PoseStamped, PoseWithCovarianceStamped or
Odometry) against ``truth/orientation`` at the same stamp, or the model of
``emulator/description`` at the estimate's own stamp (EvaluatorCore: ``reference``,
``alignment``); under timing faults at the true instant ``imu/time_reference`` pairs with the
stamp; publishes ``drift/error`` (Vector3Stamped, φ in rad) and ``drift/status`` and
``/diagnostics`` (DiagnosticArray: drift, tilt, heading, latency, counts) once a second;
records ``bag_topics`` and its outputs to a rosbag2 MCAP bag (bag.Recorder) at their header
stamps, received at the publish time (``/diagnostics``, a wall-clock report, at the latest truth
stamp, like drift/status). SIGINT/SIGTERM finalise the bag; a full disk: exit 1, the bag
finalised.
"""
from __future__ import annotations

from dataclasses import replace
import time
from typing import Any, Callable, Dict, List, Optional

from qref_ros.bag import QosProfile
from qref_ros.bag.recorder import Recorder
from qref_ros.core.description import outcome_of, RunDescription
from qref_ros.core.reference import ModelTruth
from qref_ros.ros import topics
from qref_ros.ros.nodes.common import decode, LATCHED, message_class, publisher, qos_profile
from qref_ros.ros.nodes.common import run_node, subscribe_batches, Throttled, write_report
from qref_ros.ros.nodes.evaluator_support import check_values, SPECS
from qref_ros.ros.nodes.parameters import configuration_line, declare
from qref_ros.stream import cdr, stamping
from qref_ros.stream.processors import EvaluatorCore
from qref_ros.stream.status import diagnostics_cdr, EvaluatorStatus
from rclpy.node import Node
from std_msgs.msg import String


class DriftEvaluator(Node):
    """Matches, publishes the error, and records."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('drift_evaluator', **kwargs)
        self.values: Dict[str, Any] = declare(self, SPECS)
        v = self.values
        self.exit_code = 0
        refused = check_values(v)
        if refused:
            raise refused
        self.core = EvaluatorCore(v['frame'], v['buffer_limit'], round(v['restart_after'] * 1e9),
                                  reference=v['reference'], alignment=v['alignment'])
        self.estimate_type = topics.ESTIMATE_TYPES[v['estimate_type']]
        layout = cdr.MESSAGES[self.estimate_type]
        self.orientation = layout[layout.quaternions[0]]
        self.description: Optional[RunDescription] = None
        self.throttled = Throttled(self.get_logger())
        recorded = topics.recorded_topics(v['truth_topic'], v['estimate_topic'],
                                          self.estimate_type, v['bag_topics'] if v['bag'] else [])
        qos = qos_profile(v)
        self.error_pub = publisher(self, topics.DRIFT_ERROR, qos)
        self.status_pub = publisher(self, topics.DRIFT_STATUS, topics.STATUS_DEPTH)
        self.diagnostics_pub = publisher(self, topics.DIAGNOSTICS, topics.STATUS_DEPTH)
        self.recorder: Optional[Recorder] = None
        if v['bag']:
            self.recorder = Recorder.create(
                v['bag'], recorded, QosProfile(depth=v['qos_depth'],
                                               reliability=v['qos_reliability']),
                resolve=lambda t: topics.absolute(self.resolve_topic_name(t)),
                overwrite=v['overwrite'], compression=v['compression'],
                flush_period_s=v['flush_period'])
        self.subscriptions_by_topic = {
            t: subscribe_batches(self, message_class(recorded[t]), t, self._handler(t), qos,
                                 True, v['poll_period']) for t in topics.subscribed(recorded)}
        if topics.TIME_REFERENCE not in recorded:  # the sensor's timing faults, if any
            subscribe_batches(self, message_class(topics.PIPELINE_TOPICS[topics.TIME_REFERENCE]),
                              topics.TIME_REFERENCE, self._handler(topics.TIME_REFERENCE), qos,
                              True, v['poll_period'])
        self.create_subscription(String, topics.EMULATOR_DESCRIPTION, self._on_description,
                                 LATCHED)
        self.get_logger().info('configuration: ' + configuration_line(v, [
            'estimate_topic', 'estimate_type', 'reference', 'alignment', 'frame', 'bag']))
        self.create_timer(1.0, self._report)
        if self.recorder is not None:
            self.create_timer(v['flush_period'], self._flush)

    def _handler(self, topic: str) -> Callable[[List[bytes]], None]:
        is_truth = topic == self.values['truth_topic']
        is_estimate = topic == self.values['estimate_topic']
        is_time = topic == topics.TIME_REFERENCE

        def handle(batch: List[bytes], arrivals: List[int]) -> None:
            if self.recorder is not None and topic == topics.DIAGNOSTICS:
                last_truth = self.core.last_truth_ns  # model time only, as drift/status
                if last_truth is not None:
                    self.recorder.write_many(topic, [last_truth] * len(batch), batch,
                                             time.time_ns())
            elif self.recorder is not None:
                self.recorder.write_many(topic, [cdr.header_stamp_ns(m) for m in batch], batch,
                                         time.time_ns())
            if is_truth:
                stamps, quaternions, _ = decode(batch, topics.PIPELINE_TOPICS[topics.TRUTH])
                self.core.add_truth(stamps, quaternions)
            if is_estimate:
                stamps, rows, _ = decode(batch, self.estimate_type)
                self.core.add_estimate(stamps, rows[:, self.orientation], arrivals)
            if is_time:
                self.core.add_time_references(*stamping.decode_time_reference(batch))
            if is_truth or is_estimate or is_time:
                self._publish_errors()
        return handle

    def _publish_errors(self) -> None:
        """Publish and record drift/error of the pairs judged since the last call."""
        matches = self.core.flush()
        errors = self.core.error_messages(matches)
        for data in errors:
            self.error_pub.publish(data)
        if self.recorder is not None:
            self.recorder.write_many(topics.DRIFT_ERROR, matches[0].tolist(), errors,
                                     time.time_ns())
        self._check_recorder()

    def _on_description(self, msg: String) -> None:
        try:
            self.description = RunDescription.from_json(msg.data)
        except ValueError as error:
            self.get_logger().warn(f'{topics.EMULATOR_DESCRIPTION}: {error}; ignored')
            return
        self.core.set_model(ModelTruth(self.description))
        self._publish_errors()  # the estimates that waited for the model are judged now
        if self.recorder is not None:  # the bag says what produced it (record --reproduce)
            v = self.values
            self.recorder.describe(replace(
                self.description, frame=v['frame'], algorithm=v['algorithm'] or None,
                normalize=v['normalize'], extra={**self.description.extra, 'evaluator': {
                    k: v[k] for k in ('estimate_topic', 'estimate_type', 'reference',
                                      'alignment')}}))
        self.get_logger().info(f'model from {topics.EMULATOR_DESCRIPTION}: '
                               f'{self.description.model} {self.description.params}')

    def _check_recorder(self) -> None:
        if self.recorder is not None and self.recorder.error and not self.exit_code:
            self.get_logger().error(self.recorder.error)
            self.exit_code = 1

    def _flush(self) -> None:
        if self.recorder is not None:
            self.recorder.flush()
            self._check_recorder()

    def status(self) -> EvaluatorStatus:
        """Return the drift status: the core's figures, the recorded and publisher counts."""
        return self.core.status(
            recorded=self.recorder.counts if self.recorder is not None else None,
            publishers={t: s.get_publisher_count()
                        for t, s in self.subscriptions_by_topic.items()})

    def _report(self) -> None:
        status = self.status()
        warn = self.throttled.warn
        if status.outside_span:
            warn('clock', f"{status.outside_span} estimates stamped outside the truth's span "
                 f'(the latest {self.core.last_outside_ns * 1e-9:+.3f} s off): the '
                 "estimator's clock does not match the emulator's")
        if status.pending_estimate and self.core.model is None and self.core.reference != 'stamp':
            warn('model', f'{status.pending_estimate} estimates wait: no truth message of their '
                 f'stamps and no model yet (from {topics.EMULATOR_DESCRIPTION})')
        last_truth, now = self.core.last_truth_ns, self.get_clock().now().nanoseconds
        data = status.cdr(last_truth if last_truth is not None else now)
        self.status_pub.publish(data)
        self.diagnostics_pub.publish(diagnostics_cdr(now, [status.diagnostic(self.get_name())]))
        if self.recorder is not None and last_truth is not None:
            # Recorded in model time only: a status before the first truth has no model stamp.
            self.recorder.write(topics.DRIFT_STATUS, last_truth, data, time.time_ns())
            self._check_recorder()

    @property
    def finished(self) -> bool:
        """Tell whether the node must stop on its own: only when its bag failed."""
        return self.exit_code != 0

    def close(self) -> None:
        """Finalise the bag (called on SIGINT/SIGTERM and at normal exit)."""
        if self.recorder is not None:
            counts = self.recorder.counts
            tacts = counts.get(topics.absolute(topics.DELTA_ANGLE),
                               counts.get(topics.absolute(topics.IMU_RAW)))
            if self.description is not None and tacts is not None and not self.recorder.error:
                self.recorder.finish(outcome_of(self.description, tacts))
            self.recorder.close()
            self._check_recorder()
        status = self.status()
        write_report(self.values['report_file'], status.values())
        print(f'drift_evaluator: {status.estimates} estimates, {status.matched} judged, '
              f'{status.lost} unmatched or off the clock', flush=True)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run qref_ros drift_evaluator``."""
    return run_node('drift_evaluator', DriftEvaluator, args, lambda node: node.finished)


if __name__ == '__main__':
    raise SystemExit(main())

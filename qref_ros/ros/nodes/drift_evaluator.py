"""
drift_evaluator: the drift of any attitude estimate against the exact truth, recorded to a bag.

Judges ``estimate_topic`` (Imu, QuaternionStamped, PoseStamped, PoseWithCovarianceStamped or
Odometry) against ``truth/orientation`` at the same stamp, or the model of
``emulator/description`` at the estimate's own stamp (EvaluatorCore: ``reference``,
``alignment``); publishes ``drift/error`` (Vector3Stamped, φ in rad) and ``drift/status``
(DiagnosticArray: drift, tilt, heading, latency, counts) once a second; records ``bag_topics``
and its outputs to a rosbag2 MCAP bag (bag.Recorder) at their header stamps, received at the
publish time. SIGINT/SIGTERM finalise the bag; a full disk: exit 1, the bag finalised.
"""
from __future__ import annotations

from dataclasses import replace
import time
from typing import Any, Callable, Dict, List, Optional

from qref_ros.bag import QosProfile
from qref_ros.bag.recorder import Recorder
from qref_ros.checks import Refusal, refuse
from qref_ros.core.description import RunDescription
from qref_ros.core.reference import ALIGNMENTS, ModelTruth
from qref_ros.ros import topics
from qref_ros.ros.nodes.common import decode, LATCHED, message_class, publisher, qos_profile
from qref_ros.ros.nodes.common import run_node, subscribe_batches, Throttled, write_report
from qref_ros.ros.nodes.parameters import configuration_line, declare, qos_specs, Spec
from qref_ros.stream import cdr
from qref_ros.stream.processors import EvaluatorCore
from qref_ros.stream.processors.evaluator import REFERENCES
from qref_ros.stream.status import EvaluatorStatus
from rclpy.node import Node
from std_msgs.msg import String


SPECS: List[Spec] = [
    Spec('estimate_topic', topics.ATTITUDE, 'attitude estimate to judge'),
    Spec('estimate_type', 'QuaternionStamped', 'type of estimate_topic',
         choices=tuple(topics.ESTIMATE_TYPES)),
    Spec('truth_topic', topics.TRUTH, 'exact attitude (QuaternionStamped)'),
    Spec('frame', 'inertial', 'error frame: inertial (Λ_est ∘ Λ̃_ref) or body (Λ̃_ref ∘ Λ_est)',
         choices=('inertial', 'body')),
    Spec('reference', REFERENCES[0], 'truth of an estimate: auto (the truth message of its stamp '
         'on the tact grid, else the model at its own stamp), stamp, or model',
         choices=REFERENCES),
    Spec('alignment', ALIGNMENTS[0], 'estimate frame: none (ours), initial (the offset at the '
         'first estimate removed), gravity (only the vertical shared)', choices=ALIGNMENTS),
    Spec('bag', '', 'bag directory to record (empty: no recording)'),
    Spec('bag_topics', list(topics.DEFAULT_BAG_TOPICS),
         'topics to record (pipeline topic names)'),
    Spec('overwrite', False, 'replace an existing bag directory'),
    Spec('compression', 'none', 'MCAP chunk compression', choices=('none', 'zstd', 'lz4')),
    Spec('flush_period', 1.0, 'seconds of data a SIGKILL can cost at most (chunk period)',
         low=0.01, high=3600.0),
    Spec('buffer_limit', 10000, 'stamps buffered per stream while waiting for a match',
         low=1, high=10 ** 7),
    Spec('restart_after', 1.0, 'a truth stamp jump of this many seconds is a restart',
         low=0.0, high=1e9, low_open=True),
    *qos_specs(),
    Spec('report_file', '', 'write the closing report (JSON: the last drift status) here'),
]


def check_values(values: Dict[str, Any]) -> Optional[Refusal]:
    """Return the refusal of parameters that are each allowed but not together, or None."""
    if values.get('estimate_topic') in (values.get('truth_topic', topics.TRUTH), topics.IMU_RAW,
                                        topics.DELTA_ANGLE):
        return refuse('estimate_topic', values['estimate_topic'],
                      "it is the truth or the sensor; judge an estimator's output")
    return None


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

        def handle(batch: List[bytes], arrivals: List[int]) -> None:
            if self.recorder is not None:
                self.recorder.write_many(topic, [cdr.header_stamp_ns(m) for m in batch], batch,
                                         time.time_ns())
            if is_truth:
                stamps, quaternions, _ = decode(batch, topics.PIPELINE_TOPICS[topics.TRUTH])
                self.core.add_truth(stamps, quaternions)
            if is_estimate:
                stamps, rows, _ = decode(batch, self.estimate_type)
                self.core.add_estimate(stamps, rows[:, self.orientation], arrivals)
            if not (is_truth or is_estimate):
                return
            matches = self.core.flush()
            errors = self.core.error_messages(matches)
            for data in errors:
                self.error_pub.publish(data)
            if self.recorder is not None:
                self.recorder.write_many(topics.DRIFT_ERROR, matches[0].tolist(), errors,
                                         time.time_ns())
            self._check_recorder()
        return handle

    def _on_description(self, msg: String) -> None:
        try:
            self.description = RunDescription.from_json(msg.data)
        except ValueError as error:
            self.get_logger().warn(f'{topics.EMULATOR_DESCRIPTION}: {error}; ignored')
            return
        self.core.set_model(ModelTruth(self.description))
        if self.recorder is not None:  # the bag says what produced it (record --reproduce)
            self.recorder.describe(replace(self.description, frame=self.values['frame']))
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
        last_truth = self.core.last_truth_ns
        data = status.cdr(last_truth if last_truth is not None else time.time_ns())
        self.status_pub.publish(data)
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

"""
attitude_integrator: a strapdown attitude algorithm on any gyro stream (IntegratorCore).

Input ``delta_angle`` takes θ*_n from ``imu/delta_angle``; input ``imu`` takes
``imu/data_raw`` and forms θ*_n = ω_n·(stamp_n − stamp_{n−1}), as a real IMU consumer must.
Alignment is the truth Λ(t_0) (the latest ``truth/orientation`` before the first increment) or
a given quaternion. Publishes ``attitude/orientation`` (QuaternionStamped) and ``imu/data``
(the input Imu with orientation filled, as imu_filter_madgwick does, its covariance from
``orientation_stddev`` and the input's rate covariance) at every update, and
``attitude/status`` and ``/diagnostics`` (DiagnosticArray: gaps, duplicates, reordering,
restarts) once a second, stamped by the node's clock (use_sim_time honoured).
Stamp steps are judged by Δt of ``emulator/description`` when an emulator publishes one,
else by the smallest step seen.
"""
from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np
from qref_ros.checks import refuse
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.description import RunDescription
from qref_ros.core.timegrid import tact_ns
from qref_ros.ros import topics
from qref_ros.ros.nodes.common import decode, LATCHED, message_class, publisher, qos_profile
from qref_ros.ros.nodes.common import run_node
from qref_ros.ros.nodes.common import subscribe_batches, write_report
from qref_ros.ros.nodes.parameters import algorithm_specs, configuration_line, declare, qos_specs
from qref_ros.ros.nodes.parameters import Spec
from qref_ros.stream import cdr
from qref_ros.stream.processors import IntegratorCore, IntegratorOutput
from qref_ros.stream.processors.emulator import REFERENCE_FRAME
from qref_ros.stream.processors.integrator import ALIGNMENTS, INPUTS, ORIENTATION_STDDEV
from qref_ros.stream.status import diagnostics_cdr
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import String

CLOSE_ACK_TIMEOUT_S = 2.0
"""At close, how long reliable subscribers may take to acknowledge the last estimates."""

SPECS: List[Spec] = [
    *algorithm_specs(),
    Spec('input', INPUTS[0], 'delta_angle (imu/delta_angle) or imu (imu/data_raw rates)',
         choices=INPUTS),
    Spec('alignment', ALIGNMENTS[0], 'truth (Λ(t_0) from truth/orientation) or given',
         choices=ALIGNMENTS),
    Spec('initial_orientation', [0.0, 0.0, 0.0, 1.0],
         'alignment=given: initial quaternion (x, y, z, w)'),
    Spec('frame_id', REFERENCE_FRAME, 'frame of the estimated attitude'),
    Spec('publish_imu', True, 'also publish imu/data (input Imu with orientation filled)'),
    Spec('orientation_stddev', ORIENTATION_STDDEV, "imu/data: σ of the algorithm's own "
         'attitude error, rad (REP-145; the input rate noise adds its random walk)', low=0.0,
         high=3.15),
    *qos_specs(),
    Spec('report_file', '', 'write the closing report (JSON: counts) here'),
]


class AttitudeIntegrator(Node):
    """Feeds each batch of increments (and of truth, for alignment) to IntegratorCore."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('attitude_integrator', **kwargs)
        self.values: Dict[str, Any] = declare(self, SPECS)
        v = self.values
        given = np.asarray(v['initial_orientation'], dtype=float)
        if given.shape != (4,) or not np.all(np.isfinite(given)) or np.linalg.norm(given) == 0:
            raise refuse('initial_orientation', given,
                         'must be 4 finite numbers (x, y, z, w), not all zero')
        self.core = IntegratorCore(
            make_algorithm(v['algorithm'], normalize=v['normalize']), input_kind=v['input'],
            alignment=v['alignment'], given_q0=cdr.from_ros_order(given / np.linalg.norm(given)),
            frame_id=v['frame_id'], publish_imu=v['publish_imu'],
            orientation_stddev=v['orientation_stddev'])
        qos = qos_profile(v)
        self.attitude_pub = publisher(self, topics.ATTITUDE, qos)
        self.imu_pub = publisher(self, topics.IMU_DATA, qos) if v['publish_imu'] else None
        self.status_pub = publisher(self, topics.ATTITUDE_STATUS, topics.STATUS_DEPTH)
        self.diagnostics_pub = publisher(self, topics.DIAGNOSTICS, topics.STATUS_DEPTH)
        self._subscribe(topics.TRUTH, self._on_truth, qos)
        if v['input'] == 'delta_angle':
            self._subscribe(topics.DELTA_ANGLE, self._on_delta, qos)
        else:
            self._subscribe(topics.IMU_RAW, self._on_imu, qos)
        self.create_subscription(String, topics.EMULATOR_DESCRIPTION, self._on_description,
                                 LATCHED)
        self.create_timer(1.0, self._report)
        self.get_logger().info('configuration: ' + configuration_line(v, [
            'algorithm', 'normalize', 'input', 'alignment', 'frame_id', 'qos_reliability']))

    def _subscribe(self, topic: str, handle: Any, qos: Any) -> None:
        subscribe_batches(self, message_class(topics.PIPELINE_TOPICS[topic]), topic, handle,
                          qos, poll_period_s=self.values['poll_period'])

    def _on_description(self, msg: String) -> None:
        try:
            self.core.set_tact(tact_ns(RunDescription.from_json(msg.data).dt))
        except ValueError as error:
            self.get_logger().warn(f'{topics.EMULATOR_DESCRIPTION}: {error}; ignored')

    def _on_truth(self, batch: List[bytes]) -> None:
        stamps, quaternions, _ = decode(batch, topics.PIPELINE_TOPICS[topics.TRUTH])
        self._publish(self.core.take_truth(stamps, quaternions))

    def _on_delta(self, batch: List[bytes]) -> None:
        self._publish(self.core.take_increments(
            *decode(batch, topics.PIPELINE_TOPICS[topics.DELTA_ANGLE])))

    def _on_imu(self, batch: List[bytes]) -> None:
        self._publish(self.core.take_imu(*decode(batch, topics.PIPELINE_TOPICS[topics.IMU_RAW])))

    def _publish(self, out: IntegratorOutput) -> None:
        for event in out.events:
            self.get_logger().warn(event)
        for data in out.attitude:
            self.attitude_pub.publish(data)
        if self.imu_pub is not None:
            for data in out.imu:
                self.imu_pub.publish(data)

    def _report(self) -> None:
        status, stamp = self.core.status(), self.get_clock().now().nanoseconds
        self.status_pub.publish(status.cdr(stamp))
        self.diagnostics_pub.publish(diagnostics_cdr(stamp, [status.diagnostic(self.get_name())]))

    def close(self) -> None:
        """Let reliable subscribers take the last estimates; write the report, print counts."""
        for pub in (self.attitude_pub, self.imu_pub):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=CLOSE_ACK_TIMEOUT_S))
        status = self.core.status()
        write_report(self.values['report_file'], {'updates': status.updates,
                                                  'realignments': status.realignments,
                                                  'stamps': status.stamps})
        print(f'attitude_integrator: {status.updates} updates, {status.realignments} '
              're-alignments', flush=True)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run qref_ros attitude_integrator``."""
    return run_node('attitude_integrator', AttitudeIntegrator, args)


if __name__ == '__main__':
    raise SystemExit(main())

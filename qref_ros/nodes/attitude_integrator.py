"""
attitude_integrator: a strapdown attitude algorithm on any gyro stream.

Input ``delta_angle`` takes θ*_n from ``imu/delta_angle``; input ``imu`` takes
``imu/data_raw`` and forms θ*_n = ω_n·(stamp_n − stamp_{n−1}), as a real IMU consumer must.
Alignment is the truth Λ(t_0) (the latest ``truth/orientation`` before the first increment) or
a given quaternion. Publishes ``attitude/orientation`` (QuaternionStamped) and ``imu/data``
(the input Imu with orientation filled, as imu_filter_madgwick does) at every update, and
``attitude/status`` (DiagnosticArray: gaps, duplicates, reordering, restarts) once a second.
A stamp gap or a restart of the source re-aligns from the truth instead of integrating across.
"""
from __future__ import annotations

from collections import OrderedDict
from itertools import groupby
from typing import Any, Dict, List, NamedTuple, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
from qref_ros.bag.cdr import encode_imu, encode_quaternion_stamped
from qref_ros.core.algorithms import algorithm_names, make_algorithm
from qref_ros.core.sequence import FIRST, GAP, NEXT, RESTART, StampTracker
from qref_ros.nodes.common import decode, qos_profile, run_node, subscribe_batches
from qref_ros.nodes.parameters import declare, qos_specs, Spec
from rclpy.node import Node
from sensor_msgs.msg import Imu

NO_FORCE = np.zeros(3)
ZERO_COVARIANCE = np.zeros(9)
UNREPORTED = np.r_[-1.0, np.zeros(8)]
"""Covariance with element 0 = −1: the field is not reported (REP-145)."""


class ImuSample(NamedTuple):
    """What an input Imu carries besides its stamp and rate."""

    frame_id: str
    force: np.ndarray
    rate_covariance: np.ndarray
    force_covariance: np.ndarray


class Output(NamedTuple):
    """One update: the estimate and what imu/data carries with it."""

    stamp_ns: int
    q: np.ndarray
    sensor_frame: str
    rate: np.ndarray
    force: np.ndarray
    rate_covariance: np.ndarray
    force_covariance: np.ndarray


TRUTH_BUFFER = 4096
"""Truth quaternions kept by stamp for (re-)alignment."""
PENDING_LIMIT = 4096
"""Increments held while waiting for the alignment truth."""

SPECS: List[Spec] = [
    Spec('algorithm', 'third_order', 'attitude algorithm', choices=algorithm_names()),
    Spec('input', 'delta_angle', 'delta_angle (imu/delta_angle) or imu (imu/data_raw rates)',
         choices=('delta_angle', 'imu')),
    Spec('normalize', False, 'renormalise the attitude after each update (the paper does not)'),
    Spec('alignment', 'truth', 'truth (Λ(t_0) from truth/orientation) or given',
         choices=('truth', 'given')),
    Spec('initial_orientation', [0.0, 0.0, 0.0, 1.0],
         'alignment=given: initial quaternion (x, y, z, w)'),
    Spec('frame_id', 'odom', 'frame of the estimated attitude'),
    Spec('publish_imu', True, 'also publish imu/data (input Imu with orientation filled)'),
    *qos_specs(),
]


class AttitudeIntegrator(Node):
    """Runs a registry algorithm per sample (the core's stepper) on the incoming increments."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('attitude_integrator', **kwargs)
        self.values: Dict[str, Any] = declare(self, SPECS)
        v = self.values
        self.algorithm = make_algorithm(v['algorithm'], normalize=v['normalize'])
        given = np.asarray(v['initial_orientation'], dtype=float)
        if given.shape != (4,) or not np.all(np.isfinite(given)) or np.linalg.norm(given) == 0:
            raise ValueError(f'initial_orientation = {list(given)} is not allowed: must be 4 '
                             'finite numbers (x, y, z, w), not all zero')
        self.given_q0 = np.roll(given / np.linalg.norm(given), 1)
        qos = qos_profile(v)
        self.attitude_pub = self.create_publisher(QuaternionStamped, 'attitude/orientation', qos)
        self.imu_pub = self.create_publisher(Imu, 'imu/data', qos) if v['publish_imu'] else None
        self.status_pub = self.create_publisher(DiagnosticArray, 'attitude/status', 10)
        self.truth: 'OrderedDict[int, np.ndarray]' = OrderedDict()
        self.pending: List[tuple] = []
        self.tracker = StampTracker()
        self.stepper = None
        self.aligned_ns: Optional[int] = None
        self.updates = 0
        self.realignments = 0
        self.outputs: List[Output] = []
        subscribe_batches(self, QuaternionStamped, 'truth/orientation', self._on_truth, qos)
        if v['input'] == 'delta_angle':
            subscribe_batches(self, Vector3Stamped, 'imu/delta_angle', self._on_delta, qos)
        else:
            subscribe_batches(self, Imu, 'imu/data_raw', self._on_imu, qos)
        self.create_timer(1.0, self._report)

    def _on_truth(self, batch: List[bytes]) -> None:
        stamps, quaternions, _ = decode(batch, QuaternionStamped)
        self.truth.update(zip(stamps.tolist(), quaternions))
        while len(self.truth) > TRUTH_BUFFER:
            self.truth.popitem(last=False)
        if self.stepper is None and self.pending:
            self._drain()
        self._publish()

    def _on_delta(self, batch: List[bytes]) -> None:
        stamps, increments, frames = decode(batch, Vector3Stamped)
        for stamp, increment, frame in zip(stamps.tolist(), increments, frames):
            self._accept(stamp, increment, frame)
        self._publish()

    def _on_imu(self, batch: List[bytes]) -> None:
        stamps, values, frames = decode(batch, Imu)
        for stamp, row, frame in zip(stamps.tolist(), values, frames):
            self._accept(stamp, row[13:16], ImuSample(frame, row[25:28], row[16:25], row[28:37]))
        self._publish()

    def _accept(self, stamp: int, value: np.ndarray, source: Any) -> None:
        """Take one sample; ``source`` is an ImuSample, or the sensor frame of a delta-angle."""
        kind = self.tracker.classify(stamp)
        if kind in (FIRST, GAP, RESTART):
            if kind != FIRST:
                self.get_logger().warn(f'{kind} at stamp {stamp} ns: re-aligning')
                self.realignments += 1
            self.stepper = None
            self.pending = []
        elif kind != NEXT:
            self.get_logger().warn(f'{kind} stamp {stamp} ns dropped')
            return
        self.pending.append((stamp, value, source))
        if len(self.pending) > PENDING_LIMIT:
            self.pending.pop(0)
        self._drain()

    def _drain(self) -> None:
        if self.stepper is None:
            start = self._align()
            if start is None:
                return
            self.pending = self.pending[start:]
        for stamp, value, source in self.pending:
            self._integrate(stamp, value, source)
        self.pending = []

    def _align(self) -> Optional[int]:
        """
        Start the algorithm at a truth Λ(t_a) with every later pending increment at hand.

        t_a is the tact just before a pending increment (the first one whose predecessor's
        truth has arrived), so after a gap the attitude restarts exactly where the increments
        continue. Return the index of the first pending increment to integrate, or None to
        wait: for more truth, or for the tact, which comes from the increments or, before there
        are two of them, from the truth stream (the emulator's tact 0 and tact 1).
        """
        stamps = [p[0] for p in self.pending]
        if self.values['alignment'] == 'given' and self.aligned_ns is None:
            self.stepper = self.algorithm.stepper(self.given_q0)
            self.aligned_ns = self.last_input_ns = stamps[0] - (self.tracker.tact_ns or 0)
            return 0
        tact = self.tracker.tact_ns or self._truth_tact()
        if tact is None:
            return None
        candidates = [(stamps[0] - tact, 0)] + [(stamps[i - 1], i)
                                                for i in range(1, len(stamps) + 1)]
        found = next(((a, i) for a, i in candidates if a in self.truth), None)
        if found is None:
            return None
        stamp0, index = found
        self.stepper = self.algorithm.stepper(self.truth[stamp0])
        self.aligned_ns = self.last_input_ns = stamp0
        return index

    def _truth_tact(self) -> Optional[int]:
        """Smallest forward step of the truth stamps seen, or None with fewer than two."""
        stamps = sorted(self.truth)
        steps = [b - a for a, b in zip(stamps, stamps[1:]) if b > a]
        return min(steps) if steps else None

    def _integrate(self, stamp: int, value: np.ndarray, source: Any) -> None:
        interval_s = (stamp - self.last_input_ns) * 1e-9
        self.last_input_ns = stamp
        increment = value * interval_s if isinstance(source, ImuSample) else value
        q = self.stepper.push(increment)
        if q is None:
            return
        self.updates += 1
        if isinstance(source, ImuSample):
            self.outputs.append(Output(stamp, q, source.frame_id, value, source.force,
                                       source.rate_covariance, source.force_covariance))
        else:
            self.outputs.append(Output(stamp, q, source, increment / interval_s, NO_FORCE,
                                       ZERO_COVARIANCE, UNREPORTED))

    def _publish(self) -> None:
        """Publish the updates of one drained batch, encoded to CDR together."""
        outputs, self.outputs = self.outputs, []
        if not outputs:
            return
        stamps = np.array([o.stamp_ns for o in outputs], dtype=np.int64)
        quaternions = np.array([o.q for o in outputs])
        for cdr in encode_quaternion_stamped(stamps, self.values['frame_id'], quaternions):
            self.attitude_pub.publish(cdr)
        if self.imu_pub is None:
            return
        start = 0
        for frame, group in groupby(outputs, key=lambda o: o.sensor_frame):
            part = list(group)
            end = start + len(part)
            for cdr in encode_imu(
                    stamps[start:end], frame, quaternions[start:end],
                    np.array([o.rate for o in part]), np.array([o.force for o in part]),
                    angular_velocity_covariance=np.array([o.rate_covariance for o in part]),
                    linear_acceleration_covariance=np.array([o.force_covariance for o in part])):
                self.imu_pub.publish(cdr)
            start = end

    def _report(self) -> None:
        status = DiagnosticStatus(name='attitude_integrator', hardware_id='qref_ros')
        counts = self.tracker.counts
        problems = counts['gap'] + counts['duplicate'] + counts['reordered'] + counts['restart']
        status.level = DiagnosticStatus.OK if problems == 0 else DiagnosticStatus.WARN
        status.message = 'ok' if problems == 0 else 'stamp problems seen'
        pairs = {'algorithm': self.values['algorithm'], 'updates': self.updates,
                 'realignments': self.realignments, 'missing_tacts': self.tracker.missing,
                 **{f'{k}_stamps': n for k, n in counts.items()}}
        status.values = [KeyValue(key=k, value=str(val)) for k, val in pairs.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.status_pub.publish(array)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of ``ros2 run qref_ros attitude_integrator``."""
    return run_node('attitude_integrator', AttitudeIntegrator, args)


if __name__ == '__main__':
    raise SystemExit(main())

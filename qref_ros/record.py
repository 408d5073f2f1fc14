"""
``qref record``: the bag the live pipeline records, written directly, without DDS.

gyro_emulator → attitude_integrator → drift_evaluator record, per tact n (stamp start + n·Δt,
integer ns, used as log and publish time): ``/truth/orientation`` (also tact 0, alone),
``/imu/data_raw``, ``/imu/delta_angle`` and, at each completed update, ``/attitude/orientation``,
``/imu/data`` and ``/drift/error``; ``/drift/status`` once per second of model time (and after
the last tact) at the latest truth stamp. The numbers are the core's: GyroStream, the
algorithm's batch path from Λ(t_0), error_vector; messages are encoded by qref_ros.bag.cdr.
Known difference: the live evaluator logs at receive order and wall-clock status ticks; here
the order is fixed (per tact as above) and the status ticks follow model time.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import time
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from qref_ros.bag import BagError, BagWriter, iter_messages, QosProfile, read_bag_info
from qref_ros.bag import cdr
from qref_ros.core.algorithms import CoefficientAlgorithm
from qref_ros.core.drift import check_frame, DriftAccumulator, DriftSummary, error_vector
from qref_ros.core.drift import RAD_S_TO_DEG_H, summarize
from qref_ros.core.models import ReferenceModel
from qref_ros.core.stream import GyroStream, NS_PER_S
from qref_ros.topics import absolute, DEFAULT_BAG_TOPICS, PIPELINE_TOPICS

SENSOR_FRAME = 'imu_link'
"""gyro_emulator frame_id."""
REFERENCE_FRAME = 'odom'
"""gyro_emulator reference_frame_id and attitude_integrator frame_id."""
QOS = QosProfile(depth=1000, reliability='reliable')
"""What the nodes offer by default (qos_depth 1000, reliable)."""
BUFFER_LIMIT = 10000
"""drift_evaluator buffer_limit: unmatched truths kept before they count as unmatched."""
LEVEL_OK, LEVEL_WARN = 0, 1
"""diagnostic_msgs/DiagnosticStatus OK and WARN."""
CHUNK_TACTS = 4096
"""Tacts encoded per batch."""
RECORD_ORDER = ('truth/orientation', 'attitude/orientation', 'imu/data_raw', 'imu/delta_angle',
                'imu/data', 'drift/error', 'drift/status')
"""Channel order of drift_evaluator's bag (truth, estimate, then the other bag topics)."""

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class RecordResult:
    """What ``record_bag`` wrote and how fast."""

    path: Path
    counts: Dict[str, int]
    messages: int
    elapsed_s: float
    messages_per_s: float
    status: Dict[str, object]
    """The last drift/status values."""


class _Drift:
    """drift_evaluator's running fit (StampMatcher): the same sums, vectorised over batches."""

    def __init__(self) -> None:
        self.sums = np.zeros(10)
        self.segment_start_ns: Optional[int] = None

    def add(self, stamp_ns: NDArray[np.int64], errors: NDArray[np.float64]) -> NDArray:
        """Add matched samples; return the sums after each one, (n, 10), left-to-right."""
        if self.segment_start_ns is None:
            self.segment_start_ns = int(stamp_ns[0])
        t = (stamp_ns - self.segment_start_ns).astype(np.float64) * 1e-9
        terms = np.column_stack([np.ones_like(t), t, t * t, errors, t[:, None] * errors])
        cum = np.cumsum(np.vstack([self.sums[:9], terms]), axis=0)[1:]
        peak = np.maximum.accumulate(np.concatenate(
            [[self.sums[9]], np.einsum('ij,ij->i', errors, errors)]))[1:]
        result = np.column_stack([cum, peak])
        self.sums = result[-1].copy()
        return result

    @staticmethod
    def status(sums: NDArray, tacts: int) -> Dict[str, object]:
        """Return the matcher status values after ``tacts`` truths and these sums."""
        matched = int(sums[0])
        waiting = tacts - matched
        values: Dict[str, object] = {
            'matched': matched, 'unmatched_truth': max(0, waiting - BUFFER_LIMIT),
            'unmatched_estimate': 0, 'pending_truth': min(waiting, BUFFER_LIMIT),
            'pending_estimate': 0, 'restarts': 0, 'missing_truth_tacts': 0,
            'missing_estimate_tacts': 0, 'segment_samples': matched}
        if matched >= 2:
            acc = DriftAccumulator()
            acc.sums = np.array(sums, dtype=float)
            slope, _ = acc.fit()
            values.update({f'drift_rate_{a}_rad_s': float(s) for a, s in zip('xyz', slope)})
            values['drift_rate_deg_h'] = float(np.linalg.norm(slope)) * RAD_S_TO_DEG_H
            values['max_error_rad'] = float(np.sqrt(sums[9]))
        return values


def status_cdr(values: Dict[str, object], stamp_ns: int) -> bytes:
    """drift/status as drift_evaluator builds it (level, message, repr'd key/values)."""
    lost = int(values['unmatched_truth']) + int(values['unmatched_estimate'])  # type: ignore
    message = ('%.6g deg/h' % values['drift_rate_deg_h'] if 'drift_rate_deg_h' in values
               else 'waiting for matches')
    pairs = [(k, repr(x)) for k, x in values.items()]
    return cdr.encode_diagnostic_array(stamp_ns, '', [(LEVEL_OK if lost == 0 else LEVEL_WARN,
                                                       'drift_evaluator', message, 'qref_ros',
                                                       pairs)])


def _status_due(index: NDArray[np.int64], dt_ns: int, last: int) -> NDArray[np.bool_]:
    """Tacts after which a status goes out: each whole model second crossed, and the last."""
    second = index * dt_ns // NS_PER_S
    due = second > (index - 1) * dt_ns // NS_PER_S
    return due | (index == last)


def record_bag(path: str | Path, model: ReferenceModel, algorithm: CoefficientAlgorithm,
               dt: float, duration: float, *, frame: str = 'inertial', start_ns: int,
               overwrite: bool = False, compression: str = 'none',
               chunk_tacts: int = CHUNK_TACTS,
               progress: Optional[Progress] = None) -> RecordResult:
    """
    Write the pipeline's bag for ``model`` and ``algorithm`` over ``duration`` s at ``dt``.

    Raises ValueError (BagError included) naming what is wrong; an existing directory is
    refused unless ``overwrite``.
    """
    stream = GyroStream(model, dt, start_ns, duration)
    steps = int(stream.steps or 0)
    window = algorithm.samples_per_update
    if steps // window < 1:
        raise ValueError(f'duration = {duration!r} is not allowed: gives no update of '
                         f'{algorithm.name!r} at dt = {dt!r}')
    check_frame(frame)
    cdr.split_stamps([stream.stamp_ns(0), stream.stamp_ns(steps)])
    begin = time.perf_counter()
    with BagWriter(path, overwrite=overwrite, compression=compression,
                   flush_period_s=3600.0) as writer:
        ch = {t: writer.add_topic(absolute(t), PIPELINE_TOPICS[t], QOS) for t in RECORD_ORDER
              if t in DEFAULT_BAG_TOPICS}
        q0 = stream.initial_truth()
        writer.write(ch['truth/orientation'], stream.stamp_ns(0),
                     cdr.encode_quaternion_stamped([stream.stamp_ns(0)], REFERENCE_FRAME,
                                                   q0[None])[0])
        state = algorithm.start(q0)
        drift = _Drift()
        status: Dict[str, object] = _Drift.status(drift.sums, 1)
        for first in range(1, steps + 1, chunk_tacts):
            batch = stream.batch(first, min(chunk_tacts, steps + 1 - first))
            estimate = algorithm.advance(state, batch.increment)
            at = np.flatnonzero(batch.index % window == 0)
            errors = error_vector(estimate, batch.truth[at], frame)
            before = drift.sums.copy()
            sums = drift.add(batch.stamp_ns[at], errors) if at.size else before[None]
            stamps = batch.stamp_ns
            est_stamps = stamps[at]
            rate = batch.increment[at] / (stream.dt_ns * 1e-9)
            la_cov = np.zeros(9)
            la_cov[0] = -1.0
            columns = cdr.encode_tacts(stamps, batch.rate, batch.specific_force,
                                       batch.increment, batch.truth, SENSOR_FRAME,
                                       REFERENCE_FRAME)
            updates = (
                cdr.encode_quaternion_stamped(est_stamps, REFERENCE_FRAME, estimate),
                cdr.encode_imu(est_stamps, SENSOR_FRAME, estimate, rate, np.zeros_like(rate),
                               linear_acceleration_covariance=la_cov),
                cdr.encode_vector3_stamped(est_stamps, frame, errors))
            due = _status_due(batch.index, stream.dt_ns, steps)
            status = _write_tacts(writer, ch, stamps.tolist(), columns, updates,
                                  (batch.index % window == 0).tolist(), due.tolist(),
                                  batch.index.tolist(), before, sums) or status
            if progress is not None:
                progress(int(batch.index[-1]), steps)
        counts = writer.counts
    elapsed = time.perf_counter() - begin
    total = sum(counts.values())
    return RecordResult(Path(path), counts, total, elapsed, total / elapsed, status)


def _write_tacts(writer: BagWriter, ch: Dict[str, int], stamps: List[int],
                 columns: Tuple[List[bytes], ...], updates: Tuple[List[bytes], ...],
                 has_update: List[bool], due: List[bool], index: List[int],
                 before: NDArray, sums: NDArray) -> Optional[Dict[str, object]]:
    """
    Write one batch in pipeline order; return the last status written, if any.

    ``sums`` holds the drift sums after each update of the batch, ``before`` those before it.
    """
    write = writer.write
    raw, delta, truth = columns
    attitude, imu, error = updates
    c_raw, c_delta, c_truth = ch['imu/data_raw'], ch['imu/delta_angle'], ch['truth/orientation']
    c_att, c_imu, c_err = ch['attitude/orientation'], ch['imu/data'], ch['drift/error']
    j = 0
    status = None
    for i, s in enumerate(stamps):
        write(c_raw, s, raw[i], s)
        write(c_delta, s, delta[i], s)
        write(c_truth, s, truth[i], s)
        if has_update[i]:
            write(c_att, s, attitude[j], s)
            write(c_imu, s, imu[j], s)
            write(c_err, s, error[j], s)
            j += 1
        if due[i]:
            status = _Drift.status(sums[j - 1] if j else before, index[i] + 1)
            status.update({f'recorded {t}': n for t, n in writer.counts.items()})
            write(ch['drift/status'], s, status_cdr(status, s), s)
    return status


@dataclass(frozen=True)
class BagDrift:
    """The drift summary of a bag's /drift/error series."""

    summary: DriftSummary
    frame_id: str


@dataclass(frozen=True)
class BagErrorSeries:
    """The recorded /drift/error series: time since the bag's first stamp, φ, frame."""

    t: NDArray[np.float64]
    errors: NDArray[np.float64]
    frame_id: str
    increments: int
    """Number of /imu/delta_angle messages recorded (0 when that topic is not in the bag)."""
    end_s: float


def bag_error_series(path: str | Path) -> Optional[BagErrorSeries]:
    """
    Read /drift/error (and count /imu/delta_angle); None when fewer than 2 errors.

    Time runs from the first /truth/orientation stamp (tact 0), or from the bag's first log
    time when the truth is not recorded.
    """
    info = read_bag_info(path)
    wanted = {'/drift/error', '/imu/delta_angle', '/truth/orientation'}
    messages: List[bytes] = []
    increments = 0
    truth_start: Optional[int] = None
    for topic, _, log_ns, data in iter_messages(path, wanted):
        if topic == '/drift/error':
            messages.append(data)
        elif topic == '/imu/delta_angle':
            increments += 1
        else:
            truth_start = log_ns if truth_start is None else min(truth_start, log_ns)
    start_ns = info.start_ns if truth_start is None else truth_start
    if len(messages) < 2:
        return None
    stamps, errors = cdr.decode_vector3_stamped(messages)
    t = (stamps - start_ns).astype(np.float64) * 1e-9
    first = messages[0]
    length = int.from_bytes(first[12:16], 'little')
    return BagErrorSeries(t, errors, first[16:16 + length - 1].decode(errors='replace'),
                          increments, float((stamps[-1] - start_ns) * 1e-9))


def bag_drift(path: str | Path) -> Optional[BagDrift]:
    """
    Exact drift summary (core.drift.summarize) of the whole recorded /drift/error series.

    Time is the stamp minus the bag's first stamp (tact 0); ``steps`` counts
    /imu/delta_angle when recorded. None when fewer than 2 errors were recorded.
    """
    series = bag_error_series(path)
    if series is None:
        return None
    summary = summarize(series.t, series.errors,
                        steps=series.increments or series.t.size, duration=series.end_s)
    return BagDrift(summary, series.frame_id)


__all__ = ['BagDrift', 'BagError', 'BagErrorSeries', 'bag_drift', 'bag_error_series',
           'RecordResult', 'record_bag', 'status_cdr']

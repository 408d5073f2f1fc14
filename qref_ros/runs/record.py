"""
``qref record``: the pipeline in one process, without DDS, writing the evaluator's bag.

A loop feeds the three processors of the live nodes (EmulatorCore → IntegratorCore →
EvaluatorCore) and the evaluator's Recorder, so every number in this bag is computed where
the live pipeline computes it. Per tact n (stamp start + n·Δt, integer ns, used as log and
publish time) the bag gets ``/imu/data_raw``, ``/imu/delta_angle``,
``/imu/delta_velocity``, ``/truth/orientation`` (also tact 0, alone) and, at each completed
update, ``/attitude/orientation``, ``/imu/data`` and ``/drift/error``; ``/drift/status``
once per second of model time (and after the last tact) at the latest truth stamp (and
``/imu/mag`` per tact when asked for). With an IMU error
model the sensor topics carry the corrupted values, which the integrator takes, and the truth
stays exact. With timing faults (imu.timing) the bag holds what the sensor sent: each sample
logged at its sensor stamp and published at its release, ``/imu/time_reference`` beside it, the
truth per tact as always; the integrator takes the samples as sent, and the evaluator judges
its estimates at the true instants of their stamps. Differences from a live bag: the order is
fixed (per tact as above, not receive order), the status ticks follow model time, not the
wall clock, and there is no ``/diagnostics`` (no node runs). The bag carries its run
description (Recorder.describe), which ``reproduce_bag`` reads to write it again.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import time
from typing import Callable, Dict, List, Optional, TYPE_CHECKING

import numpy as np
from qref_ros.bag import QosProfile
from qref_ros.bag.errors import BagWriteFailed
from qref_ros.bag.recorder import Recorder
from qref_ros.checks import refuse
from qref_ros.core.algorithms import CoefficientAlgorithm
from qref_ros.core.description import RunOutcome
from qref_ros.core.kinematics import LeverArm, NO_LEVER_ARM
from qref_ros.core.models import ReferenceModel
from qref_ros.core.timegrid import NS_PER_S
from qref_ros.ros import topics as t
from qref_ros.stream import cdr, stamping
from qref_ros.stream.processors import EmulatorBatch, EmulatorCore, EvaluatorCore, IntegratorCore
from qref_ros.stream.processors.emulator import REFERENCE_FRAME

if TYPE_CHECKING:
    from qref_ros.imu.sensor_errors import ImuErrorConfig
    from qref_ros.imu.timing import TimingConfig
    from qref_ros.stream.processors.timing import Event

CHUNK_TACTS = 4096
"""Most tacts fed through the processors per step."""
QOS = QosProfile(depth=t.QOS_DEPTH, reliability=t.QOS_RELIABILITY)
"""What the nodes offer by default."""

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
    tacts: int = 0
    """Increments written (all ``steps`` unless stopped)."""
    steps: int = 0
    """Increments of the whole run."""
    dt_ns: int = 0
    """Δt, ns."""

    @property
    def stopped(self) -> bool:
        """Whether the run was stopped before its last tact (``record_bag``'s ``stop``)."""
        return self.tacts < self.steps


def _pieces(first: int, last: int, dt_ns: int, chunk: int) -> List[int]:
    """
    Return the ends of the pieces of tacts first … last.

    A piece ends at each whole model second crossed, at the chunk size, and at the last tact
    (a status goes out after each second and after the last).
    """
    ends = []
    start = first
    while start <= last:
        second_end = (((start - 1) * dt_ns) // NS_PER_S + 1) * NS_PER_S
        crossing = -(-second_end // dt_ns)  # first tact at or past the next whole second
        end = min(last, start + chunk - 1, crossing)
        ends.append(end)
        start = end + 1
    return ends


def _due(index: int, dt_ns: int, last: int) -> bool:
    """Tell whether a status goes out after tact ``index`` (a second crossed, or the last)."""
    return index == last or index * dt_ns // NS_PER_S > (index - 1) * dt_ns // NS_PER_S


def record_bag(path: str | Path, model: ReferenceModel, algorithm: CoefficientAlgorithm,
               dt: float, duration: float, *, frame: str = 'inertial', start_ns: int,
               overwrite: bool = False, compression: str = 'none',
               chunk_tacts: int = CHUNK_TACTS,
               progress: Optional[Progress] = None,
               imu_errors: Optional[ImuErrorConfig] = None, magnetometer: bool = False,
               lever_arm: LeverArm = NO_LEVER_ARM, command_line: str = '',
               timing: Optional[TimingConfig] = None,
               stop: Optional[Callable[[], bool]] = None) -> RecordResult:
    """
    Write the pipeline's bag for ``model`` and ``algorithm`` over ``duration`` s at ``dt``.

    ``imu_errors`` corrupts the sensor topics (None: an ideal sensor); ``timing`` times and
    stamps them (None: on time, exact); ``magnetometer`` also records ``/imu/mag``;
    ``lever_arm`` places the IMU off the rotation centre (body axes, m);
    ``command_line`` goes into the run description. Raises ValueError
    (BagError included) naming what is wrong; an existing bag is refused unless ``overwrite``.
    A write that fails during the run (a full disk) raises BagWriteFailed, a BagError, once
    the bag is closed with what is complete.
    ``stop`` is asked after each piece of tacts (at most ``chunk_tacts``, or one model
    second): when it returns true, the bag is finalised with the tacts written so far (each
    with its status, updates and error) and the result says how many (``tacts``,
    ``stopped``). A signal handler that only notes the signal and a ``stop`` that reads the
    note end a run without cutting the bag.
    """
    emulator = EmulatorCore(model, dt, duration, start_ns=start_ns, imu_errors=imu_errors,
                            lever_arm=lever_arm, timing=timing)
    steps = int(emulator.steps or 0)
    if steps // algorithm.samples_per_update < 1:
        raise refuse('duration', duration, f'gives no update of {algorithm.name!r} at dt = {dt!r}')
    integrator = IntegratorCore(algorithm, frame_id=REFERENCE_FRAME)
    evaluator = EvaluatorCore(frame)
    if emulator.faults is not None:  # estimates carry sensor stamps: judged by the model
        from qref_ros.core.reference import ModelTruth

        evaluator.set_model(ModelTruth(emulator.description()))
    recorded = t.recorded_topics(t.TRUTH, t.ATTITUDE, t.PIPELINE_TOPICS[t.ATTITUDE],
                                 t.RECORD_TOPICS + ((t.MAGNETIC_FIELD,) if magnetometer
                                                    else ())
                                 + ((t.TIME_REFERENCE,) if emulator.faults else ()))
    begin = time.perf_counter()
    recorder = Recorder(path, recorded, QOS, resolve=t.absolute, overwrite=overwrite,
                        compression=compression, flush_period_s=3600.0)
    status = evaluator.status()
    written = 0
    try:
        recorder.describe(emulator.description(
            algorithm=algorithm.name, normalize=algorithm.normalize, frame=frame,
            command_line=command_line))
        stamp0 = emulator.stamp_ns(0)
        q0 = emulator.stream.initial_truth()[None]
        recorder.write(t.TRUTH, stamp0, emulator.initial_truth())
        integrator.take_truth([stamp0], q0)
        evaluator.add_truth([stamp0], q0)
        first = 1
        for last in _pieces(1, steps, emulator.dt_ns, chunk_tacts):
            if emulator.faults is not None:
                stamps = _record_events(recorder, emulator, integrator, evaluator,
                                        *emulator.events(first, last - first + 1))
            else:
                batch = emulator.batch(first, last - first + 1)
                stamps = batch.tacts.stamp_ns
                integrator.take_truth(stamps, batch.tacts.truth)
                out = integrator.take_increments(stamps, batch.increment,
                                                 [emulator.sensor_frame] * stamps.size)
                evaluator.add_truth(stamps, batch.tacts.truth)
                evaluator.add_estimate(out.stamps, out.quaternions)
                errors = evaluator.error_messages(evaluator.flush())
                _write_tacts(recorder, stamps.tolist(), batch.imu, batch.delta, batch.velocity,
                             batch.truth, np.searchsorted(stamps, out.stamps).tolist(),
                             out.attitude, out.imu, errors, batch.mag if magnetometer else None)
            stopping = stop is not None and last < steps and stop()
            if stopping or _due(last, emulator.dt_ns, steps):
                status = evaluator.status(recorded=recorder.counts)
                recorder.write(t.DRIFT_STATUS, int(stamps[-1]),
                               status.cdr(int(stamps[-1])))
            if recorder.error:
                raise BagWriteFailed(recorder.error)
            written = last
            if progress is not None:
                progress(last, steps)
            first = last + 1
            if stopping:
                break
        recorder.finish(RunOutcome('completed' if written == steps else 'interrupted', written))
    finally:
        recorder.close()
    if recorder.error:
        raise BagWriteFailed(recorder.error)
    elapsed = time.perf_counter() - begin
    counts = recorder.counts
    total = sum(counts.values())
    return RecordResult(Path(path), counts, total, elapsed, total / elapsed, status.values(),
                        written, steps, emulator.dt_ns)


def _write_tacts(recorder: Recorder, stamps: List[int], raw: List[bytes], delta: List[bytes],
                 velocity: List[bytes], truth: List[bytes], update_rows: List[int],
                 attitude: List[bytes], imu: List[bytes], error: List[bytes],
                 mag: Optional[List[bytes]] = None) -> None:
    """Write one piece in pipeline order: each tact's sensor and truth, then its update."""
    ch = recorder.channels
    c_raw, c_delta, c_truth = ch[t.IMU_RAW], ch[t.DELTA_ANGLE], ch[t.TRUTH]
    c_velocity = ch[t.DELTA_VELOCITY]
    c_att, c_imu, c_err = ch[t.ATTITUDE], ch[t.IMU_DATA], ch[t.DRIFT_ERROR]
    c_mag = ch.get(t.MAGNETIC_FIELD, -1)
    updates = iter(zip(update_rows, attitude, imu, error))
    row, att, imu_data, err = next(updates, (-1, b'', b'', b''))
    with recorder.guard() as write:
        for i, s in enumerate(stamps):
            write(c_raw, s, raw[i], s)
            write(c_delta, s, delta[i], s)
            write(c_velocity, s, velocity[i], s)
            if mag is not None:
                write(c_mag, s, mag[i], s)
            write(c_truth, s, truth[i], s)
            if i == row:
                write(c_att, s, att, s)
                write(c_imu, s, imu_data, s)
                write(c_err, s, err, s)
                row, att, imu_data, err = next(updates, (-1, b'', b'', b''))


def _record_events(recorder: Recorder, emulator: EmulatorCore, integrator: IntegratorCore,
                   evaluator: EvaluatorCore, events: List[Event], batch: EmulatorBatch
                   ) -> np.ndarray:
    """
    Under timing faults: write and process one piece's events; return its tacts' stamps.

    Every message is logged at its header stamp and published at its event's due time; the
    truth goes to the integrator and the evaluator by tact, the samples as they were sent.
    """
    stamps = batch.tacts.stamp_ns
    integrator.take_truth(stamps, batch.tacts.truth)
    evaluator.add_truth(stamps, batch.tacts.truth)
    names = (t.IMU_RAW, t.DELTA_ANGLE, t.TRUTH, t.MAGNETIC_FIELD, t.DELTA_VELOCITY,
             t.TIME_REFERENCE)  # EmulatorBatch.messages, then the time reference
    deltas: List[bytes] = []
    references: List[bytes] = []
    start = emulator.stream.start_ns
    with recorder.guard() as write:
        for due, _, rows in events:
            for row in rows:
                for name, data in zip(names, row):
                    if data is not None and recorder.records(name):
                        write(recorder.channels[name], cdr.header_stamp_ns(data), data,
                              start + due)
                if row[1] is not None:
                    deltas.append(row[1])
                    references.append(row[-1])
    if deltas:
        sample_stamps, increments = cdr.decode_vector3_stamped(deltas)
        out = integrator.take_increments(sample_stamps, increments,
                                         [emulator.sensor_frame] * len(deltas))
        evaluator.add_time_references(*stamping.decode_time_reference(references))
        evaluator.add_estimate(out.stamps, out.quaternions)
        matches = evaluator.flush()
        errors = evaluator.error_messages(matches)
        with recorder.guard() as write:
            for stamp, attitude, imu in zip(out.stamps.tolist(), out.attitude, out.imu):
                write(recorder.channels[t.ATTITUDE], stamp, attitude, stamp)
                write(recorder.channels[t.IMU_DATA], stamp, imu, stamp)
            for stamp, error in zip(matches[0].tolist(), errors):
                write(recorder.channels[t.DRIFT_ERROR], stamp, error, stamp)
    return stamps


def reproduce_settings(source: str | Path) -> Dict[str, object]:
    """
    Return the ``record_bag`` arguments that regenerate bag ``source`` from its description.

    Model and parameters, Δt, start stamp, the span the bag holds (the tacts its outcome says
    were written; without one, the /imu/delta_angle messages it holds, or the span up to its
    last stamp), the error model and the timing faults with their seed, the lever arm, the
    algorithm and frame (the default algorithm when the description names none), and whether
    ``/imu/mag`` was recorded. So a bag cut short is reproduced as it is, not as it was
    planned. Raises a Refusal naming what is missing.
    """
    from qref_ros.bag import read_bag_info
    from qref_ros.bag.description import bag_description, bag_outcome
    from qref_ros.core.algorithms import DEFAULT_ALGORITHM, make_algorithm
    from qref_ros.imu.sensor_errors import ImuErrorConfig
    from qref_ros.imu.timing import TimingConfig

    description = bag_description(source)
    if description is None:
        raise refuse('reproduce', str(source),
                     'the bag has no run description (custom_data qref_ros); only bags written '
                     'by this version describe themselves')
    defaults = EmulatorCore.__init__.__kwdefaults__ or {}
    for key in ('gravity', 'sensor_frame', 'reference_frame'):
        if getattr(description, key) != defaults[key]:
            raise refuse('reproduce', str(source),
                         f'its {key} is {getattr(description, key)!r}; qref record writes '
                         f'{defaults[key]!r} only')
    info = read_bag_info(source)
    outcome = bag_outcome(source)
    increments = info.topics.get(t.absolute(t.DELTA_ANGLE))
    if outcome is not None:
        tacts = outcome.tacts
    elif increments is not None:
        tacts = increments.message_count
    else:
        tacts = (info.end_ns - description.start_ns) // round(description.dt * NS_PER_S)
    if tacts < 1:
        raise refuse('reproduce', str(source), 'the bag holds no tact to reproduce')
    duration = tacts * description.dt
    errors = description.imu_errors
    return {
        'model': description.reference_model(), 'dt': description.dt, 'duration': duration,
        'start_ns': description.start_ns,
        'algorithm': make_algorithm(description.algorithm or DEFAULT_ALGORITHM,
                                    normalize=description.normalize),
        'frame': description.frame,
        'imu_errors': None if errors is None else ImuErrorConfig.from_mapping(errors),
        'lever_arm': tuple(description.lever_arm),
        'timing': None if description.timing is None else TimingConfig.from_mapping(
            description.timing),
        'magnetometer': t.absolute(t.MAGNETIC_FIELD) in info.topics}

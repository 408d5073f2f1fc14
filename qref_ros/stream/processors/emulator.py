"""
EmulatorCore: a reference model sampled as a delta-angle, delta-velocity IMU, as messages.

With an error model (imu.sensor_errors, docs/imu-errors.md) the sensor topics carry the
corrupted values and the truth stays exact; without one the sensor is ideal (and
imu.sensor_errors, hence numba, is not even imported).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, List, Optional, Tuple, TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from qref_ros import __version__
from qref_ros.checks import refuse
from qref_ros.core.description import RunDescription
from qref_ros.core.ideal_imu import DEFAULT_MAGNETIC_FIELD, magnetic_field, STANDARD_GRAVITY
from qref_ros.core.kinematics import LeverArm, NO_LEVER_ARM
from qref_ros.core.models import ReferenceModel
from qref_ros.core.tacts import GyroStream, StreamBatch
from qref_ros.core.timegrid import check_stamps, MAX_STAMP_NS, NS_PER_S
from qref_ros.stream import cdr

if TYPE_CHECKING:
    from qref_ros.imu.sensor_errors import ImuErrorConfig
    from qref_ros.imu.timing import TimingConfig
    from qref_ros.stream.processors.timing import Event

SENSOR_FRAME = 'imu_link'
"""REP-145 default sensor frame."""
REFERENCE_FRAME = 'odom'
"""Frame of the truth (REP-105: continuous, drifting)."""


@dataclass(frozen=True)
class EmulatorBatch:
    """
    Tacts of one batch: the exact arrays, the published values and their messages.

    ``tacts`` is exact (truth, increments, Δv, force); ``increment``, ``rate``,
    ``specific_force``, ``magnetic_field`` and ``delta_velocity`` are what the sensor topics
    carry: the exact values for an ideal sensor, the corrupted ones with an error model.
    """

    tacts: StreamBatch
    imu: List[bytes]
    """imu/data_raw, sensor_msgs/Imu."""
    delta: List[bytes]
    """imu/delta_angle, geometry_msgs/Vector3Stamped."""
    truth: List[bytes]
    """truth/orientation, geometry_msgs/QuaternionStamped."""
    mag: List[bytes]
    """imu/mag, sensor_msgs/MagneticField (tesla)."""
    increment: NDArray[np.float64]
    """Published Δθ̃_n, rad, (k, 3)."""
    rate: NDArray[np.float64]
    """Published Δθ̃_n/Δt, rad/s, (k, 3)."""
    specific_force: NDArray[np.float64]
    """Published f̃_n, m/s², (k, 3)."""
    magnetic_field: NDArray[np.float64]
    """Published B̃_n, T, body axes, (k, 3)."""
    velocity: List[bytes]
    """imu/delta_velocity, geometry_msgs/Vector3Stamped (m/s)."""
    delta_velocity: NDArray[np.float64]
    """Published Δṽ_n = f̃_n·Δt, m/s, body axes, (k, 3)."""

    def messages(self) -> List[Tuple[bytes, bytes, bytes, bytes, bytes]]:
        """Per tact: (imu/data_raw, delta_angle, truth/orientation, mag, delta_velocity)."""
        return list(zip(self.imu, self.delta, self.truth, self.mag, self.velocity))

    TRUTH_POSITION = 2
    """Where truth/orientation is in a tact's ``messages()``; the others are the sensor's."""


class EmulatorCore:
    """
    The gyro emulator's numbers and messages (docs/conventions.md, time and stamps).

    Tact 0 is the truth Λ(t_0) alone; tact n ≥ 1 carries θ*_n, θ*_n/Δt, Δv_n, Δv_n/Δt (the
    mean specific force at ``lever_arm``) and Λ(t_n), stamped start + n·Δt. The start stamp
    may be fixed later (``start``), e.g. when tact 0 is actually published in real time.
    """

    def __init__(self, model: ReferenceModel, dt: float, duration: float = 0.0, *,
                 start_ns: Optional[int] = None, gravity: float = STANDARD_GRAVITY,
                 sensor_frame: str = SENSOR_FRAME,
                 reference_frame: str = REFERENCE_FRAME,
                 imu_errors: Optional[ImuErrorConfig] = None,
                 lever_arm: LeverArm = NO_LEVER_ARM,
                 timing: Optional[TimingConfig] = None) -> None:
        self.stream = GyroStream(model, dt, 0, duration, gravity, lever_arm)
        self.duration = float(duration)
        self.sensor_frame = sensor_frame
        self.reference_frame = reference_frame
        self.started = False
        self.imu_errors = imu_errors
        """The error model's configuration; None: an ideal sensor."""
        self._errors: Any = None
        self._error_state: Any = None
        self._next = 1
        """Next tact the error streams are at (batches must follow one another)."""
        zeros = cdr.UNKNOWN
        self.rate_covariance, self.force_covariance, self.mag_covariance = zeros, zeros, zeros
        self.field = np.array(DEFAULT_MAGNETIC_FIELD)
        if imu_errors is not None:
            from qref_ros.imu.sensor_errors import SensorErrorModel

            self._errors = SensorErrorModel.from_config(imu_errors)
            self._error_state = self._errors.start()
            dt = self.stream.dt
            self.rate_covariance = self._errors.rate_covariance(dt)
            self.force_covariance = self._errors.force_covariance(dt)
            self.mag_covariance = self._errors.magnetic_covariance(dt)
            self.field = np.array(imu_errors.magnetic_field)
            # Load the compiled kernels now (from numba's cache): the first batch of a live
            # stream must not wait for them while a tact is due.
            one = np.zeros((1, 3))
            self._errors.apply(self._errors.start(), 1, dt, one, one, [[1.0, 0, 0, 0]])
        self.timing = None if timing is None or timing.is_ideal else timing
        """The timing faults (imu.timing); None: every sample on time, once, stamped exactly."""
        self.faults: Any = None
        if self.timing is not None:
            from qref_ros.stream.processors.timing import TimingFaults

            self.faults = TimingFaults(self.timing, self.dt_ns, self.steps, sensor_frame,
                                       EmulatorBatch.TRUTH_POSITION)
        if start_ns is not None:
            self.start(start_ns)

    @property
    def steps(self) -> Optional[int]:
        """Return the number of increments, or None when unbounded."""
        return self.stream.steps

    @property
    def dt_ns(self) -> int:
        """Δt in integer ns."""
        return self.stream.dt_ns

    def start(self, start_ns: int) -> None:
        """Fix the stamp of tact 0 (integer ns); refuse stamps ROS Time cannot hold."""
        last = start_ns + (self.steps or 0) * self.dt_ns
        check_stamps('start_time', int(start_ns), last)
        if self.faults is not None:  # the sensor clock's stamps, 10 σ of jitter either side
            model = self.faults.model
            clock = model.clock_ns(np.array([0, self.steps or 0]), int(start_ns))
            margin = abs(model.jump_ns) + round(10 * model.jitter_ns)
            low, high = int(clock.min()) - margin, int(clock.max()) + margin
            if low < 0 or high > MAX_STAMP_NS:
                raise refuse('timing.clock_offset', self.timing.clock_offset,
                             f'the sensor clock would stamp from {low / NS_PER_S:.0f} s to '
                             f'{high / NS_PER_S:.0f} s; builtin_interfaces/Time holds 0 … '
                             f'{MAX_STAMP_NS // NS_PER_S} s')
        self.stream.start_ns = int(start_ns)
        self.started = True

    def stamp_ns(self, index: int) -> int:
        """Stamp of tact ``index``."""
        return self.stream.stamp_ns(index)

    def done(self, next_index: int) -> bool:
        """Whether tact ``next_index`` is past the end of a bounded stream."""
        return self.steps is not None and next_index > self.steps

    def initial_truth(self) -> bytes:
        """truth/orientation of tact 0, Λ(t_0), for alignment."""
        stamp = self.stamp_ns(0)
        return cdr.encode_quaternion_stamped([stamp], self.reference_frame,
                                             self.stream.initial_truth()[None])[0]

    def batch(self, first: int, count: int) -> EmulatorBatch:
        """
        Tacts first … first + count − 1 (first ≥ 1), clipped to the end of the stream.

        With an error model the batches must follow one another (first = the last batch's
        end + 1; ValueError otherwise): the error streams are drawn tact after tact, so the
        values do not depend on how the run is cut into batches. The accelerometer's errors
        act on the mean force Δv_n/Δt (so does the gyroscope's g-sensitivity), and the
        published Δṽ_n is the corrupted mean times Δt: Δṽ_n/Δt is the published force.
        """
        tacts = self.stream.batch(first, count)
        if self._errors is None:
            increment, rate, force = tacts.increment, tacts.rate, tacts.specific_force
            field = magnetic_field(tacts.truth, self.field)
            velocity = tacts.delta_velocity
        else:
            if first != self._next:
                raise refuse('first', first,
                             f'the IMU error streams are at tact {self._next}, so the batch must '
                             'start there')
            corrupted = self._errors.apply(self._error_state, first, self.stream.dt,
                                           tacts.increment, tacts.specific_force, tacts.truth)
            increment, rate = corrupted.increment, corrupted.rate
            force, field = corrupted.specific_force, corrupted.magnetic_field
            velocity = force * self.stream.dt
        self._next = first + len(tacts.index)
        imu, delta, truth = cdr.encode_tacts(tacts.stamp_ns, rate, force, increment,
                                             tacts.truth, self.sensor_frame,
                                             self.reference_frame, self.rate_covariance,
                                             self.force_covariance)
        mag = cdr.encode_magnetic_field(tacts.stamp_ns, self.sensor_frame, field,
                                        self.mag_covariance)
        dv = cdr.encode_vector3_stamped(tacts.stamp_ns, self.sensor_frame, velocity)
        return EmulatorBatch(tacts, imu, delta, truth, mag, increment, rate, force, field, dv,
                             velocity)

    def events(self, first: int, count: int) -> Tuple[List[Event], EmulatorBatch]:
        """
        Tacts first … first + count − 1 as timed events; return them and the batch.

        Without timing faults each tact is one event at n·Δt with its ``messages()``; with
        them, what stream.processors.timing makes of the batch (the truth at n·Δt, the
        samples when released, restamped, with imu/time_reference).
        """
        from qref_ros.stream.processors.timing import tact_events

        batch = self.batch(first, count)
        tacts = batch.tacts.index.tolist()
        if self.faults is None:
            offsets = (batch.tacts.index * self.dt_ns).tolist()
            return tact_events(offsets, tacts, batch.messages()), batch
        final = self.done(first + len(tacts))
        return (self.faults.events(tacts, batch.messages(), self.stream.start_ns, final),
                batch)

    def description(self, **extra: object) -> RunDescription:
        """Return what determines this stream (once started): model, time grid, frames, errors."""
        model = self.stream.model
        errors = None if self.imu_errors is None else self.imu_errors.to_mapping()
        timing = None if self.timing is None else self.timing.to_mapping()
        return RunDescription(model=model.name, params=dict(model.params), dt=self.stream.dt,
                              start_ns=self.stream.start_ns, duration=self.duration,
                              gravity=self.stream.gravity, sensor_frame=self.sensor_frame,
                              reference_frame=self.reference_frame, imu_errors=errors,
                              timing=timing, lever_arm=list(self.stream.lever_arm),
                              package_version=__version__, **extra)  # type: ignore[arg-type]

    def clock(self, stamp_ns: int) -> bytes:
        """/clock at ``stamp_ns`` (rosgraph_msgs/Clock)."""
        return cdr.encode_clock(stamp_ns)

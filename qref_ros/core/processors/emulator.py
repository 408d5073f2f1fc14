"""EmulatorCore: a reference model sampled as a delta-angle IMU, encoded as the messages."""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

from qref_ros import __version__
from qref_ros.core import cdr
from qref_ros.core.description import RunDescription
from qref_ros.core.imu import STANDARD_GRAVITY
from qref_ros.core.models import ReferenceModel
from qref_ros.core.stream import GyroStream, StreamBatch
from qref_ros.core.timegrid import check_stamps

SENSOR_FRAME = 'imu_link'
"""REP-145 default sensor frame."""
REFERENCE_FRAME = 'odom'
"""Frame of the truth (REP-105: continuous, drifting)."""


@dataclass(frozen=True)
class EmulatorBatch:
    """Tacts of one batch: the exact arrays and their messages, one per tact each."""

    tacts: StreamBatch
    imu: List[bytes]
    """imu/data_raw, sensor_msgs/Imu."""
    delta: List[bytes]
    """imu/delta_angle, geometry_msgs/Vector3Stamped."""
    truth: List[bytes]
    """truth/orientation, geometry_msgs/QuaternionStamped."""


class EmulatorCore:
    """
    The gyro emulator's numbers and messages (docs/conventions.md, time and stamps).

    Tact 0 is the truth Λ(t_0) alone; tact n ≥ 1 carries θ*_n, θ*_n/Δt, the specific force and
    Λ(t_n), stamped start + n·Δt. The start stamp may be fixed later (``start``), e.g. when
    tact 0 is actually published in real time.
    """

    def __init__(self, model: ReferenceModel, dt: float, duration: float = 0.0, *,
                 start_ns: Optional[int] = None, gravity: float = STANDARD_GRAVITY,
                 sensor_frame: str = SENSOR_FRAME,
                 reference_frame: str = REFERENCE_FRAME) -> None:
        self.stream = GyroStream(model, dt, 0, duration, gravity)
        self.duration = float(duration)
        self.sensor_frame = sensor_frame
        self.reference_frame = reference_frame
        self.started = False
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
        """Tacts first … first + count − 1 (first ≥ 1), clipped to the end of the stream."""
        tacts = self.stream.batch(first, count)
        imu, delta, truth = cdr.encode_tacts(tacts.stamp_ns, tacts.rate, tacts.specific_force,
                                             tacts.increment, tacts.truth, self.sensor_frame,
                                             self.reference_frame)
        return EmulatorBatch(tacts, imu, delta, truth)

    def description(self, **extra: object) -> RunDescription:
        """Return what determines this stream (once started): model, time grid, frames."""
        model = self.stream.model
        return RunDescription(model=model.name, params=dict(model.params), dt=self.stream.dt,
                              start_ns=self.stream.start_ns, duration=self.duration,
                              gravity=self.stream.gravity, sensor_frame=self.sensor_frame,
                              reference_frame=self.reference_frame,
                              package_version=__version__, **extra)  # type: ignore[arg-type]

    def clock(self, stamp_ns: int) -> bytes:
        """/clock at ``stamp_ns`` (rosgraph_msgs/Clock)."""
        return cdr.encode_clock(stamp_ns)

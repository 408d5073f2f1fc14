"""
The synthetic IMU's message stream: increments, Δv, mean rates and forces, truth per tact.

Tact n ≥ 1 covers [t_{n−1}, t_n], t_n = n·Δt, and is stamped start + n·Δt in integer
nanoseconds (the end of its interval). Tact 0 carries only the truth Λ(t_0), for alignment.
The IMU sits at ``lever_arm`` (body axes, m) from the rotation centre; the truth is the body's.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import NDArray
from qref_ros.checks import finite_real, refuse
from qref_ros.core.ideal_imu import delta_velocity, gravity_rule, mean_rate, STANDARD_GRAVITY
from qref_ros.core.kinematics import check_lever_arm, LeverArm, NO_LEVER_ARM
from qref_ros.core.models import ReferenceModel
from qref_ros.core.timegrid import steps_for, tact_ns


@dataclass(frozen=True)
class StreamBatch:
    """Tacts ``index[0] … index[-1]`` of the stream, arrays along the first axis."""

    index: NDArray[np.int64]
    stamp_ns: NDArray[np.int64]
    increment: NDArray[np.float64]
    """θ*_n, rad, (k, 3)."""
    rate: NDArray[np.float64]
    """θ*_n/Δt, rad/s, (k, 3)."""
    delta_velocity: NDArray[np.float64]
    """Δv_n = ∫f dt over the tact, m/s in body axes, (k, 3)."""
    specific_force: NDArray[np.float64]
    """Δv_n/Δt, the tact mean of the specific force, m/s² in body axes, (k, 3)."""
    truth: NDArray[np.float64]
    """Λ(t_n), scalar first, (k, 4)."""


class GyroStream:
    """A model sampled as a delta-angle, delta-velocity IMU with exact truth."""

    def __init__(self, model: ReferenceModel, dt: float, start_ns: int,
                 duration: float = 0.0, gravity: float = STANDARD_GRAVITY,
                 lever_arm: LeverArm = NO_LEVER_ARM) -> None:
        self.model = model
        self.dt = finite_real('dt', dt)
        self.dt_ns = tact_ns(dt)
        self.start_ns = int(start_ns)
        self.gravity = finite_real('gravity', gravity)
        if self.gravity < 0.0:
            raise refuse('gravity', gravity, 'must be >= 0 m/s²')
        duration = finite_real('duration', duration)
        if duration < 0.0:
            raise refuse('duration', duration, 'must be >= 0 s (0 = unbounded)')
        self.steps: Optional[int] = steps_for(self.dt, duration) if duration > 0.0 else None
        """Number of increments, or None when unbounded."""
        self.lever_arm = check_lever_arm(lever_arm)
        self.rule = gravity_rule(model.harmonics, self.dt)
        """The quadrature of Δv's gravity part (core.ideal_imu.gravity_rule)."""

    def stamp_ns(self, index: int) -> int:
        """Stamp of tact ``index`` in integer nanoseconds."""
        return self.start_ns + int(index) * self.dt_ns

    def initial_truth(self) -> NDArray[np.float64]:
        """Λ(t_0), published with tact 0 for alignment."""
        return self.model.quaternion(0.0)

    def batch(self, first: int, count: int) -> StreamBatch:
        """Tacts first … first + count − 1 (first ≥ 1), clipped to the end of the stream."""
        if self.steps is not None:
            count = max(0, min(count, self.steps - first + 1))
        index = np.arange(first, first + count, dtype=np.int64)
        increment = self.model.increments(self.dt, count, start=first - 1)
        truth = self.model.quaternion(index * self.dt)
        velocity = delta_velocity(self.model, first, count, self.dt, self.gravity,
                                  self.lever_arm, self.rule)
        return StreamBatch(index=index, stamp_ns=self.start_ns + index * self.dt_ns,
                           increment=increment, rate=mean_rate(increment, self.dt),
                           delta_velocity=velocity, specific_force=velocity / self.dt,
                           truth=truth)

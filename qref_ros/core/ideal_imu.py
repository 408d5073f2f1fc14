"""What an ideal strapdown IMU at the rotation point reads: mean rate, specific force, field."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.core import quaternion as quat

STANDARD_GRAVITY = 9.80665
"""m/s², the default gravity magnitude."""

DEFAULT_MAGNETIC_FIELD = (5.5645e-6, 22.8758e-6, -42.3884e-6)
"""
Reference-frame field (T), x east, y north, z up: SDFormat's default world <magnetic_field>.

48.5 µT, dip 60.9° below the horizontal: a mid-latitude field (docs/imu-errors.md).
"""


def mean_rate(increments: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Mean body rate over each tact, θ*_n / Δt (rad/s): what an Imu message carries."""
    return np.asarray(increments, dtype=float) / dt


def specific_force(q: ArrayLike, gravity: float = STANDARD_GRAVITY) -> NDArray[np.float64]:
    """
    Specific force in body axes of a body rotating about the IMU point (m/s²).

    The reference frame has +z up and a uniform gravity field, so at rest the accelerometer
    reads +g along the body axis that points up (REP-145): f_b = Λ̃ ∘ (0, 0, g) ∘ Λ.
    """
    up = np.array([0.0, 0.0, float(gravity)])
    return quat.rotate(quat.conjugate(q), up)


def magnetic_field(q: ArrayLike, field: ArrayLike = DEFAULT_MAGNETIC_FIELD
                   ) -> NDArray[np.float64]:
    """
    Reference-frame field ``field`` (T) seen in the body: B_b = Λ̃ ∘ B ∘ Λ, exactly.

    The specific force's rule; the same bytes as imu.sensor_errors.body_magnetic_field.
    """
    return quat.rotate(quat.conjugate(q), np.asarray(field, dtype=float))

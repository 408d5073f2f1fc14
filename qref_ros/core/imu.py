"""What an ideal strapdown IMU at the rotation point reads: mean rate and specific force."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qref_ros.core import quaternion as quat

STANDARD_GRAVITY = 9.80665
"""m/s², the default gravity magnitude."""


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

"""
Attitude error vector, least-squares drift rate and the drift summary (docs/conventions.md).

Error quaternion: inertial δΛ = Λ_est ∘ Λ̃_ref (default) or body δΛ = Λ̃_ref ∘ Λ_est, scalar
forced ≥ 0, error vector φ = 2·atan2(|v|, w)·v/|v| (quaternion.to_rotation_vector). The drift
rate is the least-squares slope of each component of φ against time; the harmonic amplitude is
the largest Euclidean norm of the residual φ(t) − (a + b t) from those per-axis lines. A steady
growth shows as a drift rate, a bounded oscillation as a harmonic amplitude with near-zero rate:
the paper's "growing versus harmonic" distinction.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
import math
from typing import Dict, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import refuse
from qref_ros.core import quaternion as quat
from qref_ros.core.codes import FRAMES

FloatArray = NDArray[np.float64]

RAD_S_TO_DEG_H = 180.0 / math.pi * 3600.0
"""1 rad/s = 206264.806 deg/h."""

WRAP_WARNING_RAD = 0.9 * math.pi
"""A max error above this is near the wrap of φ at π: the LS fit means nothing."""


SUMS_SIZE = 10
"""Layout of the LS sums: n, Στ, Στ², Σφ (3), Στφ (3), max |φ|²; τ = t − t_center."""
SMALL_BATCH = 16
"""Batches up to this size are summed in plain Python (same order, less overhead)."""


def check_frame(frame: str) -> str:
    """Return ``frame`` or raise ValueError listing the allowed frames."""
    if frame not in FRAMES:
        raise refuse('frame', frame, f'must be one of {", ".join(FRAMES)}')
    return frame


def error_quaternion(q_est: ArrayLike, q_ref: ArrayLike, frame: str = 'inertial') -> FloatArray:
    """δΛ = Λ_est ∘ Λ̃_ref (inertial) or Λ̃_ref ∘ Λ_est (body), shape (..., 4)."""
    if check_frame(frame) == 'inertial':
        return quat.multiply(q_est, quat.conjugate(q_ref))
    return quat.multiply(quat.conjugate(q_ref), q_est)


def error_vector(q_est: ArrayLike, q_ref: ArrayLike, frame: str = 'inertial') -> FloatArray:
    """Error vector φ (..., 3), rad (docs/conventions.md): log of δΛ with its scalar ≥ 0."""
    return quat.to_rotation_vector(error_quaternion(q_est, q_ref, frame))


def _series(t: ArrayLike, errors: ArrayLike) -> Tuple[FloatArray, FloatArray]:
    t = np.asarray(t, dtype=float).reshape(-1)
    e = np.asarray(errors, dtype=float)
    if e.ndim != 2 or e.shape[1] != 3 or e.shape[0] != t.shape[0]:
        raise ValueError(f'errors of shape {e.shape} are not allowed: must be ({t.shape[0]}, 3)'
                         ' to match t')
    if t.shape[0] < 2:
        raise ValueError(f'{t.shape[0]} samples are not allowed: the LS fit needs at least 2')
    return t, e


def line_fit(t: ArrayLike, errors: ArrayLike) -> Tuple[FloatArray, FloatArray, float]:
    """Per-axis LS line φ ≈ offset + slope·(t − t_c): (slope (3), offset (3), t_c = mean t)."""
    t, e = _series(t, errors)
    t_c = float(t.mean())
    tau = t - t_c
    slope = tau @ (e - e.mean(axis=0)) / float(tau @ tau)
    return slope, e.mean(axis=0), t_c


def drift_rate(t: ArrayLike, errors: ArrayLike) -> FloatArray:
    """Least-squares slope of each error component against time, rad/s, shape (3,)."""
    return line_fit(t, errors)[0]


@dataclass(frozen=True)
class DriftSummary:
    """Drift of one run: LS rate, extreme and final error, harmonic amplitude."""

    drift_rate_rad_s: Tuple[float, float, float]
    """LS slope of φ per axis, rad/s."""

    drift_rate_deg_h: float
    """Norm of the drift rate, deg/h."""

    max_error_rad: float
    """Largest |φ| over the run."""

    final_error_rad: Tuple[float, float, float]
    """φ at the last update."""

    harmonic_amplitude_rad: float
    """Largest ‖φ − (a + b t)‖ from the per-axis LS lines (nan if not computed)."""

    steps: int
    """Gyro increments consumed."""

    duration: float
    """Model time covered by the increments, s (steps·dt)."""

    samples: int
    """Error samples (updates) in the fit."""

    def as_dict(self) -> Dict[str, object]:
        """Plain dict with lists for JSON."""
        result = asdict(self)
        for key in ('drift_rate_rad_s', 'final_error_rad'):
            result[key] = list(result[key])
        return result


def growth_ratio(summary: DriftSummary) -> float:
    """|drift rate|·duration / harmonic amplitude: ≫ 1 growing, ≲ 1 harmonic."""
    rate = math.hypot(*summary.drift_rate_rad_s)
    amplitude = summary.harmonic_amplitude_rad
    return rate * summary.duration / amplitude if amplitude > 0 else math.inf


def _vec(x: ArrayLike) -> Tuple[float, float, float]:
    a, b, c = (float(v) for v in np.asarray(x, dtype=float).reshape(3))
    return a, b, c


def summarize(t: ArrayLike, errors: ArrayLike, steps: Optional[int] = None,
              duration: Optional[float] = None) -> DriftSummary:
    """Exact summary of an in-memory series φ(t); steps and duration default to the series."""
    t, e = _series(t, errors)
    slope, offset, t_c = line_fit(t, e)
    residual = e - offset - np.outer(t - t_c, slope)
    return DriftSummary(
        drift_rate_rad_s=_vec(slope),
        drift_rate_deg_h=float(np.linalg.norm(slope)) * RAD_S_TO_DEG_H,
        max_error_rad=float(np.sqrt(np.max(np.einsum('ij,ij->i', e, e)))),
        final_error_rad=_vec(e[-1]),
        harmonic_amplitude_rad=float(np.sqrt(np.max(np.einsum('ij,ij->i', residual,
                                                              residual)))),
        steps=int(t.shape[0] if steps is None else steps),
        duration=float(t[-1] - t[0] if duration is None else duration),
        samples=int(t.shape[0]))


class DriftAccumulator:
    """
    Streaming LS fit of φ(t): sums of τ, τ², φ, τφ (τ = t − t_center), max |φ|, last φ.

    Choose ``t_center`` near the middle of the run (the experiment uses the midpoint of the
    update times) so the sums do not cancel. Memory is constant; the harmonic amplitude needs
    the fitted line, so it is a second pass over the data (``residual_peak``) or given to
    ``summary``.
    """

    def __init__(self, t_center: float = 0.0) -> None:
        self.t_center = float(t_center)
        self.sums = np.zeros(SUMS_SIZE)
        """n, Στ, Στ², Σφ (3), Στφ (3), max |φ|² (``SUMS_SIZE``; the kernels' layout)."""
        self.final = np.zeros(3)

    @property
    def count(self) -> int:
        """Return the number of samples added so far."""
        return int(self.sums[0])

    def add(self, t: ArrayLike, errors: ArrayLike) -> None:
        """
        Add samples φ(t) (n, 3) at times t (n,), one after the other.

        The sums grow left to right (a cumulative sum, not numpy's pairwise sum), so adding a
        series in one call or cut into any batches gives the same sums bit for bit.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        e = np.asarray(errors, dtype=float).reshape(-1, 3)
        if e.shape[0] != t.shape[0]:
            raise ValueError(f'errors of shape {e.shape} are not allowed: must be '
                             f'({t.shape[0]}, 3) to match t')
        if t.shape[0] == 0:
            return
        tau = t - self.t_center
        if t.shape[0] <= SMALL_BATCH:  # the same sequential sums, without numpy's overhead
            s = self.sums.tolist()
            for x, (a, b, c) in zip(tau.tolist(), e.tolist()):
                s[0] += 1.0
                s[1] += x
                s[2] += x * x
                s[3] += a
                s[4] += b
                s[5] += c
                s[6] += x * a
                s[7] += x * b
                s[8] += x * c
                s[9] = max(s[9], a * a + b * b + c * c)
            self.sums[:] = s
        else:
            terms = np.column_stack([np.ones_like(tau), tau, tau * tau, e, tau[:, None] * e])
            self.sums[:9] = np.cumsum(np.vstack([self.sums[:9], terms]), axis=0)[-1]
            self.sums[9] = max(self.sums[9], float(np.max(np.einsum('ij,ij->i', e, e))))
        self.final = e[-1].copy()

    def can_fit(self) -> bool:
        """Tell whether the samples span two times at least, as the LS line needs."""
        n, st, stt = self.sums[0], self.sums[1], self.sums[2]
        return bool(n >= 2 and stt - st * st / n > 0.0)

    def fit(self) -> Tuple[FloatArray, FloatArray]:
        """Per-axis LS line φ ≈ offset + slope·τ: (slope (3), offset (3))."""
        n, st, stt = self.sums[0], self.sums[1], self.sums[2]
        if not self.can_fit():
            raise ValueError(f'{int(n)} samples are not allowed: the LS fit needs samples at '
                             'two different times at least')
        mean_tau = st / n
        mean_phi = self.sums[3:6] / n
        slope = (self.sums[6:9] - st * mean_phi) / (stt - st * mean_tau)
        return slope, mean_phi - slope * mean_tau

    def residual_peak(self, t: ArrayLike, errors: ArrayLike) -> float:
        """Largest ‖φ − (offset + slope·τ)‖ over these samples, for a second pass."""
        slope, offset = self.fit()
        tau = np.asarray(t, dtype=float).reshape(-1) - self.t_center
        r = np.asarray(errors, dtype=float).reshape(-1, 3) - offset - np.outer(tau, slope)
        return float(np.sqrt(np.max(np.einsum('ij,ij->i', r, r)))) if r.size else 0.0

    def summary(self, harmonic_amplitude_rad: float, steps: int,
                duration: float) -> DriftSummary:
        """Summary from the sums and a harmonic amplitude found by a second pass."""
        slope, _ = self.fit()
        return DriftSummary(
            drift_rate_rad_s=_vec(slope),
            drift_rate_deg_h=float(np.linalg.norm(slope)) * RAD_S_TO_DEG_H,
            max_error_rad=math.sqrt(float(self.sums[9])),
            final_error_rad=_vec(self.final),
            harmonic_amplitude_rad=float(harmonic_amplitude_rad),
            steps=int(steps), duration=float(duration), samples=self.count)


VERTICAL = np.array([0.0, 0.0, 1.0])
"""The reference frame's up axis (REP-103: z up; gravity is −g along it)."""


def tilt_heading(q_est: ArrayLike, q_ref: ArrayLike) -> Tuple[FloatArray, FloatArray]:
    """
    Split the attitude error into tilt and heading, rad, shapes (...,).

    Tilt: the angle between the reference vertical seen in the body by the estimate
    (Λ̃_est ∘ z ∘ Λ_est) and by the truth (Λ̃_ref ∘ z ∘ Λ_ref): what accelerometer aiding can
    correct. Heading: the twist of the inertial error δΛ = Λ_est ∘ Λ̃_ref about the vertical,
    2·atan2(δλ3, δλ0) wrapped to (−π, π]: what only a magnetometer (or a heading aid) sees.
    """
    up_est = quat.rotate(quat.conjugate(quat.normalize(q_est)), VERTICAL)
    up_ref = quat.rotate(quat.conjugate(quat.normalize(q_ref)), VERTICAL)
    cross = np.linalg.norm(quat.cross(up_est, up_ref), axis=-1)
    tilt = np.arctan2(cross, np.einsum('...i,...i->...', up_est, up_ref))
    delta = error_quaternion(q_est, q_ref, 'inertial')
    sign = np.where(delta[..., 0] < 0.0, -1.0, 1.0)
    heading = 2.0 * np.arctan2(sign * delta[..., 3], sign * delta[..., 0])
    heading = np.where(heading > np.pi, heading - 2.0 * np.pi, heading)
    return tilt, heading


def error_angle(q_est: ArrayLike, q_ref: ArrayLike) -> FloatArray:
    """Return the total error angle |φ|, rad, shape (...,)."""
    return np.linalg.norm(error_vector(q_est, q_ref), axis=-1)

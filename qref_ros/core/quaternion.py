"""Scalar-first Hamilton quaternion algebra, vectorised over leading axes."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def multiply(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Hamilton product p ∘ q of scalar-first quaternions of shape (..., 4)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    p0, p1, p2, p3 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3
    out[..., 1] = p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2
    out[..., 2] = p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1
    out[..., 3] = p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0
    return out


def conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate Λ̃ of quaternions of shape (..., 4)."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def norm(q: ArrayLike) -> FloatArray:
    """Euclidean norm ‖Λ‖ over the last axis."""
    return np.linalg.norm(np.asarray(q, dtype=float), axis=-1)


def normalize(q: ArrayLike) -> FloatArray:
    """Return the unit quaternion Λ / ‖Λ‖."""
    q = np.asarray(q, dtype=float)
    return q / norm(q)[..., None]


def cross(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """
    Cross product a × b of vectors (..., 3), broadcast; the same bits as ``np.cross``.

    Each component is the same two products and one difference numpy forms, written out:
    on the few-row batches of the live nodes np.cross's axis handling cost more than the
    arithmetic.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def rotate(q: ArrayLike, v: ArrayLike) -> FloatArray:
    """Map vectors v (..., 3) by unit quaternions q: Λ ∘ v ∘ Λ̃ (body to reference)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def from_rotation_vector(phi: ArrayLike) -> FloatArray:
    """
    Exponential map exp(φ/2): rotation vector φ (..., 3) in rad to a unit quaternion.

    Uses sin(x)/x through numpy's sinc so small angles keep full relative accuracy.
    """
    phi = np.asarray(phi, dtype=float)
    angle = np.linalg.norm(phi, axis=-1)
    half = 0.5 * angle
    scale = 0.5 * np.sinc(half / np.pi)
    return np.concatenate([np.cos(half)[..., None], scale[..., None] * phi], axis=-1)


def to_rotation_vector(q: ArrayLike) -> FloatArray:
    """
    Logarithm map of a quaternion: φ = 2·atan2(|v|, w)·v/|v|, scalar forced ≥ 0.

    Accurate for small angles (atan2 keeps relative accuracy; at |v| = 0 the ratio is 1/w)
    and valid up to π.
    """
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0.0, -q, q)
    w = q[..., 0]
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    safe_s = np.where(s > 0.0, s, 1.0)
    ratio = np.where(s > 0.0, np.arctan2(s, w) / safe_s, 1.0 / np.where(w > 0.0, w, 1.0))
    return 2.0 * ratio[..., None] * v

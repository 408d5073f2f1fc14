"""
Exact kinematics of a harmonic body rate: ω̇, ω(t₁) − ω(t₀), ∫ωωᵀ dt, a point's acceleration.

A model's body rate is a trigonometric polynomial (``RateHarmonics``: ω_axis = Σ a·cos(νt),
a·sin(νt) or a constant), so its derivative, its change over a tact and the tact integral of
the products ω_i ω_j are trigonometric too and are written here in closed form:

    d/dt a cos(νt) = −aν sin(νt),       d/dt a sin(νt) = aν cos(νt);
    cos(νt₁) − cos(νt₀) = −2 sin(νt_m) sin(νh/2),  sin(νt₁) − sin(νt₀) = 2 cos(νt_m) sin(νh/2);
    cos α cos β = ½[cos(α−β) + cos(α+β)],  sin α sin β = ½[cos(α−β) − cos(α+β)],
    sin α cos β = ½[sin(α+β) + sin(α−β)],

each integral over [t_m − h/2, t_m + h/2] taken in the product form of core.models
(``cos_increment``, ``sin_increment``), never as a difference of two large values.

A point at the lever arm r (body axes, m) of a body rotating about its origin accelerates by
ω̇ × r + ω × (ω × r) (docs/conventions.md, "the IMU off the rotation centre"); over a tact
that integrates exactly to (ω(t_n) − ω(t_{n−1})) × r + P r − tr(P) r with P = ∫ωωᵀ dt, since
ω × (ω × r) = ω(ω·r) − |ω|² r.
"""
from __future__ import annotations

import array
import math
import numbers
from typing import Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import refuse
from qref_ros.core.models import (cos_increment, Harmonic, RateHarmonics, ReferenceModel,
                                  sin_increment)
from qref_ros.core.quaternion import cross

FloatArray = NDArray[np.float64]
LeverArm = Tuple[float, float, float]

NO_LEVER_ARM: LeverArm = (0.0, 0.0, 0.0)
"""The IMU at the rotation centre."""
LEVER_ARM_LIMIT_M = 1000.0
"""|r| per axis above this (m) is refused: no IMU is mounted a kilometre off its body's centre."""
LEVER_ARM_RULE = (f'must be 3 finite numbers (x, y, z in body axes, m), each within '
                  f'±{LEVER_ARM_LIMIT_M:g} m')


def check_lever_arm(value: object, name: str = 'lever_arm') -> LeverArm:
    """Return ``value`` as 3 finite floats within ±LEVER_ARM_LIMIT_M m, else a Refusal."""
    items = list(value) if isinstance(value, (list, tuple, np.ndarray, array.array)) else []
    if len(items) != 3 or not all(
            isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
            and math.isfinite(v) and abs(v) <= LEVER_ARM_LIMIT_M for v in items):
        raise refuse(name, value, LEVER_ARM_RULE)
    return (float(items[0]), float(items[1]), float(items[2]))


def _per_axis(values: Sequence[Tuple[int, FloatArray]], shape: Tuple[int, ...]) -> FloatArray:
    """Sum (axis, value) pairs into (..., 3), terms added left to right per axis."""
    out = np.zeros(shape + (3,))
    for axis, value in values:
        out[..., axis] += value
    return out


def angular_acceleration(harmonics: RateHarmonics, t: ArrayLike) -> FloatArray:
    """ω̇(t), rad/s², (..., 3): the derivative of every harmonic term."""
    t = np.asarray(t, dtype=float)
    parts = []
    for h in harmonics.terms:
        if h.function == 'cos':
            parts.append((h.axis, -h.amplitude * h.frequency * np.sin(h.frequency * t)))
        elif h.function == 'sin':
            parts.append((h.axis, h.amplitude * h.frequency * np.cos(h.frequency * t)))
    return _per_axis(parts, t.shape)


def rate_change(harmonics: RateHarmonics, t_mid: ArrayLike, h: float) -> FloatArray:
    """ω(t_m + h/2) − ω(t_m − h/2) = ∫ω̇ dt over the interval, in product form, (..., 3)."""
    t_mid = np.asarray(t_mid, dtype=float)
    parts = []
    for term in harmonics.terms:
        half = math.sin(0.5 * term.frequency * h)
        if term.function == 'cos':
            parts.append((term.axis, -2.0 * term.amplitude * half
                          * np.sin(term.frequency * t_mid)))
        elif term.function == 'sin':
            parts.append((term.axis, 2.0 * term.amplitude * half
                          * np.cos(term.frequency * t_mid)))
    return _per_axis(parts, t_mid.shape)


def _as_trig(term: Harmonic) -> Tuple[str, float]:
    """Return (function, frequency) of a term, a constant as cos(0·t)."""
    return ('cos', 0.0) if term.function == 'const' else (term.function, term.frequency)


def rate_products(harmonics: RateHarmonics, t_mid: ArrayLike, h: float) -> FloatArray:
    """P = ∫ ω ωᵀ dt over [t_m − h/2, t_m + h/2], exact, (..., 3, 3) (symmetric)."""
    t_mid = np.asarray(t_mid, dtype=float)
    out = np.zeros(t_mid.shape + (3, 3))
    terms = harmonics.terms
    for i, first in enumerate(terms):
        f1, nu1 = _as_trig(first)
        for second in terms[i:]:
            f2, nu2 = _as_trig(second)
            # The product-to-sum identities of the module docstring, term by term.
            if f1 == f2:
                sign = 1.0 if f1 == 'cos' else -1.0
                value = (cos_increment(nu1 - nu2, t_mid, h)
                         + sign * cos_increment(nu1 + nu2, t_mid, h))
            else:
                sign = 1.0 if f1 == 'sin' else -1.0
                value = (sin_increment(nu1 + nu2, t_mid, h)
                         + sign * sin_increment(nu1 - nu2, t_mid, h))
            value = 0.5 * first.amplitude * second.amplitude * value
            a, b = first.axis, second.axis
            out[..., a, b] += value
            if second is not first:
                out[..., b, a] += value
    return out


def lever_arm_acceleration(model: ReferenceModel, t: ArrayLike,
                           lever_arm: ArrayLike) -> FloatArray:
    """ω̇ × r + ω × (ω × r) at t, m/s², body axes, (..., 3)."""
    t = np.asarray(t, dtype=float)
    r = np.asarray(lever_arm, dtype=float)
    omega = model.angular_velocity(t)
    return cross(angular_acceleration(model.harmonics, t), r) + cross(omega, cross(omega, r))


def lever_arm_velocity(model: ReferenceModel, t_mid: ArrayLike, h: float,
                       lever_arm: ArrayLike) -> FloatArray:
    """∫ (ω̇ × r + ω × (ω × r)) dt over [t_m − h/2, t_m + h/2], exact, m/s, (..., 3)."""
    t_mid = np.asarray(t_mid, dtype=float)
    r = np.asarray(lever_arm, dtype=float)
    harmonics = model.harmonics
    products = rate_products(harmonics, t_mid, h)
    trace = products[..., 0, 0] + products[..., 1, 1] + products[..., 2, 2]
    return (cross(rate_change(harmonics, t_mid, h), r) + products @ r
            - trace[..., None] * r)

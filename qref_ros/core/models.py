"""
Exact reference rotation models of Plaksiy (2013) and classical coning, one interface.

Every model gives, for any shape of model time ``t`` (s):

- ``quaternion(t)`` → (..., 4), scalar first, body to reference frame;
- ``angular_velocity(t)`` → (..., 3), the body-frame rate ω (rad/s);
- ``angle(t)`` → (..., 3), θ(t) = ∫₀ᵗ ω dt (rad);
- ``increments(dt, n, start=0)`` → (n, 3), row k = θ(t_{start+k+1}) − θ(t_{start+k}), t_j = j·dt.

The integrals are written with the two kernels

    S(f, t) = ∫₀ᵗ cos(f s) ds = sin(f t)/f,     C(f, t) = ∫₀ᵗ sin(f s) ds = (1 − cos(f t))/f,

evaluated through ``sinc`` so that they stay exact and continuous where the paper's
denominators of (7) vanish (f → 0). Increments use the difference forms

    ∫_{t0}^{t1} cos(f s) ds = h·cos(f t_m)·sinc(f h / 2π),
    ∫_{t0}^{t1} sin(f s) ds = h·sin(f t_m)·sinc(f h / 2π),   h = t1 − t0, t_m = (t0 + t1)/2,

never a difference of two large angles, so each increment keeps its own relative accuracy.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
import math
import numbers
from typing import Callable, Dict, Mapping, Protocol, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

UNIT_NORM_TOLERANCE = 1e-9
"""Allowed |ξ² + η² − 1| of the precession model (3)."""


def finite_real(name: str, value: object) -> float:
    """Return ``value`` as float, or raise ValueError naming the parameter and the rule."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'{name} = {value!r} is not allowed: must be a finite real number')
    result = float(value)
    if not math.isfinite(result):
        raise ValueError(f'{name} = {value!r} is not allowed: must be a finite real number')
    return result


def _time(t: ArrayLike) -> FloatArray:
    return np.asarray(t, dtype=float)


def _cos_integral(f: float, t: FloatArray) -> FloatArray:
    """S(f, t) = ∫₀ᵗ cos(f s) ds = sin(f t)/f, with the limit t at f = 0."""
    return t * np.sinc(f * t / np.pi)


def _sin_integral(f: float, t: FloatArray) -> FloatArray:
    """C(f, t) = ∫₀ᵗ sin(f s) ds = (1 − cos(f t))/f = t·sin(f t/2)·sinc(f t/2π)."""
    half = 0.5 * f * t
    return t * np.sin(half) * np.sinc(half / np.pi)


def _cos_increment(f: float, t_mid: FloatArray, h: float) -> FloatArray:
    """∫ cos(f s) ds over [t_m − h/2, t_m + h/2], as a product (no cancellation)."""
    return h * np.sinc(0.5 * f * h / np.pi) * np.cos(f * t_mid)


def _sin_increment(f: float, t_mid: FloatArray, h: float) -> FloatArray:
    """∫ sin(f s) ds over [t_m − h/2, t_m + h/2], as a product (no cancellation)."""
    return h * np.sinc(0.5 * f * h / np.pi) * np.sin(f * t_mid)


class ReferenceModel(Protocol):
    """What every reference model provides."""

    name: str

    @property
    def params(self) -> Dict[str, float]:
        """Model parameters by name."""

    def quaternion(self, t: ArrayLike) -> FloatArray:
        """Attitude quaternion Λ(t), scalar first, shape (..., 4)."""

    def angular_velocity(self, t: ArrayLike) -> FloatArray:
        """Body-frame angular velocity ω(t), rad/s, shape (..., 3)."""

    def angle(self, t: ArrayLike) -> FloatArray:
        """Integrated angle θ(t) = ∫₀ᵗ ω dt, rad, shape (..., 3)."""

    def increments(self, dt: float, n: int, start: int = 0) -> FloatArray:
        """Gyro increments θ*, eq. (8), shape (n, 3)."""


Kernel = Callable[[float, FloatArray], FloatArray]
"""∫cos(f s) ds or ∫sin(f s) ds over an interval, as a function of (f, t)."""


class _KernelModel(ABC):
    """Shared ``angle`` and ``increments`` of models written with the kernels S and C."""

    def angle(self, t: ArrayLike) -> FloatArray:
        """Integrated angle θ(t) = ∫₀ᵗ ω dt."""
        t = _time(t)
        return self._combine(_cos_integral, _sin_integral, t, t)

    def increments(self, dt: float, n: int, start: int = 0) -> FloatArray:
        """Gyro increments θ*_j = θ(t_j) − θ(t_{j−1}), eq. (8), j = start+1 … start+n."""
        dt = finite_real('dt', dt)
        if dt <= 0.0:
            raise ValueError(f'dt = {dt!r} is not allowed: must be > 0 s')
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 0:
            raise ValueError(f'n = {n!r} is not allowed: must be an integer >= 0')
        if isinstance(start, bool) or not isinstance(start, numbers.Integral) or start < 0:
            raise ValueError(f'start = {start!r} is not allowed: must be an integer >= 0')
        t_mid = (np.arange(int(n), dtype=float) + (int(start) + 0.5)) * dt
        return self.interval_increments(t_mid, dt)

    def interval_increments(self, t_mid: FloatArray, h: float) -> FloatArray:
        """∫ ω dt over [t_m − h/2, t_m + h/2] for every t_m, in product form, (..., 3)."""
        def cos_int(f: float, tm: FloatArray) -> FloatArray:
            return _cos_increment(f, tm, h)

        def sin_int(f: float, tm: FloatArray) -> FloatArray:
            return _sin_increment(f, tm, h)

        return self._combine(cos_int, sin_int, t_mid, np.full_like(t_mid, h))

    @abstractmethod
    def _combine(self, cos_int: Kernel, sin_int: Kernel, t: FloatArray,
                 duration: FloatArray) -> FloatArray:
        """θ over an interval from the kernels; ``duration`` is the interval length."""


class PrecessionModel(_KernelModel):
    """Three-frequency precession-type model, eqs. (3), (6), (7), (8) of Plaksiy (2013)."""

    name = 'precession'

    def __init__(self, k1: float, k2: float, k3: float, xi: float, eta: float) -> None:
        self.k1 = finite_real('k1', k1)
        self.k2 = finite_real('k2', k2)
        self.k3 = finite_real('k3', k3)
        self.xi = finite_real('xi', xi)
        self.eta = finite_real('eta', eta)
        squared_sum = self.xi ** 2 + self.eta ** 2
        if abs(squared_sum - 1.0) > UNIT_NORM_TOLERANCE:
            raise ValueError(
                f'xi = {xi!r}, eta = {eta!r}: xi² + eta² = {squared_sum!r}, '
                f'must be 1 within {UNIT_NORM_TOLERANCE:g}')
        k1, k2, k3, xi, eta = self.k1, self.k2, self.k3, self.xi, self.eta
        # Amplitudes and frequencies of (6).
        self._a = eta * (2.0 * k1 + xi * k2 + xi * k3)
        self._b = 0.5 * eta * (k2 + k3)
        self._f_spin = k2 - k3
        self._f_minus = 2.0 * k1 - k2 + k3
        self._f_plus = 2.0 * k1 + k2 - k3
        self._f_nut = 2.0 * k1
        self._w3_const = 2.0 * xi * k1 + k2 + xi * xi * k2 - eta * eta * k3
        self._w3_harm = k2 - xi * xi * k2 + eta * eta * k3

    @property
    def params(self) -> Dict[str, float]:
        """Model parameters by name."""
        return {'k1': self.k1, 'k2': self.k2, 'k3': self.k3, 'xi': self.xi, 'eta': self.eta}

    def quaternion(self, t: ArrayLike) -> FloatArray:
        """Attitude quaternion Λ(t), eq. (3)."""
        t = _time(t)
        s1, c1 = np.sin(self.k1 * t), np.cos(self.k1 * t)
        s2, c2 = np.sin(self.k2 * t), np.cos(self.k2 * t)
        s3, c3 = np.sin(self.k3 * t), np.cos(self.k3 * t)
        return np.stack([
            c1 * c2 - self.xi * s1 * s2,
            self.eta * s1 * c3,
            self.eta * s1 * s3,
            c1 * s2 + self.xi * s1 * c2,
        ], axis=-1)

    def angular_velocity(self, t: ArrayLike) -> FloatArray:
        """Body rate ω(t), eq. (6)."""
        t = _time(t)
        bm = self._b * (1.0 - self.xi)
        bp = self._b * (1.0 + self.xi)
        sp, sm, ss = self._f_plus * t, self._f_minus * t, self._f_spin * t
        return np.stack([
            self._a * np.cos(ss) + bm * np.cos(sm) - bp * np.cos(sp),
            -self._a * np.sin(ss) + bm * np.sin(sm) + bp * np.sin(sp),
            self._w3_const + self._w3_harm * np.cos(self._f_nut * t),
        ], axis=-1)

    def _combine(self, cos_int: Kernel, sin_int: Kernel, t: FloatArray,
                 duration: FloatArray) -> FloatArray:
        """Integrated angles (7) over an interval, continuous where its denominators vanish."""
        bm = self._b * (1.0 - self.xi)
        bp = self._b * (1.0 + self.xi)
        return np.stack([
            self._a * cos_int(self._f_spin, t) + bm * cos_int(self._f_minus, t)
            - bp * cos_int(self._f_plus, t),
            -self._a * sin_int(self._f_spin, t) + bm * sin_int(self._f_minus, t)
            + bp * sin_int(self._f_plus, t),
            self._w3_const * duration + self._w3_harm * cos_int(self._f_nut, t),
        ], axis=-1)


_THREE_FREQUENCY_AXES = (2, 0, 1)
"""Vector part of model (2) = vector part of model (3) reordered as (λ3, λ1, λ2)."""


class ThreeFrequencyModel(_KernelModel):
    """
    The earlier three-frequency model, eq. (2) (Kuznetsov, Oleynik, Demenkov, Plaksiy).

    Its rate and angles come from model (3) with ξ = 0, η = 1 and frequencies (k2, k1, k3),
    body axes relabelled cyclically (MODEL.md, special cases); the quaternion is (2) itself.
    """

    name = 'three_frequency'

    def __init__(self, k1: float, k2: float, k3: float) -> None:
        self.k1 = finite_real('k1', k1)
        self.k2 = finite_real('k2', k2)
        self.k3 = finite_real('k3', k3)
        self._precession = PrecessionModel(self.k2, self.k1, self.k3, 0.0, 1.0)

    @property
    def params(self) -> Dict[str, float]:
        """Model parameters by name."""
        return {'k1': self.k1, 'k2': self.k2, 'k3': self.k3}

    def quaternion(self, t: ArrayLike) -> FloatArray:
        """Attitude quaternion Λ(t), eq. (2)."""
        t = _time(t)
        s1, c1 = np.sin(self.k1 * t), np.cos(self.k1 * t)
        s2, c2 = np.sin(self.k2 * t), np.cos(self.k2 * t)
        s3, c3 = np.sin(self.k3 * t), np.cos(self.k3 * t)
        return np.stack([c1 * c2, s1 * c2, s2 * c3, s2 * s3], axis=-1)

    def angular_velocity(self, t: ArrayLike) -> FloatArray:
        """Body rate ω(t): eq. (6) under the mapping of (2) onto (3)."""
        return self._precession.angular_velocity(t)[..., _THREE_FREQUENCY_AXES]

    def _combine(self, cos_int: Kernel, sin_int: Kernel, t: FloatArray,
                 duration: FloatArray) -> FloatArray:
        """Angles and increments, eqs. (7), (8), under the mapping of (2) onto (3)."""
        return self._precession._combine(cos_int, sin_int, t, duration)[
            ..., _THREE_FREQUENCY_AXES]


class ConingModel(_KernelModel):
    """
    Classical coning about body x (strapdown-algorithms.md 1.1, the PSINS form).

    Λ = [cos(α/2), 0, sin(α/2)·cos Ωt, sin(α/2)·sin Ωt], α the half-angle (rad), Ω the coning
    rate (rad/s).
    """

    name = 'coning'

    def __init__(self, half_angle: float, coning_rate: float) -> None:
        self.half_angle = finite_real('half_angle', half_angle)
        if not 0.0 < self.half_angle < math.pi:
            raise ValueError(
                f'half_angle = {half_angle!r} is not allowed: must be in (0, pi) rad')
        self.coning_rate = finite_real('coning_rate', coning_rate)
        self._axial_rate = -2.0 * self.coning_rate * math.sin(0.5 * self.half_angle) ** 2
        self._sin_alpha = math.sin(self.half_angle)

    @property
    def params(self) -> Dict[str, float]:
        """Model parameters by name."""
        return {'half_angle': self.half_angle, 'coning_rate': self.coning_rate}

    def quaternion(self, t: ArrayLike) -> FloatArray:
        """Attitude quaternion Λ(t) of coning."""
        t = _time(t)
        s = math.sin(0.5 * self.half_angle)
        phase = self.coning_rate * t
        return np.stack([np.full_like(t, math.cos(0.5 * self.half_angle)), np.zeros_like(t),
                         s * np.cos(phase), s * np.sin(phase)], axis=-1)

    def angular_velocity(self, t: ArrayLike) -> FloatArray:
        """Body rate ω = [−2Ω sin²(α/2), −Ω sin α sin Ωt, Ω sin α cos Ωt]."""
        t = _time(t)
        amplitude = self.coning_rate * self._sin_alpha
        phase = self.coning_rate * t
        return np.stack([np.full_like(t, self._axial_rate), -amplitude * np.sin(phase),
                         amplitude * np.cos(phase)], axis=-1)

    def _combine(self, cos_int: Kernel, sin_int: Kernel, t: FloatArray,
                 duration: FloatArray) -> FloatArray:
        """Integrated coning angles over an interval."""
        amplitude = self.coning_rate * self._sin_alpha
        return np.stack([self._axial_rate * duration,
                         -amplitude * sin_int(self.coning_rate, t),
                         amplitude * cos_int(self.coning_rate, t)], axis=-1)


MODELS: Mapping[str, Tuple[Callable[..., ReferenceModel], Tuple[str, ...]]] = {
    'precession': (PrecessionModel, ('k1', 'k2', 'k3', 'xi', 'eta')),
    'three_frequency': (ThreeFrequencyModel, ('k1', 'k2', 'k3')),
    'coning': (ConingModel, ('half_angle', 'coning_rate')),
}
"""Model registry: name → (class, parameter names)."""


def model_parameter_names(name: str) -> Tuple[str, ...]:
    """Parameter names of the model called ``name``."""
    return _lookup(name)[1]


def _lookup(name: str) -> Tuple[Callable[..., ReferenceModel], Tuple[str, ...]]:
    try:
        return MODELS[name]
    except (KeyError, TypeError):
        raise ValueError(f'model = {name!r} is not allowed: must be one of '
                         f'{", ".join(MODELS)}') from None


def make_model(name: str, **params: float) -> ReferenceModel:
    """Build the model called ``name`` from its parameters (all required, no others)."""
    factory, names = _lookup(name)
    unknown = sorted(set(params) - set(names))
    if unknown:
        raise ValueError(f'{unknown[0]} = {params[unknown[0]]!r} is not allowed for model '
                         f'{name!r}: its parameters are {", ".join(names)}')
    missing = [key for key in names if key not in params]
    if missing:
        raise ValueError(f'{missing[0]} is missing: model {name!r} needs {", ".join(names)}')
    return factory(**params)

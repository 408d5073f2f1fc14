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
from dataclasses import dataclass
import math
from typing import Callable, Dict, Mapping, Optional, Protocol, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import count, finite_real, positive, Refusal, refuse
from qref_ros.core.codes import KERNEL_CONING, KERNEL_PRECESSION, KERNEL_THREE_FREQUENCY

FloatArray = NDArray[np.float64]

UNIT_NORM_TOLERANCE = 1e-9
"""Allowed |ξ² + η² − 1| of the precession model (3)."""


def _time(t: ArrayLike) -> FloatArray:
    return np.asarray(t, dtype=float)


def _phases(t: ArrayLike, *frequencies: float) -> Tuple[Tuple[FloatArray, FloatArray], ...]:
    """Return (sin, cos) of each frequency·t, for the quaternions (2) and (3)."""
    t = _time(t)
    return tuple((np.sin(k * t), np.cos(k * t)) for k in frequencies)


def _cos_integral(f: float, t: FloatArray) -> FloatArray:
    """S(f, t) = ∫₀ᵗ cos(f s) ds = sin(f t)/f, with the limit t at f = 0."""
    return t * np.sinc(f * t / np.pi)


def _sin_integral(f: float, t: FloatArray) -> FloatArray:
    """C(f, t) = ∫₀ᵗ sin(f s) ds = (1 − cos(f t))/f = t·sin(f t/2)·sinc(f t/2π)."""
    half = 0.5 * f * t
    return t * np.sin(half) * np.sinc(half / np.pi)


def cos_increment(f: float, t_mid: FloatArray, h: float) -> FloatArray:
    """∫ cos(f s) ds over [t_m − h/2, t_m + h/2], as a product (no cancellation)."""
    return h * np.sinc(0.5 * f * h / np.pi) * np.cos(f * t_mid)


def sin_increment(f: float, t_mid: FloatArray, h: float) -> FloatArray:
    """∫ sin(f s) ds over [t_m − h/2, t_m + h/2], as a product (no cancellation)."""
    return h * np.sinc(0.5 * f * h / np.pi) * np.sin(f * t_mid)


@dataclass(frozen=True)
class Harmonic:
    """One term of a body-rate component: ω_axis += amplitude·function(frequency·t)."""

    axis: int
    """Body axis 0, 1, 2 (x, y, z)."""
    function: str
    """'cos', 'sin', or 'const' (a constant rate; frequency 0)."""
    frequency: float
    """rad/s."""
    amplitude: float
    """rad/s."""


@dataclass(frozen=True)
class RateHarmonics:
    """A body rate written as a trigonometric polynomial: the terms of every axis, in order."""

    terms: Tuple[Harmonic, ...]

    def frequencies(self) -> Tuple[float, ...]:
        """Distinct non-zero |frequencies| of the periodic terms, rad/s, ascending."""
        return tuple(sorted({abs(h.frequency) for h in self.terms
                             if h.function != 'const' and h.frequency != 0.0}))

    def periods_s(self) -> Tuple[float, ...]:
        """Periods of the periodic terms, s, ascending."""
        return tuple(sorted(2.0 * math.pi / f for f in self.frequencies()))

    def rate_bound(self) -> float:
        """Upper bound of |ω| over all t: the norm of the per-axis sums of |amplitude|."""
        per_axis = [sum(abs(h.amplitude) for h in self.terms if h.axis == axis)
                    for axis in range(3)]
        return math.sqrt(sum(x * x for x in per_axis))


class ReferenceModel(Protocol):
    """What every reference model provides."""

    name: str

    @property
    def params(self) -> Dict[str, float]:
        """Model parameters by name."""

    @property
    def harmonics(self) -> RateHarmonics:
        """Return the body rate ω(t) as its harmonic terms (frequencies and amplitudes)."""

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


class HarmonicModel(ABC):
    """
    A model whose body rate is a trigonometric polynomial (its ``harmonics``).

    Rate, angle and increments are evaluated from the terms in their order, so a model is its
    quaternion formula and its harmonic terms; the terms are summed left to right per axis.
    """

    @property
    @abstractmethod
    def harmonics(self) -> RateHarmonics:
        """Return the body rate ω(t) as its harmonic terms."""

    def angular_velocity(self, t: ArrayLike) -> FloatArray:
        """Body rate ω(t) from the harmonic terms."""
        t = _time(t)
        functions = {'cos': np.cos, 'sin': np.sin}

        def term(h: Harmonic) -> FloatArray:
            if h.function == 'const':
                return np.full_like(t, h.amplitude)
            return h.amplitude * functions[h.function](h.frequency * t)

        return self._sum(term, t)

    def angle(self, t: ArrayLike) -> FloatArray:
        """Integrated angle θ(t) = ∫₀ᵗ ω dt."""
        t = _time(t)
        return self._integrate(_cos_integral, _sin_integral, t, t)

    def increments(self, dt: float, n: int, start: int = 0) -> FloatArray:
        """Gyro increments θ*_j = θ(t_j) − θ(t_{j−1}), eq. (8), j = start+1 … start+n."""
        dt = positive('dt', dt)
        n = count('n', n)
        start = count('start', start)
        t_mid = (np.arange(n, dtype=float) + (start + 0.5)) * dt
        return self.interval_increments(t_mid, dt)

    def interval_increments(self, t_mid: FloatArray, h: float) -> FloatArray:
        """∫ ω dt over [t_m − h/2, t_m + h/2] for every t_m, in product form, (..., 3)."""
        def cos_int(f: float, tm: FloatArray) -> FloatArray:
            return cos_increment(f, tm, h)

        def sin_int(f: float, tm: FloatArray) -> FloatArray:
            return sin_increment(f, tm, h)

        return self._integrate(cos_int, sin_int, t_mid, np.full_like(t_mid, h))

    def _integrate(self, cos_int: Kernel, sin_int: Kernel, t: FloatArray,
                   duration: FloatArray) -> FloatArray:
        """θ over an interval from the kernels; ``duration`` is the interval length."""
        kernels = {'cos': cos_int, 'sin': sin_int}

        def term(h: Harmonic) -> FloatArray:
            if h.function == 'const':
                return h.amplitude * duration
            return h.amplitude * kernels[h.function](h.frequency, t)

        return self._sum(term, t)

    def _sum(self, term: Callable[[Harmonic], FloatArray], t: FloatArray) -> FloatArray:
        """Per axis, the terms summed left to right (zero for an axis without terms)."""
        axes = []
        for axis in range(3):
            total: Optional[FloatArray] = None
            for h in self.harmonics.terms:
                if h.axis == axis:
                    value = term(h)
                    total = value if total is None else total + value
            axes.append(np.zeros_like(t) if total is None else total)
        return np.stack(axes, axis=-1)


@dataclass(frozen=True)
class PackedModel:
    """A model's formula for the compiled engine: its kernel code and constants."""

    code: int
    k: FloatArray
    """Frequencies whose e^{i k t} the kernel builds on, rad/s."""
    params: FloatArray


class PrecessionModel(HarmonicModel):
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
            raise Refusal('xi', self.xi, f'xi² + eta² = {squared_sum!r} must be 1 within '
                          f'{UNIT_NORM_TOLERANCE:g}', also=(('eta', self.eta),))
        k1, k2, k3, xi, eta = self.k1, self.k2, self.k3, self.xi, self.eta
        # Amplitudes A, B and the frequencies of (6).
        self.a = eta * (2.0 * k1 + xi * k2 + xi * k3)
        self.b = 0.5 * eta * (k2 + k3)
        self.f_spin = k2 - k3
        self.f_minus = 2.0 * k1 - k2 + k3
        self.f_plus = 2.0 * k1 + k2 - k3
        self.f_nut = 2.0 * k1
        self.w3_const = 2.0 * xi * k1 + k2 + xi * xi * k2 - eta * eta * k3
        self.w3_harm = k2 - xi * xi * k2 + eta * eta * k3
        bm = self.b * (1.0 - xi)
        bp = self.b * (1.0 + xi)
        self._harmonics = RateHarmonics((
            Harmonic(0, 'cos', self.f_spin, self.a), Harmonic(0, 'cos', self.f_minus, bm),
            Harmonic(0, 'cos', self.f_plus, -bp),
            Harmonic(1, 'sin', self.f_spin, -self.a), Harmonic(1, 'sin', self.f_minus, bm),
            Harmonic(1, 'sin', self.f_plus, bp),
            Harmonic(2, 'const', 0.0, self.w3_const),
            Harmonic(2, 'cos', self.f_nut, self.w3_harm)))

    @property
    def params(self) -> Dict[str, float]:
        """Model parameters by name."""
        return {'k1': self.k1, 'k2': self.k2, 'k3': self.k3, 'xi': self.xi, 'eta': self.eta}

    @property
    def harmonics(self) -> RateHarmonics:
        """Return the terms of the body rate (6): A, B(1 ∓ ξ) at k2 − k3, 2k1 ∓ (k2 − k3)."""
        return self._harmonics

    def quaternion(self, t: ArrayLike) -> FloatArray:
        """Attitude quaternion Λ(t), eq. (3)."""
        (s1, c1), (s2, c2), (s3, c3) = _phases(t, self.k1, self.k2, self.k3)
        return np.stack([
            c1 * c2 - self.xi * s1 * s2,
            self.eta * s1 * c3,
            self.eta * s1 * s3,
            c1 * s2 + self.xi * s1 * c2,
        ], axis=-1)

    def pack(self, dt: float, code: int = KERNEL_PRECESSION) -> PackedModel:
        """
        Pack the constants of the compiled sampler.

        (A, B(1−ξ), B(1+ξ), ω3 harmonic, ξ, η, ω3 constant, then h·sinc(f h/2π) of k2 − k3,
        2k1 − k2 + k3, 2k1 + k2 − k3, 2k1); base frequencies k1, k2, k3.
        """
        freqs = np.array([self.f_spin, self.f_minus, self.f_plus, self.f_nut])
        params = np.concatenate([
            [self.a, self.b * (1.0 - self.xi), self.b * (1.0 + self.xi), self.w3_harm,
             self.xi, self.eta, self.w3_const],
            dt * np.sinc(0.5 * freqs * dt / np.pi)])
        return PackedModel(code, np.array([self.k1, self.k2, self.k3]), params)


_THREE_FREQUENCY_AXES = (2, 0, 1)
"""Vector part of model (2) = vector part of model (3) reordered as (λ3, λ1, λ2)."""


class ThreeFrequencyModel(HarmonicModel):
    """
    The earlier three-frequency model, eq. (2) (Kuznetsov, Oleynik, Demenkov, Plaksiy).

    Its rate and angles come from model (3) with ξ = 0, η = 1 and frequencies (k2, k1, k3),
    body axes relabelled cyclically (docs/model.md, special cases); the quaternion is (2).
    """

    name = 'three_frequency'

    def __init__(self, k1: float, k2: float, k3: float) -> None:
        self.k1 = finite_real('k1', k1)
        self.k2 = finite_real('k2', k2)
        self.k3 = finite_real('k3', k3)
        self._precession = PrecessionModel(self.k2, self.k1, self.k3, 0.0, 1.0)
        self._harmonics = RateHarmonics(tuple(
            Harmonic(_THREE_FREQUENCY_AXES.index(h.axis), h.function, h.frequency, h.amplitude)
            for h in self._precession.harmonics.terms))

    @property
    def params(self) -> Dict[str, float]:
        """Model parameters by name."""
        return {'k1': self.k1, 'k2': self.k2, 'k3': self.k3}

    @property
    def harmonics(self) -> RateHarmonics:
        """Return the terms of (6) under the mapping of (2) onto (3)."""
        return self._harmonics

    def quaternion(self, t: ArrayLike) -> FloatArray:
        """Attitude quaternion Λ(t), eq. (2)."""
        (s1, c1), (s2, c2), (s3, c3) = _phases(t, self.k1, self.k2, self.k3)
        return np.stack([c1 * c2, s1 * c2, s2 * c3, s2 * s3], axis=-1)

    def pack(self, dt: float) -> PackedModel:
        """Model (3)'s sampler at ξ = 0, η = 1, frequencies (k2, k1, k3), axes reordered."""
        return self._precession.pack(dt, KERNEL_THREE_FREQUENCY)


class ConingModel(HarmonicModel):
    """
    Classical coning about body x (docs/model.md, coning; the PSINS form).

    Λ = [cos(α/2), 0, sin(α/2)·cos Ωt, sin(α/2)·sin Ωt], α the half-angle (rad), Ω the coning
    rate (rad/s); ω = [−2Ω sin²(α/2), −Ω sin α sin Ωt, Ω sin α cos Ωt].
    """

    name = 'coning'

    def __init__(self, half_angle: float, coning_rate: float) -> None:
        self.half_angle = finite_real('half_angle', half_angle)
        if not 0.0 < self.half_angle < math.pi:
            raise refuse('half_angle', half_angle, 'must be in (0, pi) rad')
        self.coning_rate = finite_real('coning_rate', coning_rate)
        self.axial_rate = -2.0 * self.coning_rate * math.sin(0.5 * self.half_angle) ** 2
        self.sin_alpha = math.sin(self.half_angle)
        amplitude = self.coning_rate * self.sin_alpha
        self._harmonics = RateHarmonics((
            Harmonic(0, 'const', 0.0, self.axial_rate),
            Harmonic(1, 'sin', self.coning_rate, -amplitude),
            Harmonic(2, 'cos', self.coning_rate, amplitude)))

    @property
    def params(self) -> Dict[str, float]:
        """Model parameters by name."""
        return {'half_angle': self.half_angle, 'coning_rate': self.coning_rate}

    @property
    def harmonics(self) -> RateHarmonics:
        """Return the terms: axial rate −2Ω sin²(α/2), transverse Ω sin α at Ω."""
        return self._harmonics

    def quaternion(self, t: ArrayLike) -> FloatArray:
        """Attitude quaternion Λ(t) of coning."""
        t = _time(t)
        s = math.sin(0.5 * self.half_angle)
        phase = self.coning_rate * t
        return np.stack([np.full_like(t, math.cos(0.5 * self.half_angle)), np.zeros_like(t),
                         s * np.cos(phase), s * np.sin(phase)], axis=-1)

    def pack(self, dt: float) -> PackedModel:
        """(axial rate, Ω sin α·h·sinc(Ωh/2π), cos(α/2), sin(α/2)); base frequency Ω."""
        rate = self.coning_rate
        params = np.array([
            self.axial_rate, rate * self.sin_alpha * dt * float(np.sinc(0.5 * rate * dt / np.pi)),
            math.cos(0.5 * self.half_angle), math.sin(0.5 * self.half_angle)])
        return PackedModel(KERNEL_CONING, np.array([rate]), params)


@dataclass(frozen=True)
class Parameter:
    """One model parameter: default, unit, meaning and the allowed interval."""

    name: str
    default: float
    unit: str
    description: str
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False

    def rule(self) -> str:
        """Return the allowed interval as text, e.g. ``must be in (0, 3.14159] rad``."""
        left = '(' if self.low_open else '['
        right = ')' if self.high_open else ']'
        unit = f' {self.unit}' if self.unit else ''
        return f'must be in {left}{self.low:g}, {self.high:g}{right}{unit}'

    def check(self, value: object) -> float:
        """Return ``value`` as float, or raise ValueError naming the parameter and its rule."""
        number = finite_real(self.name, value)
        too_low = number < self.low or (self.low_open and number == self.low)
        too_high = number > self.high or (self.high_open and number == self.high)
        if too_low or too_high:
            raise refuse(self.name, value, self.rule())
        return number


FREQUENCY_LIMIT = 1e4
"""|k|, |Ω| above this (rad/s) are refused: far beyond any gyro's range."""


def _frequency(name: str, default: float, meaning: str) -> Parameter:
    return Parameter(name, default, 'rad/s', meaning, -FREQUENCY_LIMIT, FREQUENCY_LIMIT)


@dataclass(frozen=True)
class ModelEntry:
    """One registry entry: the class, its parameters (defaults, ranges) and what it is."""

    name: str
    factory: Callable[..., ReferenceModel]
    parameters: Tuple[Parameter, ...]
    description: str

    @property
    def parameter_names(self) -> Tuple[str, ...]:
        """Names of the parameters, in constructor order."""
        return tuple(p.name for p in self.parameters)

    def defaults(self) -> Dict[str, float]:
        """Return the default value of every parameter."""
        return {p.name: p.default for p in self.parameters}


_K = (_frequency('k1', -0.015, 'frequency k1'), _frequency('k2', 0.025, 'frequency k2'),
      _frequency('k3', 0.005, 'frequency k3'))

MODELS: Mapping[str, ModelEntry] = {e.name: e for e in (
    ModelEntry('precession', PrecessionModel, (
        *_K,
        Parameter('xi', 0.6, '', 'ξ of model (3), ξ² + η² = 1', -1.0, 1.0),
        Parameter('eta', 0.8, '', 'η of model (3), ξ² + η² = 1', -1.0, 1.0)),
        'Plaksiy (2013) model (3): precession type, eqs. (3), (6)-(8)'),
    ModelEntry('three_frequency', ThreeFrequencyModel, _K,
               'the earlier three-frequency model (2)'),
    ModelEntry('coning', ConingModel, (
        Parameter('half_angle', 0.01, 'rad', 'coning half-angle α', 0.0, math.pi, low_open=True,
                  high_open=True),
        _frequency('coning_rate', 2.0 * math.pi, 'coning rate Ω')),
        'classical coning about body x'),
)}
"""Model registry: name → entry. Adding a model is one class and one entry here."""

PARAMETERS: Mapping[str, Parameter] = {p.name: p for e in MODELS.values() for p in e.parameters}
"""Every model parameter by name (a name means the same in every model that has it)."""


def model_entry(name: object) -> ModelEntry:
    """Return the registry entry of ``name``, or raise ValueError listing the models."""
    try:
        return MODELS[name]  # type: ignore[index]
    except (KeyError, TypeError):
        raise refuse('model', name, f'must be one of {", ".join(MODELS)}') from None


def model_parameter_names(name: str) -> Tuple[str, ...]:
    """Parameter names of the model called ``name``."""
    return model_entry(name).parameter_names


def make_model(name: str, **params: float) -> ReferenceModel:
    """Build the model called ``name`` from its parameters (all required, no others)."""
    entry = model_entry(name)
    names = entry.parameter_names
    unknown = sorted(set(params) - set(names))
    if unknown:
        raise refuse(unknown[0], params[unknown[0]],
                     f'model {name!r} has no such parameter (its parameters are '
                     f'{", ".join(names)})')
    missing = [key for key in names if key not in params]
    if missing:
        raise ValueError(f'{missing[0]} is missing: model {name!r} needs {", ".join(names)}')
    checked = {p.name: p.check(params[p.name]) for p in entry.parameters}
    return entry.factory(**checked)


def pack(model: ReferenceModel, dt: float) -> Optional[PackedModel]:
    """Return the compiled formula of ``model`` at tact ``dt``, or None when it has none."""
    packer = getattr(model, 'pack', None)
    return packer(dt) if packer is not None else None

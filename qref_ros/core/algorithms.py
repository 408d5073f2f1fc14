"""
Strapdown attitude update algorithms behind one interface, chosen from a registry by name.

Every algorithm turns gyro increments θ_n (rad, eq. (1)) into the attitude after each update,
Λ_m = Λ_{m−1} ∘ ΔΛ_m (Hamilton, scalar first, body to reference; MODEL.md conventions). An
update consumes ``samples_per_update`` increments (its window); some algorithms also use the
sample just before the window (θ_0 = 0 before the first update). From the window's Σθ and a
pair correction c = Σ k_ij θ_i × θ_j (i earlier than j; strapdown-algorithms.md 1.2, 1.3):

- ``first_order``: ΔΛ = [1, θ/2];
- ``second_order``: ΔΛ = [1 − θ²/8, θ/2];
- ``third_order``: eqs. (9), (10) of Plaksiy (2013) after Branets and Shmyglevsky,
  ΔΛ = [1 − θ_n²/8, ½θ_n(1 − θ_n²/24) + (1/24) θ_{n−1} × θ_n];
- ``rotation_vector``: ΔΛ = exp(θ_n/2);
- ``rotation_vector_1p``: φ = θ_n + (1/12) θ_{n−1} × θ_n, ΔΛ = exp(φ/2);
- ``two_sample``: φ = θ1 + θ2 + (2/3) θ1 × θ2;
- ``three_sample`` (Miller): φ = Σθ + (9/20) θ1 × θ3 + (27/40) θ2 × (θ3 − θ1);
- ``four_sample`` (optimal compressed): φ = Σθ + (54/105 θ1 + 92/105 θ2 + 214/105 θ3) × θ4;

the last four with ΔΛ = exp(φ/2). No algorithm renormalises Λ unless ``normalize=True``: the
paper shows no renormalisation, so the default keeps |Λ| drift as part of the result.

Two paths compute the same numbers: ``integrate``/``advance`` (compiled batch, resumable over
chunks) and ``stepper`` (plain Python, one sample at a time, for ROS nodes); tests hold them
equal to rounding.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Dict, List, Mapping, Optional, Protocol, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

KIND_FIRST = 0
KIND_SECOND = 1
KIND_THIRD = 2
KIND_EXP = 3
"""Tact-quaternion forms; the values match qref_ros.core._kernels."""


@dataclass(frozen=True)
class AlgorithmSpec:
    """One registry entry: tact-quaternion form, window and pair coefficients k_ij."""

    kind: int
    samples_per_update: int
    previous: int
    pairs: Tuple[Tuple[int, int, float], ...]
    """(i, j, k_ij) over the buffer [previous samples …, window samples …], i < j."""

    description: str


ALGORITHMS: Mapping[str, AlgorithmSpec] = {
    'first_order': AlgorithmSpec(KIND_FIRST, 1, 0, (), 'ΔΛ = [1, θ/2]'),
    'second_order': AlgorithmSpec(KIND_SECOND, 1, 0, (), 'ΔΛ = [1 − θ²/8, θ/2]'),
    'third_order': AlgorithmSpec(KIND_THIRD, 1, 1, ((0, 1, 1.0 / 12.0),),
                                 'eqs. (9), (10), Branets and Shmyglevsky'),
    'rotation_vector': AlgorithmSpec(KIND_EXP, 1, 0, (), 'ΔΛ = exp(θ/2)'),
    'rotation_vector_1p': AlgorithmSpec(KIND_EXP, 1, 1, ((0, 1, 1.0 / 12.0),),
                                        'φ = θ_n + θ_{n−1} × θ_n / 12, exp(φ/2)'),
    'two_sample': AlgorithmSpec(KIND_EXP, 2, 0, ((0, 1, 2.0 / 3.0),),
                                'φ = Σθ + (2/3) θ1 × θ2, exp(φ/2)'),
    'three_sample': AlgorithmSpec(
        KIND_EXP, 3, 0, ((0, 2, 9.0 / 20.0), (1, 2, 27.0 / 40.0), (0, 1, 27.0 / 40.0)),
        'Miller: φ = Σθ + (9/20) θ1 × θ3 + (27/40) θ2 × (θ3 − θ1), exp(φ/2)'),
    'four_sample': AlgorithmSpec(
        KIND_EXP, 4, 0,
        ((0, 3, 54.0 / 105.0), (1, 3, 92.0 / 105.0), (2, 3, 214.0 / 105.0)),
        'φ = Σθ + (54/105 θ1 + 92/105 θ2 + 214/105 θ3) × θ4, exp(φ/2)'),
}
"""Algorithm registry: name → specification. The third-order (10) coning term (1/24) θ_{n−1}
× θ_n is stored as k = 1/12 on ½(θ(1 − θ²/24) + c)."""

OPTIONS: Tuple[str, ...] = ('normalize',)
"""Options every algorithm accepts."""


@dataclass
class IntegratorState:
    """Resumable state of the batch path: attitude, previous samples, partial window."""

    quaternion: FloatArray
    """Λ after the last completed update, (4,)."""

    history: FloatArray
    """(previous + samples_per_update, 3): the samples before the window, then the window."""

    pending: int = 0
    """Samples of the current window already received."""

    updates: int = 0
    """Updates completed so far."""


class Stepper(Protocol):
    """Per-sample path: one increment in, a quaternion out when an update completes."""

    def push(self, increment: ArrayLike) -> Optional[FloatArray]:
        """Take one increment θ_n (3,), rad; return Λ (4,) if an update completed."""

    def reset(self, q0: ArrayLike) -> None:
        """Start again from attitude ``q0`` with no history (θ_0 = 0)."""


class AttitudeAlgorithm(Protocol):
    """What every attitude algorithm provides."""

    name: str
    samples_per_update: int
    normalize: bool

    def integrate(self, increments: ArrayLike, q0: ArrayLike) -> FloatArray:
        """Attitude after each update from ``q0``, (n // samples_per_update, 4)."""

    def start(self, q0: ArrayLike) -> IntegratorState:
        """Return a fresh resumable state at ``q0``."""

    def advance(self, state: IntegratorState, increments: ArrayLike,
                out: Optional[FloatArray] = None) -> FloatArray:
        """Continue ``state`` over ``increments``; attitude after each completed update."""

    def stepper(self, q0: ArrayLike) -> Stepper:
        """Return a plain-Python per-sample integrator starting at ``q0``."""


def _quaternion(q0: ArrayLike) -> FloatArray:
    q = np.array(q0, dtype=float).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f'q0 = {q0!r} is not allowed: must be 4 finite numbers '
                         '(scalar first)')
    return q


def _increments(increments: ArrayLike) -> FloatArray:
    x = np.ascontiguousarray(increments, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f'increments of shape {x.shape} are not allowed: must be (n, 3) rad')
    return x


_NO_K = np.zeros(1)
_NO_TABLE = np.zeros((1, 1, 2))
_NO_HALF = np.zeros((1, 2))
_NO_ANCHOR = np.zeros((1, 2))
_NO_REFS = np.zeros((0, 4))
_NO_LINE = np.zeros((2, 3))
_NO_SUMS = np.zeros(10)
_NO_PHI = np.zeros((0, 3))
"""Unused engine arguments of the increments-only path."""


class CoefficientAlgorithm:
    """An algorithm of the registry: Σθ and pair coefficients, then one tact quaternion."""

    def __init__(self, name: str, spec: AlgorithmSpec, normalize: bool = False) -> None:
        self.name = name
        self.spec = spec
        self.samples_per_update = spec.samples_per_update
        self.normalize = normalize
        size = spec.previous + spec.samples_per_update
        self._coef = np.zeros((size, size))
        for i, j, k in spec.pairs:
            self._coef[i, j] += k

    def __repr__(self) -> str:
        return f'make_algorithm({self.name!r}, normalize={self.normalize!r})'

    def start(self, q0: ArrayLike) -> IntegratorState:
        """Return a fresh resumable state at ``q0``: no previous samples (θ_0 = 0)."""
        size = self.spec.previous + self.samples_per_update
        return IntegratorState(_quaternion(q0), np.zeros((size, 3)))

    def integrate(self, increments: ArrayLike, q0: ArrayLike) -> FloatArray:
        """
        Attitude after each update from ``q0``, shape (n // samples_per_update, 4).

        Trailing samples that do not fill a window are ignored; use ``start``/``advance`` to
        keep them for the next chunk.
        """
        return self.advance(self.start(q0), increments)

    def advance(self, state: IntegratorState, increments: ArrayLike,
                out: Optional[FloatArray] = None) -> FloatArray:
        """
        Continue ``state`` over ``increments`` (n, 3); attitude after each completed update.

        ``state`` is updated in place, so chunked calls give the unchunked result bit for bit.
        ``out``, if given, is a C-contiguous float array of the result's shape to fill.
        """
        from qref_ros.core import _kernels

        x = _increments(increments)
        spec = self.spec
        shape = ((state.pending + x.shape[0]) // spec.samples_per_update, 4)
        if out is None:
            out = np.empty(shape)
        elif out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f'out of shape {out.shape} is not allowed: must be a C-contiguous '
                             f'float64 array of shape {shape}')
        count, state.pending, _ = _kernels.engine(
            _kernels.SOURCE_ARRAY, 0, x.shape[0], 0.0, _NO_K, _NO_K, _NO_TABLE, _NO_HALF,
            _NO_ANCHOR, x, _NO_REFS, spec.kind, spec.samples_per_update, spec.previous,
            self._coef, self.normalize, state.quaternion, state.history, state.pending,
            _kernels.MODE_QUATERNIONS, 0, state.updates, 0.0, 0.0, _NO_LINE, _NO_SUMS, out,
            _NO_REFS, _NO_PHI)
        state.updates += count
        return out

    def stepper(self, q0: ArrayLike) -> PythonStepper:
        """Return a plain-Python per-sample integrator starting at ``q0``."""
        return PythonStepper(self, q0)


@dataclass
class PythonStepper:
    """Per-sample path in plain Python floats: the same arithmetic as the batch kernel."""

    algorithm: CoefficientAlgorithm
    q0: ArrayLike
    _q: List[float] = field(init=False)
    _hist: List[List[float]] = field(init=False)
    _pending: int = field(init=False)

    def __post_init__(self) -> None:
        spec = self.algorithm.spec
        size = spec.previous + spec.samples_per_update
        self._pairs = [(i, j, float(self.algorithm._coef[i, j])) for i in range(size)
                       for j in range(i + 1, size) if self.algorithm._coef[i, j] != 0.0]
        self.reset(self.q0)

    def reset(self, q0: ArrayLike) -> None:
        """Start again from attitude ``q0`` with no history (θ_0 = 0)."""
        spec = self.algorithm.spec
        self._q = [float(v) for v in _quaternion(q0)]
        self._hist = [[0.0, 0.0, 0.0] for _ in range(spec.previous + spec.samples_per_update)]
        self._pending = 0

    @property
    def quaternion(self) -> FloatArray:
        """Λ after the last completed update."""
        return np.array(self._q)

    def push(self, increment: ArrayLike) -> Optional[FloatArray]:
        """Take one increment θ_n (3,), rad; return Λ (4,) if an update completed."""
        spec = self.algorithm.spec
        ix, iy, iz = (float(v) for v in increment)
        hist = self._hist
        hist[spec.previous + self._pending] = [ix, iy, iz]
        self._pending += 1
        if self._pending < spec.samples_per_update:
            return None
        self._pending = 0
        sx = sy = sz = 0.0
        for j in range(spec.previous, len(hist)):
            sx += hist[j][0]
            sy += hist[j][1]
            sz += hist[j][2]
        cx = cy = cz = 0.0
        for i, j, k in self._pairs:
            ax, ay, az = hist[i]
            bx, by, bz = hist[j]
            cx += k * (ay * bz - az * by)
            cy += k * (az * bx - ax * bz)
            cz += k * (ax * by - ay * bx)
        if spec.previous:
            hist[:spec.previous] = [list(v) for v in hist[len(hist) - spec.previous:]]
        d0, d1, d2, d3 = _TACT[spec.kind](sx, sy, sz, cx, cy, cz)
        q0, q1, q2, q3 = self._q
        r0 = q0 * d0 - q1 * d1 - q2 * d2 - q3 * d3
        r1 = q0 * d1 + q1 * d0 + q2 * d3 - q3 * d2
        r2 = q0 * d2 - q1 * d3 + q2 * d0 + q3 * d1
        r3 = q0 * d3 + q1 * d2 - q2 * d1 + q3 * d0
        if self.algorithm.normalize:
            nrm = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
            r0, r1, r2, r3 = r0 / nrm, r1 / nrm, r2 / nrm, r3 / nrm
        self._q = [r0, r1, r2, r3]
        return np.array(self._q)


Tact = Tuple[float, float, float, float]


def _first(sx: float, sy: float, sz: float, cx: float, cy: float, cz: float) -> Tact:
    return 1.0, 0.5 * sx, 0.5 * sy, 0.5 * sz


def _second(sx: float, sy: float, sz: float, cx: float, cy: float, cz: float) -> Tact:
    s2 = sx * sx + sy * sy + sz * sz
    return 1.0 - s2 / 8.0, 0.5 * sx, 0.5 * sy, 0.5 * sz


def _third(sx: float, sy: float, sz: float, cx: float, cy: float, cz: float) -> Tact:
    """Eqs. (9), (10)."""
    s2 = sx * sx + sy * sy + sz * sz
    f = 1.0 - s2 / 24.0
    return 1.0 - s2 / 8.0, 0.5 * (sx * f + cx), 0.5 * (sy * f + cy), 0.5 * (sz * f + cz)


def _exp(sx: float, sy: float, sz: float, cx: float, cy: float, cz: float) -> Tact:
    """exp(φ/2), φ = Σθ + c."""
    px, py, pz = sx + cx, sy + cy, sz + cz
    angle = math.sqrt(px * px + py * py + pz * pz)
    r = math.sin(0.5 * angle) / angle if angle > 0.0 else 0.5
    return math.cos(0.5 * angle), r * px, r * py, r * pz


_TACT = {KIND_FIRST: _first, KIND_SECOND: _second, KIND_THIRD: _third, KIND_EXP: _exp}
"""Tact-quaternion form → plain-Python implementation (same arithmetic as the kernel)."""


def algorithm_names() -> Tuple[str, ...]:
    """Names of the registry's algorithms."""
    return tuple(ALGORITHMS)


def make_algorithm(name: str, **options: object) -> CoefficientAlgorithm:
    """Build the algorithm called ``name``; options: ``normalize`` (bool, default False)."""
    try:
        spec = ALGORITHMS[name]
    except (KeyError, TypeError):
        raise ValueError(f'algorithm = {name!r} is not allowed: must be one of '
                         f'{", ".join(ALGORITHMS)}') from None
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise ValueError(f'{unknown[0]} = {options[unknown[0]]!r} is not allowed for algorithm '
                         f'{name!r}: its options are {", ".join(OPTIONS)}')
    normalize = options.get('normalize', False)
    if not isinstance(normalize, (bool, np.bool_)):
        raise ValueError(f'normalize = {normalize!r} is not allowed: must be True or False')
    return CoefficientAlgorithm(name, spec, bool(normalize))


def describe() -> Dict[str, str]:
    """Name → one-line formula of every registry algorithm."""
    return {name: spec.description for name, spec in ALGORITHMS.items()}

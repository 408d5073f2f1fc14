"""
Strapdown attitude update algorithms behind one interface, chosen from a registry by name.

Every algorithm turns gyro increments θ_n (rad, eq. (1)) into the attitude after each update,
Λ_m = Λ_{m−1} ∘ ΔΛ_m (Hamilton, scalar first, body to reference; docs/conventions.md). An
update consumes ``samples_per_update`` increments (its window); some algorithms also use the
sample just before the window (θ_0 = 0 before the first update). From the window's Σθ and a
pair correction c = Σ k_ij θ_i × θ_j (i earlier than j; docs/model.md, algorithms):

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

The batch path ``integrate``/``advance`` is compiled (qref_ros.core._kernels) and resumable
over chunks bit for bit; ``reference_integrate`` is its numpy twin, which tests hold equal
to rounding. Adding an algorithm is one ``AlgorithmSpec`` entry in ``ALGORITHMS``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Mapping, Optional, Protocol, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import Refusal, refuse
from qref_ros.core import quaternion as quat
from qref_ros.core.codes import KIND_EXP, KIND_FIRST, KIND_SECOND, KIND_THIRD

FloatArray = NDArray[np.float64]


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

DEFAULT_ALGORITHM = 'third_order'
OPTIONS: Dict[str, object] = {'normalize': False}
"""Options every algorithm accepts, with their defaults."""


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


def check_quaternion(name: str, q: ArrayLike) -> FloatArray:
    """Return ``q`` as 4 finite floats (scalar first), or raise ValueError naming it."""
    value = np.array(q, dtype=float).reshape(-1)
    if value.shape != (4,) or not np.all(np.isfinite(value)):
        raise refuse(name, np.asarray(q).tolist(), 'must be 4 finite numbers (scalar first)')
    return value


def _increments(increments: ArrayLike) -> FloatArray:
    x = np.ascontiguousarray(increments, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f'increments of shape {x.shape} are not allowed: must be (n, 3) rad')
    return x


class CoefficientAlgorithm:
    """An algorithm of the registry: Σθ and pair coefficients, then one tact quaternion."""

    def __init__(self, name: str, spec: AlgorithmSpec, normalize: bool = False) -> None:
        self.name = name
        self.spec = spec
        self.samples_per_update = spec.samples_per_update
        self.normalize = normalize
        size = spec.previous + spec.samples_per_update
        self.coefficients = np.zeros((size, size))
        """k_ij over the buffer [previous samples …, window samples …]."""
        for i, j, k in spec.pairs:
            self.coefficients[i, j] += k
        self.kernel_args = (spec.kind, spec.samples_per_update, spec.previous,
                            self.coefficients, bool(normalize))
        """The ``alg`` argument group of the compiled kernels."""

    def __repr__(self) -> str:
        return f'make_algorithm({self.name!r}, normalize={self.normalize!r})'

    def start(self, q0: ArrayLike) -> IntegratorState:
        """Return a fresh resumable state at ``q0``: no previous samples (θ_0 = 0)."""
        size = self.spec.previous + self.samples_per_update
        return IntegratorState(check_quaternion('q0', q0), np.zeros((size, 3)))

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
        shape = ((state.pending + x.shape[0]) // self.samples_per_update, 4)
        if out is None:
            out = np.empty(shape)
        elif out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise Refusal(f'out of shape {out.shape}',
                          rule=f'must be a C-contiguous float64 array of shape {shape}')
        count, state.pending = _kernels.advance(self.kernel_args, state.quaternion,
                                                state.history, state.pending, x, out)
        state.updates += count
        return out


def tact_quaternions(kind: int, total: ArrayLike, correction: ArrayLike) -> FloatArray:
    """ΔΛ (m, 4) from Σθ (m, 3) and the pair correction c (m, 3), each form of the registry."""
    s = np.asarray(total, dtype=float)
    c = np.asarray(correction, dtype=float)
    s2 = s[:, 0] * s[:, 0] + s[:, 1] * s[:, 1] + s[:, 2] * s[:, 2]
    ones = np.ones(s.shape[0])
    if kind == KIND_FIRST:
        return np.column_stack([ones, 0.5 * s])
    if kind == KIND_SECOND:
        return np.column_stack([1.0 - s2 / 8.0, 0.5 * s])
    if kind == KIND_THIRD:  # eqs. (9), (10)
        return np.column_stack([1.0 - s2 / 8.0, 0.5 * (s * (1.0 - s2 / 24.0)[:, None] + c)])
    return quat.from_rotation_vector(s + c)


def reference_integrate(algorithm: CoefficientAlgorithm, increments: ArrayLike,
                        q0: ArrayLike) -> FloatArray:
    """
    Integrate as ``integrate`` does, in numpy: its twin (windows, Σθ, c, then Λ_m ∘ ΔΛ_m).

    Slow (one Python step per update); for tests of the compiled recursion.
    """
    spec = algorithm.spec
    x = _increments(increments)
    n_window, n_prev = spec.samples_per_update, spec.previous
    updates = x.shape[0] // n_window
    padded = np.vstack([np.zeros((n_prev, 3)), x[:updates * n_window]])
    rows = np.arange(updates)[:, None] * n_window + np.arange(n_prev + n_window)[None, :]
    buffer = padded[rows]
    total = np.zeros((updates, 3))
    for b in range(n_prev, n_prev + n_window):
        total = total + buffer[:, b]
    correction = np.zeros((updates, 3))
    for i, j, _ in sorted(spec.pairs):
        correction = correction + algorithm.coefficients[i, j] * np.cross(buffer[:, i],
                                                                          buffer[:, j])
    tact = tact_quaternions(spec.kind, total, correction)
    out = np.empty((updates, 4))
    q = check_quaternion('q0', q0)
    for m in range(updates):
        q = quat.multiply(q, tact[m])
        if algorithm.normalize:
            q = quat.normalize(q)
        out[m] = q
    return out


def algorithm_names() -> Tuple[str, ...]:
    """Names of the registry's algorithms."""
    return tuple(ALGORITHMS)


def make_algorithm(name: str, **options: object) -> CoefficientAlgorithm:
    """Build the algorithm called ``name``; options: ``normalize`` (bool, default False)."""
    try:
        spec = ALGORITHMS[name]
    except (KeyError, TypeError):
        raise refuse('algorithm', name, f'must be one of {", ".join(ALGORITHMS)}') from None
    unknown = sorted(set(options) - set(OPTIONS))
    if unknown:
        raise refuse(unknown[0], options[unknown[0]],
                     f'algorithm {name!r} has no such option (its options are '
                     f'{", ".join(OPTIONS)})')
    normalize = options.get('normalize', False)
    if not isinstance(normalize, (bool, np.bool_)):
        raise refuse('normalize', normalize, 'must be true or false')
    return CoefficientAlgorithm(name, spec, bool(normalize))

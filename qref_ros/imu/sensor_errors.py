"""
Seeded IMU errors on an exact truth: gyroscope, accelerometer and magnetometer.

The terms, their exact discrete formulas, units, order of application, seeding and the
streaming contract are described in docs/imu-errors.md; this module implements them. Pure
numpy except the per-tact loop (qref_ros.imu._kernels, numba, with a numpy twin). The
configuration (keys, units, checks) is qref_ros.imu.error_config, whose names are also
importable from here.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import math
import numbers
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import Refusal, refuse
from qref_ros.core import quaternion as quat
from qref_ros.imu.error_config import (  # noqa: F401  (the configuration, importable from here)
    _number, Axes, AXES_KEYS, check_value, checked_term, FLAG_KEYS, ImuErrorConfig,
    NONNEGATIVE_KEYS, SCALAR_KEYS, sensor_keys, SENSORS, SensorTermConfig, term_from_mapping,
    unit_of, VECTOR_KEYS)

FloatArray = NDArray[np.float64]

TERMS = ('turn_on_bias', 'white_noise', 'random_walk', 'gauss_markov', 'turn_on_matrix')
"""Random terms, in the order of their SeedSequence spawn key: stream (sensor, term)."""

CHUNK_TACTS = 8192
"""Tacts corrupted per kernel call (the normals of a chunk are held in memory)."""
COMPILED_DRAW_TACTS = 256
"""From this many tacts a chunk's normals are drawn by numba (a fixed cost to hand it a
Generator, then cheaper normals) rather than by numpy: the same numbers either way."""
TOLERANCE_KEYS = ('scale_factor_sigma', 'misalignment_sigma', 'non_orthogonality_sigma')
"""The terms of the matrix drawn once per run (``tolerance_matrix``)."""


@dataclass
class ChannelState:
    """Where one sensor's error stream stands after its last tact."""

    last_index: int
    """Tact index of the last row corrupted (0 at start: the next row is tact 1)."""
    turn_on_bias: FloatArray
    """b₀ = bias + turn_on_bias_sigma·z, drawn once, sensor unit (3,)."""
    walk_bias: FloatArray
    """Random-walk bias at the end of the last tact (3,)."""
    markov_bias: FloatArray
    """Gauss–Markov bias at the end of the last tact (3,)."""
    remainder: FloatArray
    """Quantisation remainder carried to the next tact, row unit (rad for the gyro) (3,)."""
    white: np.random.Generator
    walk: np.random.Generator
    markov: np.random.Generator


@dataclass
class SensorErrorState:
    """Resumable state of a run: copy it (``copy()``) to fork, keep it to continue."""

    gyroscope: ChannelState
    accelerometer: ChannelState
    magnetometer: ChannelState
    dt: Optional[float] = None
    """Tact of the run, s, fixed by the first batch."""

    @property
    def last_index(self) -> int:
        """Tact index of the last row corrupted (the gyroscope's)."""
        return self.gyroscope.last_index

    def copy(self) -> SensorErrorState:
        """Independent deep copy: generators, biases and remainders included."""
        return copy.deepcopy(self)


@dataclass(frozen=True)
class CorruptedGyro:
    """What the gyroscope publishes for a batch."""

    increment: FloatArray
    """Δθ̃_n, rad, (k, 3)."""
    rate: FloatArray
    """Δθ̃_n / Δt, rad/s, (k, 3)."""


@dataclass(frozen=True)
class CorruptedImu:
    """What the IMU publishes for a batch: gyro, accelerometer and magnetometer."""

    increment: FloatArray
    """Δθ̃_n, rad, (k, 3)."""
    rate: FloatArray
    """Δθ̃_n / Δt, rad/s, (k, 3)."""
    specific_force: FloatArray
    """f̃_n, m/s² in body axes, (k, 3)."""
    magnetic_field: FloatArray
    """B̃_n, T in body axes, (k, 3)."""


def _kernels() -> Any:
    """
    Return the compiled kernels module, imported when first needed.

    numba loads only when an error model runs: the ideal emulator node, which declares the
    error parameters from this module, stays free of it.
    """
    from qref_ros.imu import _kernels as _sensor_kernels

    return _sensor_kernels


def body_magnetic_field(truth: ArrayLike, field_reference: ArrayLike) -> FloatArray:
    """
    Reference-frame field seen in the body: Λ̃ ∘ B ∘ Λ (Λ maps body to reference).

    The same bytes as ``quat.rotate(quat.conjugate(truth), B)``, the specific force's rule
    (qref_ros/core/ideal_imu.py), computed in one compiled loop.
    """
    kernels = _kernels()
    q = np.ascontiguousarray(truth, dtype=float)
    field_reference = np.ascontiguousarray(field_reference, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4 or field_reference.shape != (3,):
        return quat.rotate(quat.conjugate(q), field_reference)
    return kernels.into_body_compiled(q, field_reference, np.empty((len(q), 3)))


def gauss_markov_integral_coefficients(dt: float, correlation_time: float,
                                       sigma: float) -> Tuple[float, float, float, float,
                                                              float]:
    """
    Exact discretisation of a first-order Gauss–Markov bias β and its integral over a tact.

    With φ = e^{−x}, x = Δt/T: β_k = φ β_{k−1} + ε_β and ∫β = T(1 − φ) β_{k−1} + ε_I, where
    Var ε_β = σ²(1 − φ²), Var ε_I = σ²T²(2x − 3 + 4φ − φ²), Cov = σ²T(1 − φ)². Drawn as
    ε_β = a z₁, ε_I = b z₁ + c z₂ (Cholesky). Returns (φ, T(1 − φ), a, b, c). For x ≪ 1 the
    bracket 2x − 3 + 4φ − φ² is summed as its series Σ_{n≥3} (−1)ⁿ(4 − 2ⁿ)xⁿ/n!, and the
    coefficients tend to those of a random walk of density σ√(2/T) (docs/imu-errors.md).
    """
    x = dt / correlation_time
    one_minus_phi = -math.expm1(-x)
    phi = math.exp(-x)
    if x < 0.5:
        bracket = 0.0
        term_factor = 1.0
        for n in range(1, 40):
            term_factor *= x / n
            if n >= 3:
                bracket += (-1) ** n * (4.0 - 2.0 ** n) * term_factor
    else:
        bracket = 2.0 * x - 3.0 + 4.0 * phi - phi * phi
    var_beta = sigma * sigma * one_minus_phi * (2.0 - one_minus_phi)
    covariance = sigma * sigma * correlation_time * one_minus_phi ** 2
    a = math.sqrt(var_beta)
    b = covariance / a
    # Var ε_I − Cov²/Var ε_β, with Cov²/Var ε_β = σ²T²(1 − φ)³/(2 − (1 − φ)).
    conditional = sigma * sigma * correlation_time ** 2 * (
        bracket - one_minus_phi ** 3 / (2.0 - one_minus_phi))
    c = math.sqrt(max(conditional, 0.0))
    return phi, correlation_time * one_minus_phi, a, b, c


def tolerance_matrix(scale_factor: ArrayLike, angles: ArrayLike,
                     non_orthogonality: ArrayLike) -> FloatArray:
    """
    Distortion of the axes drawn once per run: R · O · S, as rwth-irt's IMU-Simulator builds it.

    S = diag(1 + s) (scale-factor errors s, per axis); O = [[1, −n₀, n₁], [n₂, 1, −n₃],
    [−n₄, n₅, 1]] (non-orthogonality angles n, rad); R = R_x(α) R_y(β) R_z(γ) (the rigid
    misalignment, angles (α, β, γ), rad): its ``calcScaleFactorModel`` and
    ``calcMisalignmentModel`` (src/imu_simulator.cpp) applied in that order.
    """
    s = np.asarray(scale_factor, dtype=float)
    a = np.asarray(angles, dtype=float)
    n = np.asarray(non_orthogonality, dtype=float)
    cx, sx, cy, sy, cz, sz = (np.cos(a[0]), np.sin(a[0]), np.cos(a[1]), np.sin(a[1]),
                              np.cos(a[2]), np.sin(a[2]))
    rotation = (np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
                @ np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
                @ np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]]))
    skew = np.array([[1.0, -n[0], n[1]], [n[2], 1.0, -n[3]], [-n[4], n[5], 1.0]])
    return rotation @ skew @ np.diag(1.0 + s)


def _factor(value: Axes) -> Any:
    """Return a term as a multiplier of three draws: the number itself, or the per-axis array."""
    return np.array(value, dtype=float) if isinstance(value, tuple) else value


@dataclass(frozen=True)
class _Channel:
    """One sensor's terms turned into kernel inputs (for one Δt)."""

    sensor: str
    term: SensorTermConfig
    samples: bool
    """Rows are samples (accelerometer, magnetometer) rather than increments (gyroscope)."""
    carry: bool
    """Quantise with the remainder carried (else round each sample)."""
    matrix: FloatArray
    """M of (I + M) as applied: the configured one, composed with the run's drawn one."""

    def inputs(self, dt: float) -> Tuple[FloatArray, NDArray[np.int64], FloatArray, FloatArray]:
        """Coefficients (per axis), flags, M and G for the kernels of _sensor_kernels."""
        kernels = _kernels()
        term = self.term
        scale = 1.0 if self.samples else dt
        c = np.zeros((kernels.COEFFICIENTS, 3))
        f = np.zeros(kernels.FLAGS, dtype=np.int64)
        c[kernels.C_DT] = dt
        c[kernels.C_SCALE] = scale
        f[kernels.F_BIAS] = term.on('turn_on_bias_sigma') or any(b != 0.0 for b in term.bias)
        f[kernels.F_MATRIX] = bool(np.any(self.matrix != 0.0))
        g_matrix = np.array(term.g_sensitivity, dtype=float).reshape(3, 3)
        f[kernels.F_G] = bool(np.any(g_matrix != 0.0))
        f[kernels.F_WHITE] = term.on('noise_density')
        f[kernels.F_WALK] = term.on('random_walk')
        f[kernels.F_MARKOV] = term.on('bias_stability')
        f[kernels.F_RAMP] = term.on('rate_ramp')
        f[kernels.F_LIMIT] = term.on('measurement_range')
        f[kernels.F_QUANTUM] = term.on('resolution')
        values = {key: term.axes(key).tolist() for key in (
            'noise_density', 'random_walk', 'bias_stability', 'bias_correlation_time',
            'rate_ramp', 'measurement_range', 'resolution')}
        for i in range(3):
            density, walk = values['noise_density'][i], values['random_walk'][i]
            c[kernels.C_WHITE, i] = density * math.sqrt(dt)
            c[kernels.C_WALK_STEP, i] = walk * math.sqrt(dt)
            c[kernels.C_WALK_1, i] = walk * dt ** 1.5 / 2.0
            c[kernels.C_WALK_2, i] = walk * dt ** 1.5 / math.sqrt(12.0)
            sigma = values['bias_stability'][i]
            if sigma > 0.0:
                (c[kernels.C_MARKOV_PHI, i], c[kernels.C_MARKOV_MEAN, i],
                 c[kernels.C_MARKOV_STEP, i], c[kernels.C_MARKOV_1, i],
                 c[kernels.C_MARKOV_2, i]) = gauss_markov_integral_coefficients(
                    dt, values['bias_correlation_time'][i], sigma)
            c[kernels.C_RAMP, i] = values['rate_ramp'][i]
            limit = values['measurement_range'][i]
            c[kernels.C_LIMIT, i] = limit * scale if limit > 0.0 else math.inf
            c[kernels.C_QUANTUM, i] = values['resolution'][i] * scale
        f[kernels.F_CARRY] = int(self.carry)
        f[kernels.F_SAMPLES] = int(self.samples)
        return c, f, self.matrix, g_matrix

    def variance(self, dt: float) -> FloatArray:
        """
        Per-sample variance of the output value's white part, per axis: N²/Δt + quantisation.

        Quantisation with the remainder carried adds q_v²/6 (the error of a value is the
        difference of two remainders, each of variance q_v²/12, q_v the value's quantum);
        plain rounding adds q_v²/12.
        """
        term = self.term
        white = term.axes('noise_density') ** 2 / dt
        quantum = term.axes('resolution') ** 2 / (6.0 if self.carry else 12.0)
        return white + quantum


class SensorErrorModel:
    """
    The IMU error model of an ``ImuErrorConfig``, applied batch after batch.

    ``start()`` gives the state at tact 0; ``apply(state, first_index, …)`` corrupts tacts
    first_index … first_index + k − 1, which must follow the state's last tact, and advances
    the state. The draws of a tact do not depend on how the run is cut into batches.
    """

    def __init__(self, config: ImuErrorConfig, compiled: bool = True) -> None:
        """Model of ``config``; ``compiled=False`` runs the numpy twin (same bytes, slower)."""
        if not isinstance(config, ImuErrorConfig):
            raise refuse('config', config, 'must be an ImuErrorConfig')
        self.config = config
        self._compiled = bool(compiled)
        kernels = _kernels()
        self._corrupt_rows: Callable[..., FloatArray] = (
            kernels.corrupt_compiled if compiled else kernels.corrupt_numpy)
        self._channels = {
            sensor: _Channel(sensor, getattr(config, sensor), samples=sensor != 'gyroscope',
                             carry=(sensor != 'magnetometer'
                                    and not getattr(config, sensor).round_each_sample),
                             matrix=self._matrix(sensor))
            for sensor in SENSORS}
        self._field = np.array(config.magnetic_field, dtype=float)
        self._ideal = {sensor: getattr(config, sensor).is_ideal for sensor in SENSORS}
        self._inputs: Dict[Tuple[str, float], Tuple[Any, ...]] = {}
        """Kernel inputs per (sensor, Δt), computed once."""

    def _matrix(self, sensor: str) -> FloatArray:
        """
        Return M as applied: (I + M)·D − I, D the ``tolerance_matrix`` of the run's draws.

        M alone when no tolerance is set.

        Twelve normals of stream (sensor, turn_on_matrix), drawn once: s (x, y, z), the
        rotation angles (x, y, z), the six non-orthogonality angles, each times its σ.
        """
        term: SensorTermConfig = getattr(self.config, sensor)
        matrix = np.array(term.scale_misalignment, dtype=float).reshape(3, 3)
        if not any(term.on(key) for key in TOLERANCE_KEYS):
            return matrix
        seed = self.streams(sensor)['turn_on_matrix']
        z = np.random.Generator(np.random.PCG64(seed)).standard_normal(12)
        drawn = tolerance_matrix(term.axes('scale_factor_sigma') * z[:3],
                                 term.axes('misalignment_sigma') * z[3:6],
                                 term.axes('non_orthogonality_sigma') * z[6:])
        return (np.eye(3) + matrix) @ drawn - np.eye(3)

    @classmethod
    def from_config(cls, config: ImuErrorConfig) -> SensorErrorModel:
        """Return the model of ``config``."""
        return cls(config)

    @property
    def is_ideal(self) -> bool:
        """Tell whether every term is zero: ``apply`` then returns its inputs bit for bit."""
        return self.config.is_ideal

    def streams(self, sensor: str) -> Dict[str, np.random.SeedSequence]:
        """Return the SeedSequence of each term of ``sensor``: spawn key (sensor, term)."""
        s = SENSORS.index(sensor)
        return {term: np.random.SeedSequence(self.config.seed, spawn_key=(s, t))
                for t, term in enumerate(TERMS)}

    def start(self) -> SensorErrorState:
        """Fresh state at tact 0, deterministic from the seed."""
        return SensorErrorState(**{sensor: self._start_channel(sensor) for sensor in SENSORS})

    def _start_channel(self, sensor: str) -> ChannelState:
        term = self._channels[sensor].term
        seeds = self.streams(sensor)

        def generator(name: str) -> np.random.Generator:
            return np.random.Generator(np.random.PCG64(seeds[name]))

        turn_on = np.array(term.bias, dtype=float)
        drawn = np.zeros(3)
        if term.on('turn_on_bias_sigma'):
            drawn = _factor(term.turn_on_bias_sigma) * generator(
                'turn_on_bias').standard_normal(3)
        markov = generator('gauss_markov')
        markov_bias = np.zeros(3)
        start = term.gauss_markov_start
        if term.on('bias_stability'):
            stationary = _factor(term.bias_stability) * markov.standard_normal(3)
            if start == 'stationary':
                markov_bias = stationary
            elif start == 'turn_on':  # the drawn bias decays as part of the Gauss–Markov bias
                decays = term.axes('bias_stability') > 0.0
                markov_bias = np.where(decays, drawn, 0.0)
                drawn = np.where(decays, 0.0, drawn)
        if term.on('turn_on_bias_sigma'):
            turn_on = turn_on + drawn
        return ChannelState(last_index=0, turn_on_bias=turn_on, walk_bias=np.zeros(3),
                            markov_bias=markov_bias, remainder=np.zeros(3),
                            white=generator('white_noise'), walk=generator('random_walk'),
                            markov=markov)

    def rate_covariance(self, dt: float) -> FloatArray:
        """Imu angular_velocity covariance (9,), row-major, rad²/s²: N²/Δt + quantisation."""
        return self._covariance('gyroscope', dt)

    def force_covariance(self, dt: float) -> FloatArray:
        """Imu linear_acceleration covariance (9,), row-major, m²/s⁴."""
        return self._covariance('accelerometer', dt)

    def magnetic_covariance(self, dt: float) -> FloatArray:
        """Magnetometer (MagneticField message) covariance (9,), row-major, T²."""
        return self._covariance('magnetometer', dt)

    def _covariance(self, sensor: str, dt: float) -> FloatArray:
        dt = _checked_dt(dt)
        out = np.zeros(9)
        out[[0, 4, 8]] = self._channels[sensor].variance(dt)
        return out

    def apply(self, state: SensorErrorState, first_index: int, dt: float,
              increment: ArrayLike, specific_force: ArrayLike,
              truth: ArrayLike) -> CorruptedImu:
        """
        Corrupt tacts first_index … first_index + k − 1 of every sensor; advance ``state``.

        ``state`` comes from ``start()`` or the previous call (its last tact is
        first_index − 1); ``first_index`` is the tact of row 0 (tact n covers [t_{n−1}, t_n],
        t_n = n·Δt); ``dt`` is Δt in s, the same for the whole run; ``increment`` the exact
        θ*_n (k, 3) rad, ``specific_force`` the exact f at t_n (k, 3) m/s² in body axes,
        ``truth`` the exact Λ(t_n) (k, 4), scalar first. Returns the published values; a
        sensor without errors returns its exact input arrays themselves.
        """
        dt = _checked_dt(dt)
        theta = _rows('increment', increment, 3)
        force = _rows('specific_force', specific_force, 3, len(theta))
        q = _rows('truth', truth, 4, len(theta))
        for sensor in SENSORS:
            _check_next(getattr(state, sensor), sensor, first_index)
        _fix_dt(state, dt)
        gyro = self._corrupt(state, 'gyroscope', first_index, dt, theta, force)
        accel = self._corrupt(state, 'accelerometer', first_index, dt, force, force)
        field_body = body_magnetic_field(q, self._field)
        mag = self._corrupt(state, 'magnetometer', first_index, dt, field_body, force)
        return CorruptedImu(increment=gyro, rate=gyro / dt, specific_force=accel,
                            magnetic_field=mag)

    def apply_gyro(self, state: SensorErrorState, first_index: int, dt: float,
                   increment: ArrayLike,
                   specific_force: Optional[ArrayLike] = None) -> CorruptedGyro:
        """
        Corrupt the gyroscope alone (the drift chain's path); same bytes as ``apply``'s gyro.

        The other sensors' streams stay where they are, so ``apply`` cannot follow on the
        same state. ``specific_force`` is needed only with a g-sensitivity.
        """
        dt = _checked_dt(dt)
        theta = _rows('increment', increment, 3)
        if specific_force is None:
            if any(v != 0.0 for v in self.config.gyroscope.g_sensitivity):
                raise ValueError('specific_force is required: gyroscope.g_sensitivity is set')
            force = theta
        else:
            force = _rows('specific_force', specific_force, 3, len(theta))
        _check_next(state.gyroscope, 'gyroscope', first_index)
        _fix_dt(state, dt)
        gyro = self._corrupt(state, 'gyroscope', first_index, dt, theta, force)
        return CorruptedGyro(increment=gyro, rate=gyro / dt)

    def _corrupt(self, state: SensorErrorState, sensor: str, first_index: int, dt: float,
                 rows: FloatArray, force: FloatArray) -> FloatArray:
        kernels = _kernels()
        channel_state: ChannelState = getattr(state, sensor)
        channel = self._channels[sensor]
        if self._ideal[sensor] or len(rows) == 0:
            channel_state.last_index += len(rows)
            return rows
        key = (sensor, dt)
        if key not in self._inputs:
            self._inputs[key] = channel.inputs(dt)
        c, f, matrix, g_matrix = self._inputs[key]
        out = np.empty_like(rows)
        for lo in range(0, len(rows), CHUNK_TACTS):
            hi = min(lo + CHUNK_TACTS, len(rows))
            draw = (kernels.draw_compiled if self._compiled and hi - lo >= COMPILED_DRAW_TACTS
                    else kernels.draw_numpy)
            white = _normals(draw, channel_state.white, (hi - lo, 3), f[kernels.F_WHITE])
            walk = _normals(draw, channel_state.walk, (hi - lo, 2, 3), f[kernels.F_WALK])
            markov = _normals(draw, channel_state.markov, (hi - lo, 2, 3), f[kernels.F_MARKOV])
            self._corrupt_rows(rows[lo:hi], force[lo:hi], int(first_index) + lo, c, f,
                               channel_state.turn_on_bias, matrix, g_matrix, white, walk, markov,
                               channel_state.walk_bias, channel_state.markov_bias,
                               channel_state.remainder, out[lo:hi])
        channel_state.last_index += len(rows)
        return out


def _normals(draw: Callable[[np.random.Generator, FloatArray], FloatArray],
             generator: np.random.Generator, shape: Tuple[int, ...], used: int) -> FloatArray:
    """Draw one term's unit normals for a chunk, in stream order (empty when it is off)."""
    if not used:
        return np.empty((0,) + shape[1:])
    out = np.empty(shape)
    draw(generator, out.reshape(-1))
    return out


def _checked_dt(dt: Any) -> float:
    value = _number(dt)
    if value is None or value <= 0.0:
        raise refuse('dt', dt, 'must be a finite number > 0 s')
    return value


def _rows(name: str, values: ArrayLike, width: int, count: Optional[int] = None) -> FloatArray:
    array = np.ascontiguousarray(values, dtype=float)
    if array.ndim != 2 or array.shape[1] != width or (count is not None
                                                      and array.shape[0] != count):
        rows = 'k' if count is None else str(count)
        raise Refusal(f'{name} of shape {array.shape}', rule=f'must be ({rows}, {width})')
    return array


def _check_next(channel_state: ChannelState, sensor: str, first_index: int) -> None:
    expected = channel_state.last_index + 1
    if isinstance(first_index, bool) or not isinstance(first_index, numbers.Integral) \
            or int(first_index) != expected:
        raise refuse('first_index', first_index,
                     f'the {sensor} stream is at tact {expected - 1}, so the batch must start at '
                     f'tact {expected} (streams are contiguous)')


def _fix_dt(state: SensorErrorState, dt: float) -> None:
    if state.dt is None:
        state.dt = dt
    elif state.dt != dt:
        raise refuse('dt', dt, f'this run started with dt = {state.dt!r} s')

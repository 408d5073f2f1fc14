"""
Seeded IMU errors on an exact truth: gyroscope, accelerometer and magnetometer.

The terms, their exact discrete formulas, units, order of application, seeding and the
streaming contract are described in docs/imu-errors.md; this module implements them. Pure
numpy except the per-tact loop (qref_ros.imu._kernels, numba, with a numpy twin).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields, replace
import math
import numbers
from typing import Any, Callable, Dict, Mapping, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import Refusal, refuse
from qref_ros.core import quaternion as quat
from qref_ros.core.ideal_imu import DEFAULT_MAGNETIC_FIELD

FloatArray = NDArray[np.float64]

SENSORS = ('gyroscope', 'accelerometer', 'magnetometer')
"""Sensor sections, in the order of their SeedSequence spawn key."""

TERMS = ('turn_on_bias', 'white_noise', 'random_walk', 'gauss_markov')
"""Random terms, in the order of their SeedSequence spawn key: stream (sensor, term)."""

CHUNK_TACTS = 8192
"""Tacts corrupted per kernel call (the normals of a chunk are held in memory)."""
COMPILED_DRAW_TACTS = 256
"""From this many tacts a chunk's normals are drawn by numba (a fixed cost to hand it a
Generator, then cheaper normals) rather than by numpy: the same numbers either way."""


SCALAR_KEYS = ('noise_density', 'random_walk', 'bias_stability', 'bias_correlation_time',
               'turn_on_bias_sigma', 'rate_ramp', 'measurement_range', 'resolution')
NONNEGATIVE_KEYS = frozenset(SCALAR_KEYS) - {'rate_ramp'}
VECTOR_KEYS = {'bias': 3, 'scale_misalignment': 9, 'g_sensitivity': 9}
"""List-valued keys and their lengths (matrices row-major)."""

_UNITS = {
    'gyroscope': {
        'noise_density': 'rad/s/√Hz', 'random_walk': 'rad/s²/√Hz', 'bias_stability': 'rad/s',
        'bias_correlation_time': 's', 'turn_on_bias_sigma': 'rad/s', 'bias': 'rad/s',
        'rate_ramp': 'rad/s²', 'scale_misalignment': 'dimensionless',
        'g_sensitivity': '(rad/s)/(m/s²)', 'measurement_range': 'rad/s', 'resolution': 'rad/s'},
    'accelerometer': {
        'noise_density': 'm/s²/√Hz', 'random_walk': 'm/s³/√Hz', 'bias_stability': 'm/s²',
        'bias_correlation_time': 's', 'turn_on_bias_sigma': 'm/s²', 'bias': 'm/s²',
        'rate_ramp': 'm/s³', 'scale_misalignment': 'dimensionless',
        'measurement_range': 'm/s²', 'resolution': 'm/s²'},
    'magnetometer': {
        'noise_density': 'T/√Hz', 'random_walk': 'T/s/√Hz', 'bias_stability': 'T',
        'bias_correlation_time': 's', 'turn_on_bias_sigma': 'T', 'bias': 'T',
        'rate_ramp': 'T/s', 'scale_misalignment': 'dimensionless',
        'measurement_range': 'T', 'resolution': 'T'},
}


def unit_of(sensor: str, key: str) -> str:
    """Return the unit of ``key`` in ``sensor``'s section, as messages and docs name it."""
    return _UNITS[sensor][key]


def sensor_keys(sensor: str) -> Tuple[str, ...]:
    """Keys allowed in ``sensor``'s section (g_sensitivity only for the gyroscope)."""
    return tuple(f.name for f in fields(SensorTermConfig) if f.name in _UNITS[sensor])


@dataclass(frozen=True)
class SensorTermConfig:
    """
    Error terms of one sensor (all zero: an ideal sensor). Units in ``unit_of``.

    Densities are continuous-time; ``measurement_range`` 0 means unlimited, ``resolution`` 0
    means not quantised.
    """

    noise_density: float = 0.0
    """N: white noise on the rate (angle random walk for the gyroscope)."""
    random_walk: float = 0.0
    """K: density of the bias random walk (rate random walk); Kalibr's ``*_random_walk``."""
    bias_stability: float = 0.0
    """σ_ss: steady-state standard deviation of the first-order Gauss–Markov bias."""
    bias_correlation_time: float = 0.0
    """T_c of the Gauss–Markov bias, s (> 0 whenever bias_stability > 0)."""
    turn_on_bias_sigma: float = 0.0
    """σ of the constant bias drawn once per run, per axis."""
    bias: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Constant bias added to the drawn turn-on bias."""
    rate_ramp: float = 0.0
    """R: bias growing as R·t on every axis (signed)."""
    scale_misalignment: Tuple[float, ...] = (0.0,) * 9
    """M of (I + M), row-major: diagonal scale-factor errors, off-diagonal cross-coupling."""
    g_sensitivity: Tuple[float, ...] = (0.0,) * 9
    """G, row-major: gyro error G·f for specific force f (gyroscope only)."""
    measurement_range: float = 0.0
    """Saturation: the output is clipped to ±range (0: unlimited)."""
    resolution: float = 0.0
    """Quantum of the output value (rate, specific force, field); 0: not quantised."""

    @property
    def is_ideal(self) -> bool:
        """Tell whether every term is zero."""
        return all(_is_zero(getattr(self, f.name)) for f in fields(self))


def _is_zero(value: Any) -> bool:
    if isinstance(value, tuple):
        return all(v == 0.0 for v in value)
    return value == 0.0


def _number(value: Any) -> Optional[float]:
    """``value`` as a finite float, or None (bools and strings are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    result = float(value)
    return result if math.isfinite(result) else None


def check_value(name: str, sensor: str, key: str, value: Any) -> Any:
    """
    Return ``value`` of ``sensor``'s ``key`` normalised (float, or tuple of floats).

    Raises ValueError naming the parameter as ``name`` (the spelling the user wrote), the
    value and what is allowed, e.g. ``gyroscope.noise_density = -1.0 is not allowed: must be
    a finite number >= 0 (rad/s/√Hz)``.
    """
    if key not in _UNITS[sensor]:
        allowed = ', '.join(sensor_keys(sensor))
        raise ValueError(f'{name} is not a {sensor} key: the keys are {allowed}')
    unit = unit_of(sensor, key)
    if key in VECTOR_KEYS:
        size = VECTOR_KEYS[key]
        items = None
        if isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray)
                                                and value.ndim == 1):
            items = [_number(v) for v in value]
        if items is None or len(items) != size or any(v is None for v in items):
            shape = ', row-major 3×3' if size == 9 else ''
            raise refuse(name, value, f'must be a list of {size} finite numbers ({unit}{shape})')
        return tuple(items)
    number = _number(value)
    if key in NONNEGATIVE_KEYS:
        if number is None or number < 0.0:
            raise refuse(name, value, f'must be a finite number >= 0 ({unit})')
    elif number is None:
        raise refuse(name, value, f'must be a finite number ({unit})')
    return number


def _shown(value: Any) -> str:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    return repr(value)


def checked_term(sensor: str, term: SensorTermConfig,
                 names: Optional[Mapping[str, str]] = None) -> SensorTermConfig:
    """
    Return ``term`` with every value checked and normalised; raise ValueError otherwise.

    ``names`` maps a key to the name the user wrote (default ``<sensor>.<key>``), so that a
    Kalibr file's error names ``gyroscope_noise_density``.
    """
    if sensor not in SENSORS:
        raise refuse('sensor', sensor, f'must be one of {", ".join(SENSORS)}')
    names = dict(names or {})

    def name(key: str) -> str:
        return names.get(key, f'{sensor}.{key}')

    values: Dict[str, Any] = {}
    for f in fields(term):
        value = getattr(term, f.name)
        if f.name not in _UNITS[sensor]:  # g_sensitivity of another sensor: zeros only
            if not (isinstance(value, (list, tuple))
                    and all(_number(v) == 0.0 for v in value)):
                raise refuse(name(f.name), value, 'only the gyroscope has a g-sensitivity')
            values[f.name] = (0.0,) * VECTOR_KEYS[f.name]
            continue
        values[f.name] = check_value(name(f.name), sensor, f.name, value)
    if values['bias_stability'] > 0.0 and values['bias_correlation_time'] <= 0.0:
        correlation, stability = name('bias_correlation_time'), name('bias_stability')
        raise refuse(correlation, term.bias_correlation_time,
                     f'must be > 0 s when {stability} > 0')
    low, high = values['resolution'], values['measurement_range']
    if low > 0.0 and high > 0.0 and low > high:
        resolution, limit = name('resolution'), name('measurement_range')
        raise refuse(resolution, term.resolution,
                     f"must be <= {limit} = {high!r} ({unit_of(sensor, 'resolution')})")
    return SensorTermConfig(**values)


def term_from_mapping(sensor: str, mapping: Mapping[str, Any]) -> SensorTermConfig:
    """Build ``sensor``'s terms from a section of an error file; unknown keys are refused."""
    if not isinstance(mapping, Mapping):
        raise refuse(sensor, mapping,
                     f'must be a mapping of error keys ({", ".join(sensor_keys(sensor))})')
    values = {}
    for key, value in mapping.items():
        check_value(f'{sensor}.{key}', sensor, str(key), value)
        values[str(key)] = value
    return checked_term(sensor, SensorTermConfig(**values))


@dataclass(frozen=True)
class ImuErrorConfig:
    """The whole error model: a seed, the reference magnetic field and three sensors."""

    seed: int = 0
    """Root of np.random.SeedSequence; each (sensor, term) stream is its own child."""
    gyroscope: SensorTermConfig = field(default_factory=SensorTermConfig)
    accelerometer: SensorTermConfig = field(default_factory=SensorTermConfig)
    magnetometer: SensorTermConfig = field(default_factory=SensorTermConfig)
    magnetic_field: Tuple[float, float, float] = DEFAULT_MAGNETIC_FIELD
    """Field in the reference frame, T; the magnetometer reads it rotated into the body."""

    def __post_init__(self) -> None:
        """Check every value; raise ValueError naming the first bad one."""
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise refuse('seed', seed, 'must be an integer >= 0')
        object.__setattr__(self, 'seed', int(seed))
        for sensor in SENSORS:
            term = getattr(self, sensor)
            if not isinstance(term, SensorTermConfig):
                raise refuse(sensor, term, 'must be a SensorTermConfig')
            object.__setattr__(self, sensor, checked_term(sensor, term))
        values = self.magnetic_field
        items = [_number(v) for v in values] if isinstance(values, (list, tuple)) else None
        if items is None or len(items) != 3 or any(v is None for v in items):
            raise refuse('magnetic_field', values,
                         'must be a list of 3 finite numbers (T, reference frame)')
        object.__setattr__(self, 'magnetic_field', tuple(items))

    @property
    def is_ideal(self) -> bool:
        """Tell whether no sensor has an error term."""
        return all(getattr(self, sensor).is_ideal for sensor in SENSORS)

    def with_seed(self, seed: int) -> ImuErrorConfig:
        """Return the same model with another seed (``--seed`` overrides the file)."""
        return replace(self, seed=seed)

    def to_mapping(self) -> Dict[str, Any]:
        """Nested plain-Python form (the error file's layout); ``from_mapping`` inverts it."""
        out: Dict[str, Any] = {'seed': self.seed, 'magnetic_field': list(self.magnetic_field)}
        for sensor in SENSORS:
            term = getattr(self, sensor)
            out[sensor] = {key: (list(getattr(term, key)) if key in VECTOR_KEYS
                                 else getattr(term, key)) for key in sensor_keys(sensor)}
        return out

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> ImuErrorConfig:
        """
        Build from the nested form: ``seed``, ``magnetic_field`` and the sensor sections.

        Missing sections and keys are zero (ideal); unknown keys raise ValueError naming them.
        """
        if not isinstance(mapping, Mapping):
            raise refuse('error model', mapping,
                         f'must be a mapping with seed, magnetic_field, {", ".join(SENSORS)}')
        known = ('seed', 'magnetic_field') + SENSORS
        for key in mapping:
            if key not in known:
                raise ValueError(f'{key} is not a key of an IMU error model: the keys are '
                                 + ', '.join(known))
        values: Dict[str, Any] = {}
        for sensor in SENSORS:
            if sensor in mapping and mapping[sensor] is not None:
                values[sensor] = term_from_mapping(sensor, mapping[sensor])
        for key in ('seed', 'magnetic_field'):
            if key in mapping:
                values[key] = mapping[key]
        return cls(**values)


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


@dataclass(frozen=True)
class _Channel:
    """One sensor's terms turned into kernel inputs (for one Δt)."""

    sensor: str
    term: SensorTermConfig
    samples: bool
    """Rows are samples (accelerometer, magnetometer) rather than increments (gyroscope)."""
    carry: bool

    def inputs(self, dt: float) -> Tuple[FloatArray, NDArray[np.int64], FloatArray, FloatArray]:
        """Coefficients, flags, M and G for the kernels of _sensor_kernels."""
        kernels = _kernels()
        term = self.term
        scale = 1.0 if self.samples else dt
        c = np.zeros(kernels.COEFFICIENTS)
        f = np.zeros(kernels.FLAGS, dtype=np.int64)
        c[kernels.C_DT] = dt
        c[kernels.C_SCALE] = scale
        f[kernels.F_BIAS] = term.turn_on_bias_sigma > 0.0 or any(b != 0.0 for b in term.bias)
        matrix = np.array(term.scale_misalignment, dtype=float).reshape(3, 3)
        f[kernels.F_MATRIX] = bool(np.any(matrix != 0.0))
        g_matrix = np.array(term.g_sensitivity, dtype=float).reshape(3, 3)
        f[kernels.F_G] = bool(np.any(g_matrix != 0.0))
        if term.noise_density > 0.0:
            f[kernels.F_WHITE] = 1
            c[kernels.C_WHITE] = term.noise_density * math.sqrt(dt)
        if term.random_walk > 0.0:
            f[kernels.F_WALK] = 1
            c[kernels.C_WALK_STEP] = term.random_walk * math.sqrt(dt)
            c[kernels.C_WALK_1] = term.random_walk * dt ** 1.5 / 2.0
            c[kernels.C_WALK_2] = term.random_walk * dt ** 1.5 / math.sqrt(12.0)
        if term.bias_stability > 0.0:
            f[kernels.F_MARKOV] = 1
            (c[kernels.C_MARKOV_PHI], c[kernels.C_MARKOV_MEAN], c[kernels.C_MARKOV_STEP],
             c[kernels.C_MARKOV_1], c[kernels.C_MARKOV_2]) = gauss_markov_integral_coefficients(
                dt, term.bias_correlation_time, term.bias_stability)
        if term.rate_ramp != 0.0:
            f[kernels.F_RAMP] = 1
            c[kernels.C_RAMP] = term.rate_ramp
        if term.measurement_range > 0.0:
            f[kernels.F_LIMIT] = 1
            c[kernels.C_LIMIT] = term.measurement_range * scale
        if term.resolution > 0.0:
            f[kernels.F_QUANTUM] = 1
            c[kernels.C_QUANTUM] = term.resolution * scale
        f[kernels.F_CARRY] = int(self.carry)
        f[kernels.F_SAMPLES] = int(self.samples)
        return c, f, matrix, g_matrix

    def variance(self, dt: float) -> float:
        """
        Per-sample variance of the output value's white part: N²/Δt + quantisation.

        Quantisation with the remainder carried adds q_v²/6 (the error of a value is the
        difference of two remainders, each of variance q_v²/12, q_v the value's quantum);
        plain rounding adds q_v²/12.
        """
        term = self.term
        white = term.noise_density ** 2 / dt
        quantum = term.resolution ** 2 / (6.0 if self.carry else 12.0)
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
            'gyroscope': _Channel('gyroscope', config.gyroscope, samples=False, carry=True),
            'accelerometer': _Channel('accelerometer', config.accelerometer, samples=True,
                                      carry=True),
            'magnetometer': _Channel('magnetometer', config.magnetometer, samples=True,
                                     carry=False),
        }
        self._field = np.array(config.magnetic_field, dtype=float)
        self._ideal = {sensor: getattr(config, sensor).is_ideal for sensor in SENSORS}
        self._inputs: Dict[Tuple[str, float], Tuple[Any, ...]] = {}
        """Kernel inputs per (sensor, Δt), computed once."""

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
        if term.turn_on_bias_sigma > 0.0:
            turn_on = turn_on + term.turn_on_bias_sigma * generator(
                'turn_on_bias').standard_normal(3)
        markov = generator('gauss_markov')
        markov_bias = np.zeros(3)
        if term.bias_stability > 0.0:
            markov_bias = term.bias_stability * markov.standard_normal(3)  # stationary start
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

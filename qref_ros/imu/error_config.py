"""
The IMU error model's configuration: keys, units, checks, and its nested (error-file) form.

A term is one value for the three axes or one per axis (x, y, z); three equal values are the
one value, so a model has one written form. Terms, formulas and units: docs/imu-errors.md.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
import math
import numbers
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np
from numpy.typing import NDArray
from qref_ros.checks import refuse
from qref_ros.core.ideal_imu import DEFAULT_MAGNETIC_FIELD

FloatArray = NDArray[np.float64]
Axes = Union[float, Tuple[float, ...]]
"""One value for every axis, or one per axis (3; 6 for ``non_orthogonality_sigma``)."""

SENSORS = ('gyroscope', 'accelerometer', 'magnetometer')
"""Sensor sections, in the order of their SeedSequence spawn key."""

AXES_KEYS = {'noise_density': 3, 'random_walk': 3, 'bias_stability': 3,
             'bias_correlation_time': 3, 'turn_on_bias_sigma': 3, 'rate_ramp': 3,
             'scale_factor_sigma': 3, 'misalignment_sigma': 3, 'non_orthogonality_sigma': 6,
             'measurement_range': 3, 'resolution': 3}
"""Keys of one value or one per axis, and how many values "per axis" is."""
SCALAR_KEYS = tuple(AXES_KEYS)
NONNEGATIVE_KEYS = frozenset(AXES_KEYS) - {'rate_ramp'}
VECTOR_KEYS = {'bias': 3, 'scale_misalignment': 9, 'g_sensitivity': 9}
"""List-valued keys and their lengths (matrices row-major)."""
FLAG_KEYS = ('round_each_sample',)
"""Keys that are true or false."""
CHOICE_KEYS = {'gauss_markov_start': ('stationary', 'zero', 'turn_on')}
"""Keys that name one of a few ways, the first the default."""
RULE_KEYS = FLAG_KEYS + tuple(CHOICE_KEYS)
"""Keys that say how a term acts, not how large it is (no error by themselves)."""

_COMMON_UNITS = {'bias_correlation_time': 's', 'gauss_markov_start': 'stationary, zero or turn_on',
                 'scale_misalignment': 'dimensionless',
                 'scale_factor_sigma': 'dimensionless', 'misalignment_sigma': 'rad',
                 'non_orthogonality_sigma': 'rad'}


def _units(value: str, density: str, walk: str, ramp: str) -> Dict[str, str]:
    return {'noise_density': density, 'random_walk': walk, 'bias_stability': value,
            'turn_on_bias_sigma': value, 'bias': value, 'rate_ramp': ramp,
            'measurement_range': value, 'resolution': value, **_COMMON_UNITS}


_UNITS = {
    'gyroscope': {**_units('rad/s', 'rad/s/√Hz', 'rad/s²/√Hz', 'rad/s²'),
                  'g_sensitivity': '(rad/s)/(m/s²)', 'round_each_sample': 'true or false'},
    'accelerometer': {**_units('m/s²', 'm/s²/√Hz', 'm/s³/√Hz', 'm/s³'),
                      'round_each_sample': 'true or false'},
    'magnetometer': _units('T', 'T/√Hz', 'T/s/√Hz', 'T/s'),
}


def unit_of(sensor: str, key: str) -> str:
    """Return the unit of ``key`` in ``sensor``'s section, as messages and docs name it."""
    return _UNITS[sensor][key]


def sensor_keys(sensor: str) -> Tuple[str, ...]:
    """
    Return the keys allowed in ``sensor``'s section.

    g_sensitivity is the gyroscope's only; the magnetometer always rounds each sample.
    """
    return tuple(f.name for f in fields(SensorTermConfig) if f.name in _UNITS[sensor])


@dataclass(frozen=True)
class SensorTermConfig:
    """
    Error terms of one sensor (all zero: an ideal sensor). Units in ``unit_of``.

    Densities are continuous-time; ``measurement_range`` 0 means unlimited, ``resolution`` 0
    means not quantised. Every ``Axes`` term is one value or one per axis.
    """

    noise_density: Axes = 0.0
    """N: white noise on the rate (angle random walk for the gyroscope)."""
    random_walk: Axes = 0.0
    """K: density of the bias random walk (rate random walk); Kalibr's ``*_random_walk``."""
    bias_stability: Axes = 0.0
    """σ_ss: steady-state standard deviation of the first-order Gauss–Markov bias."""
    bias_correlation_time: Axes = 0.0
    """T_c of the Gauss–Markov bias, s (> 0 on every axis whose bias_stability > 0)."""
    gauss_markov_start: str = 'stationary'
    """The Gauss–Markov bias at t = 0: drawn from its steady state (``stationary``), ``zero``
    (rotors, gnss-ins-sim), or the drawn turn-on bias, which then decays with T_c instead of
    staying constant (``turn_on``: Gazebo, PX4); on axes without a Gauss–Markov bias the
    turn-on bias stays constant."""
    turn_on_bias_sigma: Axes = 0.0
    """σ of the constant bias drawn once per run, per axis."""
    bias: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Constant bias added to the drawn turn-on bias."""
    rate_ramp: Axes = 0.0
    """R: bias growing as R·t (signed)."""
    scale_misalignment: Tuple[float, ...] = (0.0,) * 9
    """M of (I + M), row-major: diagonal scale-factor errors, off-diagonal cross-coupling."""
    g_sensitivity: Tuple[float, ...] = (0.0,) * 9
    """G, row-major: gyro error G·f for specific force f (gyroscope only)."""
    scale_factor_sigma: Axes = 0.0
    """σ of the scale-factor error s drawn once per run, per axis (S = diag(1 + s))."""
    misalignment_sigma: Axes = 0.0
    """σ of the axes' rotation angles (about x, y, z) drawn once per run, rad."""
    non_orthogonality_sigma: Axes = 0.0
    """σ of the six non-orthogonality angles drawn once per run, rad (one value or six)."""
    measurement_range: Axes = 0.0
    """Saturation: the output is clipped to ±range (0: unlimited)."""
    resolution: Axes = 0.0
    """Quantum of the output value (rate, specific force, field); 0: not quantised."""
    round_each_sample: bool = False
    """Quantise by rounding each sample (the remainder is lost) rather than carrying it."""

    @property
    def is_ideal(self) -> bool:
        """Tell whether every term is zero (the rounding rule alone is no error)."""
        return all(_is_zero(getattr(self, f.name)) for f in fields(self)
                   if f.name not in RULE_KEYS)

    def axes(self, key: str) -> FloatArray:
        """Return ``key`` per axis: (3,), or (6,) for ``non_orthogonality_sigma``."""
        value = getattr(self, key)
        size = AXES_KEYS[key]
        return (np.array(value, dtype=float) if isinstance(value, tuple)
                else np.full(size, float(value)))

    def on(self, key: str) -> bool:
        """Tell whether ``key`` is non-zero on some axis."""
        return not _is_zero(getattr(self, key))


def _is_zero(value: Any) -> bool:
    if isinstance(value, tuple):
        return all(v == 0.0 for v in value)
    return value == 0.0


def _number(value: Any) -> Optional[float]:
    """``value`` as a finite float, or None (bools and strings are not numbers)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    result = float(value)
    return result if math.isfinite(result) else None


def _items(value: Any) -> Optional[list]:
    """Return the items of a list, tuple or 1-D array; None for anything else."""
    if isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim == 1):
        return [_number(v) for v in value]
    return None


def check_value(name: str, sensor: str, key: str, value: Any) -> Any:
    """
    Return ``value`` of ``sensor``'s ``key`` normalised (float, tuple of floats, or bool).

    Raises ValueError naming the parameter as ``name`` (the spelling the user wrote), the
    value and what is allowed, e.g. ``gyroscope.noise_density = -1.0 is not allowed: must be
    a finite number >= 0 (rad/s/√Hz), or one per axis``. Per-axis values that are all equal
    become the one value.
    """
    if key not in _UNITS[sensor]:
        allowed = ', '.join(sensor_keys(sensor))
        raise ValueError(f'{name} is not a {sensor} key: the keys are {allowed}')
    unit = unit_of(sensor, key)
    if key in FLAG_KEYS:
        if not isinstance(value, (bool, np.bool_)):
            raise refuse(name, value, 'must be true or false')
        return bool(value)
    if key in CHOICE_KEYS:
        if value not in CHOICE_KEYS[key]:
            raise refuse(name, value, f'must be one of {", ".join(CHOICE_KEYS[key])}')
        return str(value)
    if key in VECTOR_KEYS:
        size = VECTOR_KEYS[key]
        items = _items(value)
        if items is None or len(items) != size or any(v is None for v in items):
            shape = ', row-major 3×3' if size == 9 else ''
            raise refuse(name, value, f'must be a list of {size} finite numbers ({unit}{shape})')
        return tuple(items)
    low = ' >= 0' if key in NONNEGATIVE_KEYS else ''
    size = AXES_KEYS[key]
    per = 'per axis' if size == 3 else 'per angle'
    rule = f'must be a finite number{low} ({unit}), or a list of {size} of them ({per})'
    items = _items(value)
    if items is None:
        items = [_number(value)]
    elif len(items) != size:
        raise refuse(name, value, rule)
    if any(v is None or (low and v < 0.0) for v in items):
        raise refuse(name, value, rule)
    return items[0] if all(v == items[0] for v in items) else tuple(items)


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
        if f.name not in _UNITS[sensor]:  # a key of another sensor: its neutral value only
            neutral = f.default
            if f.name in FLAG_KEYS:
                same = value is False or value is np.False_
            else:
                same = (isinstance(value, (list, tuple))
                        and all(_number(v) == 0.0 for v in value))
            if not same:
                rule = ('only the gyroscope has a g-sensitivity' if f.name == 'g_sensitivity'
                        else 'the magnetometer always rounds each sample')
                raise refuse(name(f.name), value, rule)
            values[f.name] = neutral
            continue
        values[f.name] = check_value(name(f.name), sensor, f.name, value)
    checked = SensorTermConfig(**values)
    stability, correlation = checked.axes('bias_stability'), checked.axes('bias_correlation_time')
    if values.get('gauss_markov_start') == 'turn_on' and not np.any(
            checked.axes('turn_on_bias_sigma')[stability > 0.0]):
        checked = replace(checked, gauss_markov_start='zero')  # no draw to start from: 0
    if np.any((stability > 0.0) & (correlation <= 0.0)):
        raise refuse(name('bias_correlation_time'), term.bias_correlation_time,
                     f"must be > 0 s on every axis where {name('bias_stability')} > 0")
    low, high = checked.axes('resolution'), checked.axes('measurement_range')
    if np.any((low > 0.0) & (high > 0.0) & (low > high)):
        limit = name('measurement_range')
        raise refuse(name('resolution'), term.resolution,
                     f'must be <= {limit} = {_plain(checked.measurement_range)} '
                     f"({unit_of(sensor, 'resolution')})")
    return checked


def _plain(value: Axes) -> Any:
    return list(value) if isinstance(value, tuple) else value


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
        """
        Nested plain-Python form (the error file's layout); ``from_mapping`` inverts it.

        A term given once stays one number; per-axis terms and vectors are lists.
        """
        out: Dict[str, Any] = {'seed': self.seed, 'magnetic_field': list(self.magnetic_field)}
        for sensor in SENSORS:
            term = getattr(self, sensor)
            out[sensor] = {key: _plain(getattr(term, key)) for key in sensor_keys(sensor)}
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

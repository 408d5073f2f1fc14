"""
IMU error configuration: error files, Kalibr imu.yaml, presets, and the flat ROS form.

One YAML rule everywhere, ROS's: a plain scalar is a bool (true/false, yes/no, on/off, y/n in
their capitalisations), else an integer (C strtoll, base 0: 0x1f, 017 octal), else a double
(C strtod: 1e-3, .5, inf, nan; out of range stays a string), else a string; quoted scalars
are strings; an empty value is null. PyYAML's safe_load (YAML 1.1) differs: it reads ``1e-3``
as the string '1e-3'. Layout, keys and the Kalibr mapping: docs/imu-errors.md.
"""
from __future__ import annotations

import array
import math
import os
from pathlib import Path
import re
import sys
from typing import Any, Dict, List, Mapping, NamedTuple, Optional, Tuple

from qref_ros.core.sensor_errors import (check_value, checked_term, ImuErrorConfig,
                                         NONNEGATIVE_KEYS, sensor_keys, SENSORS,
                                         SensorTermConfig, unit_of, VECTOR_KEYS)
import yaml

PRESETS = ('ideal', 'adis16448', 'stim300', 'tactical', 'consumer')
"""Preset names: config/imu/<name>.yaml (installed under share/qref_ros/config/imu)."""

SOURCE_PRESET_DIR = Path(__file__).resolve().parents[1] / 'config' / 'imu'

KALIBR_KEYS: Dict[str, Tuple[str, str]] = {
    'gyroscope_noise_density': ('gyroscope', 'noise_density'),
    'gyroscope_random_walk': ('gyroscope', 'random_walk'),
    'accelerometer_noise_density': ('accelerometer', 'noise_density'),
    'accelerometer_random_walk': ('accelerometer', 'random_walk'),
    'gyroscope_bias_correlation_time': ('gyroscope', 'bias_correlation_time'),
    'gyroscope_turn_on_bias_sigma': ('gyroscope', 'turn_on_bias_sigma'),
    'accelerometer_bias_correlation_time': ('accelerometer', 'bias_correlation_time'),
    'accelerometer_turn_on_bias_sigma': ('accelerometer', 'turn_on_bias_sigma'),
}
"""Flat Kalibr (and rotors/Gazebo) key → (section, key). ``*_random_walk`` is K."""

KALIBR_OTHER_KEYS = ('rostopic', 'update_rate', 'time_offset', 'model', 'T_i_b')
"""Kalibr keys that describe the recording, not the errors: accepted, checked, not used."""

ERROR_FILE_KEYS = ('seed', 'magnetic_field') + SENSORS


# --- the YAML rule -------------------------------------------------------------------------

_TRUE = frozenset('y Y yes Yes YES true True TRUE on On ON'.split())
_FALSE = frozenset('n N no No NO false False FALSE off Off OFF'.split())
_INTEGER = re.compile(r'[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_DECIMAL = re.compile(r'[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|inf(inity)?|nan)',
                      re.IGNORECASE)
_HEX_FLOAT = re.compile(r'[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                        r'([pP][+-]?\d+)?')
_YAML_INF = re.compile(r'[+-]?\.(inf|Inf|INF)')
_YAML_NAN = re.compile(r'\.(nan|NaN|NAN)')
_INT64 = 2 ** 63
_SMALLEST_NORMAL = sys.float_info.min


def ros_scalar(text: str) -> Any:
    """
    Type of an unquoted YAML scalar as ROS 2's parameter parser gives it.

    rcl_yaml_param_parser tries bool words, then strtoll (base 0, whole text), then YAML's
    .inf/.nan spellings, then strtod (whole text, refused on ERANGE: overflow and underflow),
    and else keeps the string.
    """
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _INTEGER.fullmatch(text):
        digits = text.lstrip('+-')
        base = 16 if digits[:2] in ('0x', '0X') else 8 if digits.startswith('0') else 10
        value = int(digits, base) * (-1 if text.startswith('-') else 1)
        if -_INT64 <= value < _INT64:
            return value
    number: Optional[float] = None
    if _YAML_INF.fullmatch(text):
        return -math.inf if text.startswith('-') else math.inf
    if _YAML_NAN.fullmatch(text):
        return math.nan
    if _DECIMAL.fullmatch(text):
        number = float(text)
        mantissa = re.sub(r'[eE].*', '', text).strip('+-.0')
        if math.isinf(number) and 'inf' not in text.lower():
            return text  # strtod overflow (ERANGE)
        if mantissa and 'n' not in text.lower() and abs(number) < _SMALLEST_NORMAL:
            return text  # strtod underflow (ERANGE)
    elif _HEX_FLOAT.fullmatch(text):
        number = float.fromhex(text)
    return text if number is None else number


class RosYamlLoader(yaml.SafeLoader):
    """PyYAML loader whose plain scalars follow ``ros_scalar``; duplicate keys are refused."""


RosYamlLoader.yaml_implicit_resolvers = {}


def _construct_scalar(loader: RosYamlLoader, node: yaml.ScalarNode) -> Any:
    value = loader.construct_scalar(node)
    if node.style is not None:
        return value  # quoted: a string, as in ROS
    return None if value == '' else ros_scalar(value)


def _construct_mapping(loader: RosYamlLoader, node: yaml.MappingNode) -> Dict[Any, Any]:
    loader.flatten_mapping(node)
    out: Dict[Any, Any] = {}
    for key_node, value_node in node.value:
        # Keys are names, never typed (a key ``y`` stays 'y').
        key = (key_node.value if isinstance(key_node, yaml.ScalarNode)
               else loader.construct_object(key_node, deep=True))
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f'duplicate key {key!r}', key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=True)
    return out


RosYamlLoader.add_constructor('tag:yaml.org,2002:str', _construct_scalar)
RosYamlLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def load_yaml(text: str, source: str) -> Any:
    """Parse ``text`` with the ROS scalar rule; raise ValueError naming ``source``."""
    try:
        return yaml.load(text, Loader=RosYamlLoader)
    except yaml.YAMLError as error:
        reason = ' '.join(str(error).split())
        raise ValueError(f'{source} is not valid YAML: {reason}') from None


# --- error files, Kalibr files, presets ----------------------------------------------------

def preset_dirs() -> List[Path]:
    """Where presets are looked for: the source checkout, then the installed share tree."""
    dirs = [SOURCE_PRESET_DIR, Path(sys.prefix) / 'share' / 'qref_ros' / 'config' / 'imu']
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share' / 'qref_ros' / 'config' / 'imu')
    return dirs


def preset_path(name: str) -> Path:
    """File of preset ``name``; ValueError naming the presets when there is none."""
    if name in PRESETS:
        for directory in preset_dirs():
            path = directory / f'{name}.yaml'
            if path.is_file():
                return path
    raise ValueError(f'imu = {name!r} is not allowed: no such file, and not a preset (one of '
                     + ', '.join(PRESETS) + ')')


def load_imu_errors(source: str | Path, seed: Optional[int] = None) -> ImuErrorConfig:
    """
    Error model of ``source``: an error file, a Kalibr imu.yaml, or a preset name.

    An existing path is read as a file; otherwise ``source`` must be a preset name. ``seed``
    (the command line's ``--seed``) replaces the file's. Any problem is one ValueError line
    naming the file and the key.
    """
    path = Path(source)
    if path.exists():
        config = load_error_file(path)
    elif isinstance(source, str) and os.sep not in source and not source.endswith('.yaml'):
        config = load_error_file(preset_path(source))
    else:
        raise ValueError(f'imu = {str(source)!r} is not allowed: no such file, and not a '
                         'preset (one of ' + ', '.join(PRESETS) + ')')
    return config if seed is None else config.with_seed(seed)


def load_error_file(path: str | Path) -> ImuErrorConfig:
    """Read an error file or a Kalibr imu.yaml (told apart by their keys)."""
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, 'strerror', None) or str(error)
        raise ValueError(f'imu = {str(path)!r} cannot be read: {reason}') from None
    document = load_yaml(text, f'imu = {str(path)!r}')
    try:
        return config_from_document(document)
    except ValueError as error:
        raise ValueError(f'imu = {str(path)!r}: {error}') from None


def config_from_document(document: Any) -> ImuErrorConfig:
    """Error model of a parsed file: the nested error-file form or a flat Kalibr file."""
    if not isinstance(document, Mapping) or not document:
        raise ValueError('must be a mapping: an error file (' + ', '.join(ERROR_FILE_KEYS)
                         + ') or a Kalibr imu.yaml (' + ', '.join(KALIBR_KEYS) + ')')
    keys = set(document)
    if keys & set(ERROR_FILE_KEYS):
        return ImuErrorConfig.from_mapping(document)
    if keys & set(KALIBR_KEYS):
        return kalibr_config(document)
    unknown = sorted(str(k) for k in keys)[0]
    raise ValueError(f'{unknown} is not a key of an error file (' + ', '.join(ERROR_FILE_KEYS)
                     + ') nor of a Kalibr imu.yaml (' + ', '.join(KALIBR_KEYS) + ')')


def kalibr_config(document: Mapping[str, Any], seed: int = 0) -> ImuErrorConfig:
    """
    Error model of a flat Kalibr imu.yaml (rotors/Gazebo keys accepted too).

    ``*_noise_density`` → noise_density (N); ``*_random_walk`` → random_walk: K of a pure bias
    random walk, as Kalibr's IMU noise model defines it, not the driving density of a
    Gauss–Markov bias (rotors' reading); ``*_bias_correlation_time`` and
    ``*_turn_on_bias_sigma`` → the keys of those names. ``update_rate`` is checked (> 0 Hz) but
    not used: densities do not depend on the rate, and Δt is the emulator's.
    """
    sections: Dict[str, Dict[str, Any]] = {'gyroscope': {}, 'accelerometer': {}}
    names: Dict[str, Dict[str, str]] = {'gyroscope': {}, 'accelerometer': {}}
    for key, value in document.items():
        if key in KALIBR_KEYS:
            sensor, ours = KALIBR_KEYS[key]
            sections[sensor][ours] = check_value(str(key), sensor, ours, value)
            names[sensor][ours] = str(key)
        elif key == 'update_rate':
            rate = value if not isinstance(value, bool) else None
            if not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
                raise ValueError(f'update_rate = {value!r} is not allowed: must be a finite '
                                 'number > 0 (Hz)')
        elif key not in KALIBR_OTHER_KEYS:
            raise ValueError(f'{key} is not a key of a Kalibr imu.yaml: the keys are '
                             + ', '.join(tuple(KALIBR_KEYS) + KALIBR_OTHER_KEYS))
    terms = {sensor: checked_term(sensor, SensorTermConfig(**sections[sensor]), names[sensor])
             for sensor in sections}
    return ImuErrorConfig(seed=seed, **terms)


# --- the flat form: nested ROS parameters --------------------------------------------------

class ImuParameter(NamedTuple):
    """One nested ROS parameter of the error model: what the emulator node declares."""

    name: str
    default: Any
    description: str
    low: Optional[float]
    high: Optional[float]


_DESCRIPTIONS = {
    'noise_density': 'white noise density N',
    'random_walk': 'bias random walk density K (Kalibr random_walk)',
    'bias_stability': 'steady-state sigma of the Gauss-Markov bias',
    'bias_correlation_time': 'correlation time of the Gauss-Markov bias',
    'turn_on_bias_sigma': 'sigma of the constant bias drawn once per run',
    'bias': 'constant bias added to the drawn one (x, y, z)',
    'rate_ramp': 'bias ramp R (bias R*t)',
    'scale_misalignment': 'M of (I + M), row-major 3x3: scale factors and cross-coupling',
    'g_sensitivity': 'G, row-major 3x3: gyro error G*f for specific force f',
    'measurement_range': 'saturation: output clipped to +-range (0 = unlimited)',
    'resolution': 'quantum of the output (0 = not quantised; gyro/accel carry the remainder)',
}


def imu_parameters() -> List[ImuParameter]:
    """Every nested parameter with default, description and range (data only, no rclpy)."""
    out = [ImuParameter('seed', 0, 'seed of the IMU error streams (np.random.SeedSequence)',
                        0, None),
           ImuParameter('magnetic_field', [float(v) for v in ImuErrorConfig().magnetic_field],
                        'reference magnetic field in the reference frame (x east, y north, '
                        'z up), T', None, None)]
    for sensor in SENSORS:
        for key in sensor_keys(sensor):
            default: Any = [0.0] * VECTOR_KEYS[key] if key in VECTOR_KEYS else 0.0
            low = 0.0 if key in NONNEGATIVE_KEYS else None
            out.append(ImuParameter(f'{sensor}.{key}', default,
                                    f'{sensor}: {_DESCRIPTIONS[key]}, '
                                    f'{unit_of(sensor, key)}', low, None))
    return out


def config_from_parameters(values: Mapping[str, Any],
                           base: Optional[ImuErrorConfig] = None) -> ImuErrorConfig:
    """
    Error model from flat parameters (``gyroscope.noise_density`` …) over ``base``.

    Keys not given keep ``base``'s value (default: ideal, seed 0); unknown keys raise
    ValueError naming them, as bad values do.
    """
    base = base or ImuErrorConfig()
    nested = base.to_mapping()
    known = {p.name for p in imu_parameters()}
    for name, value in values.items():
        if name not in known:
            raise ValueError(f'{name} is not an IMU error parameter: they are seed, '
                             'magnetic_field and <sensor>.<key> with sensor in '
                             + ', '.join(SENSORS))
        if isinstance(value, (tuple, array.array)):
            value = list(value)  # rclpy gives double arrays as array.array
        if '.' in name:
            sensor, key = name.split('.', 1)
            nested[sensor][key] = value
        else:
            nested[name] = value
    return ImuErrorConfig.from_mapping(nested)


def parameters_from_config(config: ImuErrorConfig) -> Dict[str, Any]:
    """Flat parameters of ``config`` (inverse of ``config_from_parameters``)."""
    nested = config.to_mapping()
    out: Dict[str, Any] = {'seed': nested['seed'], 'magnetic_field': nested['magnetic_field']}
    for sensor in SENSORS:
        for key, value in nested[sensor].items():
            out[f'{sensor}.{key}'] = value
    return out

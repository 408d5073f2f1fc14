"""
IMU error configuration: error files, Kalibr imu.yaml, presets, and the flat ROS form.

Files are read with the one YAML rule of qref_ros.config (ROS's). Layout, keys and the Kalibr
mapping: docs/imu-errors.md.
"""
from __future__ import annotations

import array
import math
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, NamedTuple, Optional, Tuple

from qref_ros.checks import Refusal, refuse
from qref_ros.config import find_config, parse_yaml
from qref_ros.core.kinematics import check_lever_arm, LeverArm
from qref_ros.imu.sensor_errors import (check_value, checked_term, ImuErrorConfig,
                                        NONNEGATIVE_KEYS, sensor_keys, SENSORS, SensorTermConfig,
                                        unit_of, VECTOR_KEYS)
from qref_ros.imu.timing import TimingConfig, UNITS as TIMING_UNITS

PRESETS = ('ideal', 'adis16448', 'stim300', 'tactical', 'consumer')
"""Preset names: config/imu/<name>.yaml (installed under share/qref_ros/config/imu)."""

PRESET_FOLDER = 'imu'
"""The presets' folder in the package's config (config/imu, share/qref_ros/config/imu)."""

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

LEVER_ARM_KEY = 'lever_arm'
"""The error file's top-level key of where the IMU sits (body axes, m): not an error term, so
it is not in the ImuErrorConfig; ``load_lever_arm`` reads it."""
TIMING_KEY = 'timing'
"""The error file's section of timing faults (imu.timing), read by ``load_timing``."""
ERROR_FILE_KEYS = ('seed', 'magnetic_field', LEVER_ARM_KEY) + SENSORS + (TIMING_KEY,)


# --- error files, Kalibr files, presets ----------------------------------------------------

def preset_path(name: str) -> Path:
    """File of preset ``name`` (config/imu, found as every config file is); else a refusal."""
    if name in PRESETS:
        path = find_config(f'{name}.yaml', PRESET_FOLDER)
        if path.is_file():
            return path
    raise refuse('imu', name, f'no such file, and not a preset (one of {", ".join(PRESETS)})')


def _source_path(source: str | Path) -> Path:
    """Return the file of ``source``: an existing path, else the preset of that name."""
    path = Path(source)
    if path.exists():
        return path
    if isinstance(source, str) and os.sep not in source and not source.endswith('.yaml'):
        return preset_path(source)
    raise refuse('imu', str(source),
                 f'no such file, and not a preset (one of {", ".join(PRESETS)})')


def load_imu_errors(source: str | Path, seed: Optional[int] = None) -> ImuErrorConfig:
    """
    Error model of ``source``: an error file, a Kalibr imu.yaml, or a preset name.

    An existing path is read as a file; otherwise ``source`` must be a preset name. ``seed``
    (the command line's ``--seed``) replaces the file's. Any problem is one ValueError line
    naming the file and the key.
    """
    config = load_error_file(_source_path(source))
    return config if seed is None else config.with_seed(seed)


def load_lever_arm(source: str | Path) -> Optional[LeverArm]:
    """Return the top-level ``lever_arm`` of ``source``'s error file (m, body axes), or None."""
    path = _source_path(source)
    document = _document(path)
    if not isinstance(document, Mapping) or LEVER_ARM_KEY not in document:
        return None
    return lever_arm_from_document(document, path)


def lever_arm_from_document(document: Mapping[str, Any], path: Path) -> LeverArm:
    """Check the ``lever_arm`` of a parsed error file; a refusal names the file."""
    try:
        return check_lever_arm(document[LEVER_ARM_KEY], LEVER_ARM_KEY)
    except ValueError as error:
        raise ValueError(f'imu = {str(path)!r}: {error}') from None


def _document(path: Path) -> Any:
    """Parse ``path`` with ROS's YAML rule; a ValueError line naming it when it cannot."""
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, 'strerror', None) or str(error)
        raise ValueError(f'imu = {str(path)!r} cannot be read: {reason}') from None
    return parse_yaml(text, f'imu = {str(path)!r}')


def load_error_file(path: str | Path) -> ImuErrorConfig:
    """Read an error file or a Kalibr imu.yaml (told apart by their keys)."""
    path = Path(path)
    document = _document(path)
    try:
        config = config_from_document(document)
    except ValueError as error:
        raise ValueError(f'imu = {str(path)!r}: {error}') from None
    if isinstance(document, Mapping) and LEVER_ARM_KEY in document:
        lever_arm_from_document(document, path)  # refused here too, before any work
    return config


def load_timing(source: str | Path) -> Optional[TimingConfig]:
    """
    Return the timing faults of a file's ``timing:`` section (or a preset's); None: none.

    Seeded by the file's ``seed``. A problem is one ValueError line naming the file and key.
    """
    path = Path(source)
    if not path.exists():
        path = preset_path(str(source)) if isinstance(source, str) and os.sep not in source \
            and not str(source).endswith('.yaml') else path
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, 'strerror', None) or str(error)
        raise ValueError(f'timing = {str(path)!r} cannot be read: {reason}') from None
    document = parse_yaml(text, f'timing = {str(path)!r}')
    if not isinstance(document, Mapping) or document.get(TIMING_KEY) is None:
        return None
    try:
        return timing_from_section(document[TIMING_KEY], document.get('seed', 0))
    except ValueError as error:
        raise ValueError(f'timing = {str(path)!r}: {error}') from None


def timing_from_section(section: Any, seed: Any = 0) -> TimingConfig:
    """Return the faults of a ``timing:`` section; a Refusal names a key ``timing.<key>``."""
    try:
        return TimingConfig.from_mapping(section, seed=seed)
    except Refusal as refused:
        raise refused.named({key: f'timing.{key}' for key in TIMING_UNITS}) from None


def config_from_document(document: Any) -> ImuErrorConfig:
    """
    Error model of a parsed file: the nested error-file form or a flat Kalibr file.

    An error file's ``lever_arm`` is not part of the error model (``load_lever_arm``).
    """
    if not isinstance(document, Mapping) or not document:
        raise ValueError('must be a mapping: an error file (' + ', '.join(ERROR_FILE_KEYS)
                         + ') or a Kalibr imu.yaml (' + ', '.join(KALIBR_KEYS) + ')')
    keys = set(document)
    if keys & set(ERROR_FILE_KEYS):
        return ImuErrorConfig.from_mapping({k: v for k, v in document.items()
                                            if k not in (LEVER_ARM_KEY, TIMING_KEY)})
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
                raise refuse('update_rate', value, 'must be a finite number > 0 (Hz)')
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

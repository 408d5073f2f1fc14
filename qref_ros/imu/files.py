"""
IMU error configuration: description files in every dialect, presets, the flat ROS form.

A file is read in the dialect its content shows (qref_ros.imu.dialects; ``imu_format`` forces
one); presets are qref error files in config/imu. Layout, keys and every dialect's mapping:
docs/imu-errors.md.
"""
from __future__ import annotations

import array
import os
from pathlib import Path
from typing import Any, Dict, List, Mapping, NamedTuple, Optional, Tuple

from qref_ros.checks import Refusal, refuse
from qref_ros.config import find_config, parse_yaml
from qref_ros.core.kinematics import check_lever_arm, LeverArm
from qref_ros.imu.dialects.qref import LEVER_ARM_KEY, TIMING_KEY
from qref_ros.imu.error_config import (AXES_KEYS, CHOICE_KEYS, FLAG_KEYS, ImuErrorConfig,
                                       NONNEGATIVE_KEYS, sensor_keys, SENSORS, unit_of,
                                       VECTOR_KEYS)
from qref_ros.imu.timing import TimingConfig, UNITS as TIMING_UNITS

PRESETS = ('ideal', 'adis16448', 'stim300', 'tactical', 'consumer')
"""Preset names: config/imu/<name>.yaml (installed under share/qref_ros/config/imu)."""

PRESET_FOLDER = 'imu'
"""The presets' folder in the package's config (config/imu, share/qref_ros/config/imu)."""


# --- description files and presets ---------------------------------------------------------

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


def load_description(source: str | Path, dialect: Optional[str] = None) -> Any:
    """
    Return the ``Reading`` of ``source``: its model, dialect and the sample rate it names.

    ``source`` is a file, or a preset (a qref error file of config/imu); the rate is None when
    the file names none.
    """
    from qref_ros.imu.dialects import read_description

    if Path(source).exists():
        return read_description(Path(source), dialect)
    path = _source_path(source)  # a preset's file, or refused
    if dialect not in (None, 'qref'):
        raise refuse('imu_format', dialect, f'{source} is a preset (a qref error file): '
                     'a format is for a file')
    return read_description(path, 'qref')


def load_imu_errors(source: str | Path, seed: Optional[int] = None,
                    dialect: Optional[str] = None) -> ImuErrorConfig:
    """
    Error model of ``source``: a description file in any dialect, or a preset name.

    An existing path is read as a file, in ``dialect`` or the one its content shows;
    otherwise ``source`` must be a preset name. ``seed`` (the command line's ``--seed``)
    replaces the file's. Any problem is one ValueError line naming the file, the dialect and
    the key.
    """
    config = load_description(source, dialect).config
    return config if seed is None else config.with_seed(seed)


def load_error_file(path: str | Path, dialect: Optional[str] = None) -> ImuErrorConfig:
    """Read a description file (any dialect, told apart by content unless ``dialect``)."""
    from qref_ros.imu.dialects import read_description

    return read_description(Path(path), dialect).config


def load_lever_arm(source: str | Path) -> Optional[LeverArm]:
    """
    Return the top-level ``lever_arm`` of ``source`` (m, body axes), or None.

    Only qref error files (and presets) carry one; the other dialects name no lever arm.
    """
    path = _source_path(source)
    try:
        document = parse_yaml(path.read_text(encoding='utf-8'), f'imu = {str(path)!r}')
    except (OSError, UnicodeDecodeError, ValueError):
        return None  # not YAML, or unreadable: read_description refuses it, naming why
    if not isinstance(document, Mapping) or LEVER_ARM_KEY not in document:
        return None
    return lever_arm_from_document(document, path)


def lever_arm_from_document(document: Mapping[str, Any], path: Path) -> LeverArm:
    """Check the ``lever_arm`` of a parsed error file; a refusal names the file."""
    try:
        return check_lever_arm(document[LEVER_ARM_KEY], LEVER_ARM_KEY)
    except ValueError as error:
        raise ValueError(f'imu = {str(path)!r}: {error}') from None


def load_timing(source: str | Path, description: bool = False) -> Optional[TimingConfig]:
    """
    Return the timing faults of a file's ``timing:`` section (or a preset's); None: none.

    Seeded by the file's ``seed``. A problem is one ValueError line naming the file and key.
    ``description``: ``source`` is an IMU description (``--imu``), which only a qref error
    file gives a ``timing:`` section; a file that is no YAML is then None (the dialect's
    reader refuses it if it must).
    """
    path = Path(source)
    if not path.exists():
        path = preset_path(str(source)) if isinstance(source, str) and os.sep not in source \
            and not str(source).endswith('.yaml') else path
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as error:
        if description:
            return None
        reason = getattr(error, 'strerror', None) or str(error)
        raise ValueError(f'timing = {str(path)!r} cannot be read: {reason}') from None
    try:
        document = parse_yaml(text, f'timing = {str(path)!r}')
    except ValueError:
        if description:
            return None
        raise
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


# --- the flat form: nested ROS parameters --------------------------------------------------

class ImuParameter(NamedTuple):
    """One nested ROS parameter of the error model: what the emulator node declares."""

    name: str
    default: Any
    description: str
    low: Optional[float]
    high: Optional[float]
    lengths: Tuple[int, ...] = ()
    """Besides one number: the lengths of a list it may be (per axis)."""
    choices: Tuple[str, ...] = ()


_DESCRIPTIONS = {
    'noise_density': 'white noise density N',
    'random_walk': 'bias random walk density K (Kalibr random_walk)',
    'bias_stability': 'steady-state sigma of the Gauss-Markov bias',
    'bias_correlation_time': 'correlation time of the Gauss-Markov bias',
    'gauss_markov_start': 'the Gauss-Markov bias at t = 0: stationary, zero, or turn_on (the '
                          'turn-on draw, which then decays)',
    'turn_on_bias_sigma': 'sigma of the constant bias drawn once per run',
    'bias': 'constant bias added to the drawn one (x, y, z)',
    'rate_ramp': 'bias ramp R (bias R*t)',
    'scale_misalignment': 'M of (I + M), row-major 3x3: scale factors and cross-coupling',
    'g_sensitivity': 'G, row-major 3x3: gyro error G*f for specific force f',
    'scale_factor_sigma': 'sigma of the scale-factor errors drawn once per run',
    'misalignment_sigma': "sigma of the axes' rotation angles drawn once per run",
    'non_orthogonality_sigma': 'sigma of the six non-orthogonality angles drawn once per run',
    'measurement_range': 'saturation: output clipped to +-range (0 = unlimited)',
    'resolution': 'quantum of the output (0 = not quantised; gyro/accel carry the remainder)',
    'round_each_sample': 'quantise by rounding each sample instead of carrying the remainder',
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
            name, meaning = f'{sensor}.{key}', f'{sensor}: {_DESCRIPTIONS[key]}'
            if key in FLAG_KEYS:
                out.append(ImuParameter(name, False, meaning, None, None))
            elif key in CHOICE_KEYS:
                out.append(ImuParameter(name, CHOICE_KEYS[key][0], meaning, None, None,
                                        choices=CHOICE_KEYS[key]))
            elif key in VECTOR_KEYS:
                out.append(ImuParameter(name, [0.0] * VECTOR_KEYS[key],
                                        f'{meaning}, {unit_of(sensor, key)}', None, None))
            else:
                low = 0.0 if key in NONNEGATIVE_KEYS else None
                per = 'per axis' if AXES_KEYS[key] == 3 else 'per angle'
                out.append(ImuParameter(name, 0.0, f'{meaning}, {unit_of(sensor, key)}; one '
                                        f'value or {AXES_KEYS[key]} ({per})', low, None,
                                        lengths=(AXES_KEYS[key],)))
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

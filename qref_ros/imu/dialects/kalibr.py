"""
Kalibr: the flat ``imu.yaml`` it takes, and its results nested under ``imu0:``.

Kalibr's IMU noise model (its wiki "IMU Noise Model"; kalibr_common/ConfigReader.py): white
noise of continuous density N (``*_noise_density``; Kalibr discretises it as N·√update_rate)
and a bias random walk of density K (``*_random_walk``), one value for the three axes. Its
scale-misalignment results (kalibr_imu_camera_calibration/IccSensors.py,
IccScaledMisalignedImu) model the gyroscope as ω_m = M·C·ω + A·C·a and the accelerometer as
a_m = M_a·a (C = ``C_gyro_i``, a the specific force): here (I + M) = M·C, G = A·C, and
(I + M_a) = M_a. The other Kalibr keys say where the IMU is and what was recorded.
"""
from __future__ import annotations

import re
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from qref_ros.imu.dialects.base import (config_of, Document, largest, list_not_held, mapping,
                                        matrix, number, only_keys, per_axis, Reading, shown,
                                        text, Where, Written)
from qref_ros.imu.error_config import ImuErrorConfig, unit_of

FloatArray = NDArray[np.float64]
NAME = 'kalibr'
TITLE = 'Kalibr imu.yaml'
NESTED_TITLE = 'Kalibr results (imu0:)'

NOISE_KEYS: Dict[str, Tuple[str, str]] = {
    'accelerometer_noise_density': ('accelerometer', 'noise_density'),
    'accelerometer_random_walk': ('accelerometer', 'random_walk'),
    'gyroscope_noise_density': ('gyroscope', 'noise_density'),
    'gyroscope_random_walk': ('gyroscope', 'random_walk'),
}
"""The four noise keys (Kalibr, OpenVINS and EuRoC spell them alike) → (sensor, key)."""
RECORDING_KEYS = ('rostopic', 'update_rate', 'time_offset', 'model', 'T_i_b')
"""Keys of where the IMU is and what was recorded: checked, not part of the errors."""
MODELS = ('calibrated', 'scale-misalignment')
READING = ('*_noise_density = N, *_random_walk = K of a pure random walk (continuous, one value '
           'for the three axes)',
           'scale-misalignment: (I + M) = M·C_gyro_i, G = A·C_gyro_i, (I + M_a) = '
           'accelerometers.M')
"""How the reader maps the dialect onto the model (stated by qref imu show)."""
IMU_NAME = re.compile(r'imu\d+$')
ROTATION_TOLERANCE = 1e-6
"""How far from orthonormal (max |CᵀC − I|) a written rotation matrix may be."""


def imu_sections(data: Any) -> List[str]:
    """Return the ``imuN`` keys of a nested file (Kalibr's results, OpenVINS)."""
    return [k for k in data if isinstance(k, str) and IMU_NAME.match(k)] \
        if isinstance(data, Mapping) else []


def looks_like(document: Document) -> bool:
    """Flat: a Kalibr noise key at the top; nested: ``imuN`` sections of Kalibr's models."""
    data = document.data
    if document.kind != 'yaml' or not isinstance(data, Mapping):
        return False
    return any(key in data for key in NOISE_KEYS) or bool(imu_sections(data))


def read(document: Document) -> Reading:
    """Return the model of a flat imu.yaml, or of the one IMU of Kalibr's nested results."""
    data = document.data
    if imu_sections(data):
        where = Where(document, NESTED_TITLE)
        name, section = one_imu(where, data)
        return read_imu(where, section, f'{name}.')
    where = Where(document, TITLE)
    if not isinstance(data, Mapping):
        raise where.refuse('file', rule='must be a mapping of ' + ', '.join(NOISE_KEYS))
    only_keys(where, data, tuple(NOISE_KEYS), extra=RECORDING_KEYS)
    sections, names = noise(where, data)
    rate = recording(where, data, '')
    return Reading(config_of(where, sections, names), NAME, rate)


def one_imu(where: Where, data: Mapping[str, Any]) -> Tuple[str, Mapping[str, Any]]:
    """Return the file's one ``imuN`` section; more than one is refused (one IMU, one model)."""
    names = imu_sections(data)
    others = [k for k in data if k not in names]
    if others:
        raise where.refuse(str(others[0]), rule=f'not a {where.title} key (only '
                           f'{", ".join(names)} at the top)')
    if len(names) > 1:
        raise where.refuse(names[1], rule=f'one IMU per file: this one has {", ".join(names)} '
                           '(keep the section of the IMU to emulate)')
    return names[0], mapping(where, names[0], data[names[0]], "the IMU's keys")


def read_imu(where: Where, section: Mapping[str, Any], prefix: str) -> Reading:
    """One nested Kalibr IMU: noise, recording keys, and the scale-misalignment model."""
    only_keys(where, section, tuple(NOISE_KEYS), prefix,
              extra=RECORDING_KEYS + ('gyroscopes', 'accelerometers'))
    sections, names = noise(where, section, prefix)
    rate = recording(where, section, prefix)
    model = section.get('model', 'calibrated')
    if model not in MODELS:
        rule = (f"must be one of {', '.join(MODELS)}" if model != 'scale-misalignment-size-effect'
                else 'the size effect (a lever arm per accelerometer axis) is not in this '
                'model: use scale-misalignment')
        raise where.refuse(f'{prefix}model', model, rule)
    blocks = [k for k in ('gyroscopes', 'accelerometers') if k in section]
    if model == 'calibrated' and blocks:
        raise where.refuse(f'{prefix}{blocks[0]}', rule='only with model: scale-misalignment')
    if model == 'scale-misalignment':
        gyro = mapping(where, f'{prefix}gyroscopes', section.get('gyroscopes', {}), 'M, A, '
                       'C_gyro_i')
        only_keys(where, gyro, ('M', 'A', 'C_gyro_i'), f'{prefix}gyroscopes.')
        accel = mapping(where, f'{prefix}accelerometers', section.get('accelerometers', {}),
                        'M')
        only_keys(where, accel, ('M',), f'{prefix}accelerometers.')
        m = _matrix(where, f'{prefix}gyroscopes.M', gyro.get('M'), np.eye(3))
        a = _matrix(where, f'{prefix}gyroscopes.A', gyro.get('A'), np.zeros((3, 3)))
        c = rotation(where, f'{prefix}gyroscopes.C_gyro_i', gyro.get('C_gyro_i'))
        m_accel = _matrix(where, f'{prefix}accelerometers.M', accel.get('M'), np.eye(3))
        sections['gyroscope']['scale_misalignment'] = tuple((m @ c - np.eye(3)).ravel())
        sections['gyroscope']['g_sensitivity'] = tuple((a @ c).ravel())
        sections['accelerometer']['scale_misalignment'] = tuple((m_accel - np.eye(3)).ravel())
        names['gyroscope'].update(scale_misalignment=f'{prefix}gyroscopes.M',
                                  g_sensitivity=f'{prefix}gyroscopes.A')
        names['accelerometer']['scale_misalignment'] = f'{prefix}accelerometers.M'
    return Reading(config_of(where, sections, names), NAME, rate)


def _matrix(where: Where, key: str, value: Any, default: FloatArray) -> FloatArray:
    return default if value is None else matrix(where, key, value, 3, 3)


def rotation(where: Where, key: str, value: Any) -> FloatArray:
    """Return a 3×3 rotation matrix (identity when absent), orthonormal with det +1."""
    if value is None:
        return np.eye(3)
    r = matrix(where, key, value, 3, 3)
    if (np.max(np.abs(r.T @ r - np.eye(3))) > ROTATION_TOLERANCE
            or np.linalg.det(r) <= 0.0):
        raise where.refuse(key, value, f'must be a rotation matrix (orthonormal to '
                           f'{ROTATION_TOLERANCE:g}, determinant +1)')
    return r


def noise(where: Where, section: Mapping[str, Any], prefix: str = ''
          ) -> Tuple[Dict[str, Dict[str, Any]], Dict[str, Dict[str, str]]]:
    """Return the four noise keys as the model's values and names (missing: 0, the term off)."""
    sections: Dict[str, Dict[str, Any]] = {'gyroscope': {}, 'accelerometer': {}}
    names: Dict[str, Dict[str, str]] = {'gyroscope': {}, 'accelerometer': {}}
    for key, (sensor, ours) in NOISE_KEYS.items():
        if key in section:
            sections[sensor][ours] = number(where, prefix + key, section[key],
                                            unit_of(sensor, ours))
            names[sensor][ours] = prefix + key
    return sections, names


def recording(where: Where, section: Mapping[str, Any], prefix: str,
              rate_key: str = 'update_rate') -> Optional[float]:
    """Check the recording keys; return the rate (Hz) when the file names one."""
    if 'rostopic' in section and not isinstance(section['rostopic'], str):
        raise where.refuse(f'{prefix}rostopic', section['rostopic'], 'must be a topic name')
    if 'time_offset' in section:
        number(where, f'{prefix}time_offset', section['time_offset'], 's', low=None)
    if 'T_i_b' in section:
        matrix(where, f'{prefix}T_i_b', section['T_i_b'], 4, 4)
    if rate_key in section:
        return number(where, prefix + rate_key, section[rate_key], 'Hz', positive=True)
    return None


# --- writing -------------------------------------------------------------------------------

def triangle_and_rotation(a: FloatArray) -> Tuple[FloatArray, FloatArray]:
    """
    Factor a = L·R, L lower triangular and R a rotation (an LQ factorisation, from QR of aᵀ).

    L's diagonal is positive (its last entry takes the sign of det a); a lower-triangular a
    is returned as it is with R = I, so a Kalibr matrix written back is the same to the bit.
    """
    if not np.any(np.triu(a, 1)):
        return a.copy(), np.eye(3)
    q, r = np.linalg.qr(a.T)
    lower, turn = r.T, q.T
    signs = np.where(np.diag(lower) < 0.0, -1.0, 1.0)
    lower, turn = lower * signs[None, :], signs[:, None] * turn
    if np.linalg.det(turn) < 0.0:
        lower[:, 2], turn[2, :] = -lower[:, 2], -turn[2, :]
    return lower, turn


def rows_text(m: FloatArray, indent: str) -> List[str]:
    """Return a matrix as YAML rows, every number exact."""
    return [f'{indent}- [{", ".join(text(v + 0.0) for v in row)}]' for row in m]


def noise_lines(config: ImuErrorConfig, written: Written, tool: str) -> List[str]:
    """
    Return the four noise keys of ``config`` (one value per sensor), and what they cannot hold.

    An estimator's random walk stands for every bias that wanders: a Gauss–Markov bias of σ
    and T_c is, for τ ≪ T_c, a random walk of K = σ·√(2/T_c), so ``*_random_walk`` is
    √(K² + 2σ²/T_c) per axis (stated when the model has such a bias).
    """
    lines = []
    for key, (sensor, ours) in NOISE_KEYS.items():
        term = getattr(config, sensor)
        value = getattr(term, ours)
        if ours == 'random_walk' and term.on('bias_stability'):
            sigma, correlation = term.axes('bias_stability'), term.axes('bias_correlation_time')
            safe = np.where(sigma > 0.0, correlation, 1.0)
            limit = np.where(sigma > 0.0, 2.0 * sigma ** 2 / safe, 0.0)
            value = per_axis(np.sqrt(term.axes('random_walk') ** 2 + limit))
            written.conversions.append(
                f'{key} = √(K² + 2σ²/T_c) = {shown(value)} {unit_of(sensor, ours)}: the '
                f'{sensor} Gauss–Markov bias as the random walk it is for τ ≪ T_c')
        if isinstance(value, tuple):
            written.not_held.append(f'{sensor} {ours} per axis {shown(value)}: {tool} takes '
                                    'one value for the three axes; written: the largest')
        lines.append(f'{key}: {text(largest(value))}  # {unit_of(sensor, ours)}')
    return lines


def write(config: ImuErrorConfig, rate_hz: Optional[float]) -> Written:
    """
    Write Kalibr's imu.yaml (flat), or its nested results when the model has matrices.

    The nested results with model scale-misalignment are the one Kalibr form that holds them.
    """
    written = Written()
    gyro, accel = config.gyroscope, config.accelerometer
    matrices = gyro.on('scale_misalignment') or gyro.on('g_sensitivity') or \
        accel.on('scale_misalignment')
    noise_text = noise_lines(config, written, 'Kalibr')
    held = {'gyroscope': {'noise_density', 'random_walk'},
            'accelerometer': {'noise_density', 'random_walk'}}
    if matrices:
        held['gyroscope'] |= {'scale_misalignment', 'g_sensitivity'}
        held['accelerometer'].add('scale_misalignment')
    list_not_held(config, written, 'Kalibr', held, markov_as_walk=True)
    written.conversions.append(
        f'*_noise_density = N (continuous); Kalibr discretises it as N·√update_rate, at '
        f'{text(rate_hz)} Hz gyroscope {shown(largest(gyro.noise_density) * rate_hz ** 0.5)} '
        'rad/s and accelerometer '
        f'{shown(largest(accel.noise_density) * rate_hz ** 0.5)} m/s² per sample')
    written.conversions.append('*_random_walk = K of a pure bias random walk (continuous)')
    if not matrices:
        written.text = '\n'.join(noise_text + ['rostopic: /imu0',
                                               f'update_rate: {text(rate_hz)}  # Hz']) + '\n'
        return written
    m_gyro, c = triangle_and_rotation(np.eye(3) + np.reshape(gyro.scale_misalignment, (3, 3)))
    a = np.reshape(gyro.g_sensitivity, (3, 3)) @ c.T
    m_accel = np.eye(3) + np.reshape(accel.scale_misalignment, (3, 3))
    written.conversions.append('gyroscopes: (I + M) = M·C_gyro_i (M lower triangular, C a '
                               'rotation: an LQ factorisation), G = A·C_gyro_i; '
                               'accelerometers: (I + M_a) = M')
    if np.any(np.triu(m_accel, 1)):
        written.not_held.append('accelerometers.M above its diagonal: Kalibr estimates a '
                                'lower-triangular M (written as it is)')
    lines = ['imu0:', '  T_i_b:'] + rows_text(np.eye(4), '    ')
    lines += ['  ' + line for line in noise_text]
    lines += ['  model: scale-misalignment', '  gyroscopes:', '    M:']
    lines += rows_text(m_gyro, '      ') + ['    A:'] + rows_text(a, '      ')
    lines += ['    C_gyro_i:'] + rows_text(c, '      ')
    lines += ['  accelerometers:', '    M:'] + rows_text(m_accel, '      ')
    lines += ['  rostopic: /imu0', '  time_offset: 0.0', f'  update_rate: {text(rate_hz)}']
    written.text = '\n'.join(lines) + '\n'
    return written

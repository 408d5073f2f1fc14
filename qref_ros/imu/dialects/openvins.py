"""
OpenVINS ``kalibr_imu_chain.yaml``: OpenCV's ``%YAML:1.0`` header, then Kalibr's ``imu0:``.

OpenVINS's simulator (ov_msckf/src/sim/Simulator.cpp) and propagator use the intrinsics as

    ω_m = Tw·R_IMUtoGYRO·ω + Tg·a        a_m = Ta·R_IMUtoACC·a

(a the specific force in the IMU frame), and keep only a triangle of Dw = Tw⁻¹, Da = Ta⁻¹:
the lower one for ``model: kalibr`` (``calibrated`` is the same), the upper one for ``rpng``
(VioManagerOptions.h). So (I + M) = Tw·R_IMUtoGYRO, G = Tg and (I + M_a) = Ta·R_IMUtoACC,
for a Tw and Ta whose other triangle is zero. The noise keys are Kalibr's (continuous).
"""
from __future__ import annotations

from typing import Any, Mapping, Optional

import numpy as np
from numpy.typing import NDArray
from qref_ros.imu.dialects import kalibr
from qref_ros.imu.dialects.base import (config_of, Document, list_not_held, matrix, only_keys,
                                        Reading, text, Where, Written)
from qref_ros.imu.error_config import ImuErrorConfig

FloatArray = NDArray[np.float64]
NAME = 'openvins'
TITLE = 'OpenVINS kalibr_imu_chain.yaml'
MATRICES = ('Tw', 'R_IMUtoGYRO', 'Ta', 'R_IMUtoACC', 'Tg')
READING = ('*_noise_density = N, *_random_walk = K (continuous), as Kalibr',
           "(I + M) = Tw·R_IMUtoGYRO, G = Tg, (I + M_a) = Ta·R_IMUtoACC (OpenVINS's simulator)")
"""How the reader maps the dialect onto the model (stated by qref imu show)."""
MODELS = {'kalibr': 'lower', 'calibrated': 'lower', 'rpng': 'upper'}
"""OpenVINS model → the triangle of Dw and Da it keeps."""
TRIANGLE_TOLERANCE = 1e-9
"""Largest entry of the triangle OpenVINS drops that a file may have (rounding)."""


def looks_like(document: Document) -> bool:
    """Nested ``imuN`` with OpenCV's header, or with OpenVINS's intrinsics keys or models."""
    data = document.data
    names = kalibr.imu_sections(data)
    if document.kind != 'yaml' or not names:
        return False
    section = data[names[0]]
    return document.opencv_header or (isinstance(section, Mapping) and (
        any(key in section for key in MATRICES) or section.get('model') in ('kalibr', 'rpng')))


def read(document: Document) -> Reading:
    """Return the model of the file's one IMU, with OpenVINS's intrinsics."""
    where = Where(document, TITLE)
    name, section = kalibr.one_imu(where, document.data)
    prefix = f'{name}.'
    only_keys(where, section, tuple(kalibr.NOISE_KEYS) + MATRICES, prefix,
              extra=kalibr.RECORDING_KEYS)
    sections, names = kalibr.noise(where, section, prefix)
    rate = kalibr.recording(where, section, prefix)
    model = section.get('model', 'kalibr')
    if model not in MODELS:
        raise where.refuse(f'{prefix}model', model, 'must be kalibr, calibrated or rpng')
    kept = MODELS[model]
    tw = _triangular(where, f'{prefix}Tw', section.get('Tw'), kept, model)
    ta = _triangular(where, f'{prefix}Ta', section.get('Ta'), kept, model)
    r_gyro = kalibr.rotation(where, f'{prefix}R_IMUtoGYRO', section.get('R_IMUtoGYRO'))
    r_accel = kalibr.rotation(where, f'{prefix}R_IMUtoACC', section.get('R_IMUtoACC'))
    tg = (np.zeros((3, 3)) if section.get('Tg') is None
          else matrix(where, f'{prefix}Tg', section['Tg'], 3, 3))
    sections['gyroscope'].update(scale_misalignment=tuple((tw @ r_gyro - np.eye(3)).ravel()),
                                 g_sensitivity=tuple(tg.ravel()))
    sections['accelerometer']['scale_misalignment'] = tuple((ta @ r_accel - np.eye(3)).ravel())
    names['gyroscope'].update(scale_misalignment=f'{prefix}Tw', g_sensitivity=f'{prefix}Tg')
    names['accelerometer']['scale_misalignment'] = f'{prefix}Ta'
    return Reading(config_of(where, sections, names), NAME, rate)


def _triangular(where: Where, key: str, value: Any, kept: str, model: str) -> FloatArray:
    """Tw or Ta (identity when absent), triangular as ``model`` keeps its inverse."""
    if value is None:
        return np.eye(3)
    t = matrix(where, key, value, 3, 3)
    if abs(np.linalg.det(t)) < 1e-12:
        raise where.refuse(key, value, 'must be invertible (OpenVINS uses its inverse)')
    dropped = np.triu(t, 1) if kept == 'lower' else np.tril(t, -1)
    if np.max(np.abs(dropped)) > TRIANGLE_TOLERANCE:
        other = 'upper' if kept == 'lower' else 'lower'
        raise where.refuse(key, value, f'must be {kept} triangular: model {model} keeps only '
                           f'the {kept} triangle of its inverse, so OpenVINS would drop the '
                           f'{other} entries (model {"rpng" if kept == "lower" else "kalibr"} '
                           'keeps those)')
    return t


def write(config: ImuErrorConfig, rate_hz: Optional[float]) -> Written:
    """Write model kalibr: Tw, Ta lower triangular, R_* rotations (LQ), Tg = G."""
    written = Written()
    gyro, accel = config.gyroscope, config.accelerometer
    noise_text = kalibr.noise_lines(config, written, 'OpenVINS')
    list_not_held(config, written, 'OpenVINS',
                  {'gyroscope': {'noise_density', 'random_walk', 'scale_misalignment',
                                 'g_sensitivity'},
                   'accelerometer': {'noise_density', 'random_walk', 'scale_misalignment'}},
                  markov_as_walk=True)
    tw, r_gyro = kalibr.triangle_and_rotation(
        np.eye(3) + np.reshape(gyro.scale_misalignment, (3, 3)))
    ta, r_accel = kalibr.triangle_and_rotation(
        np.eye(3) + np.reshape(accel.scale_misalignment, (3, 3)))
    written.conversions.append('*_noise_density, *_random_walk: N and K (continuous), as '
                               'Kalibr; OpenVINS discretises N as N/√Δt')
    written.conversions.append('(I + M) = Tw·R_IMUtoGYRO and (I + M_a) = Ta·R_IMUtoACC with '
                               'Tw, Ta lower triangular (model kalibr; an LQ factorisation), '
                               'Tg = G')
    written.first_line = '%YAML:1.0'
    lines = ['imu0:', '  T_i_b:'] + kalibr.rows_text(np.eye(4), '    ')
    lines += ['  ' + line for line in noise_text]
    lines += ['  rostopic: /imu0', '  time_offset: 0.0', f'  update_rate: {text(rate_hz)}',
              '  model: "kalibr"']
    for key, m in (('Tw', tw), ('R_IMUtoGYRO', r_gyro), ('Ta', ta), ('R_IMUtoACC', r_accel),
                   ('Tg', np.reshape(gyro.g_sensitivity, (3, 3)))):
        lines += [f'  {key}:'] + kalibr.rows_text(m, '    ')
    written.text = '\n'.join(lines) + '\n'
    return written

"""
EuRoC MAV ``mav0/imu0/sensor.yaml``: the IMU description of the ETH ASL datasets.

``sensor_type: imu``, a free ``comment``, the extrinsics ``T_BS`` (OpenCV matrix form: rows,
cols, data row-major; where the IMU is on the body), ``rate_hz`` and Kalibr's four noise keys,
continuous densities as in Kalibr (the dataset's own calibration used Kalibr).
"""
from __future__ import annotations

from typing import Any, Mapping, Optional

import numpy as np
from qref_ros.imu.dialects import kalibr
from qref_ros.imu.dialects.base import (config_of, Document, list_not_held, mapping, number,
                                        only_keys, Reading, text, Where, Written)
from qref_ros.imu.error_config import ImuErrorConfig

NAME = 'euroc'
TITLE = 'EuRoC sensor.yaml'
KEYS = ('sensor_type', 'comment', 'T_BS', 'rate_hz') + tuple(kalibr.NOISE_KEYS)
READING = ('*_noise_density = N, *_random_walk = K (continuous); T_BS and rate_hz describe '
           'the recording',)
"""How the reader maps the dialect onto the model (stated by qref imu show)."""


def looks_like(document: Document) -> bool:
    """Tell whether the file is a mapping with ``sensor_type``, ``T_BS`` or ``rate_hz``."""
    data = document.data
    return (document.kind == 'yaml' and isinstance(data, Mapping)
            and any(key in data for key in ('sensor_type', 'T_BS', 'rate_hz')))


def read(document: Document) -> Reading:
    """Return the noise of the sensor.yaml; ``T_BS`` is checked (a 4×4 transform), not used."""
    where = Where(document, TITLE)
    data = mapping(where, 'file', document.data, ', '.join(KEYS))
    only_keys(where, data, KEYS)
    if data.get('sensor_type', 'imu') != 'imu':
        raise where.refuse('sensor_type', data['sensor_type'], 'must be imu (this is the '
                           "description of another sensor; the IMU's is mav0/imu0/sensor.yaml)")
    if 'comment' in data and not isinstance(data['comment'], (str, type(None))):
        raise where.refuse('comment', data['comment'], 'must be text')
    if 'T_BS' in data:
        transform(where, data['T_BS'])
    rate = (number(where, 'rate_hz', data['rate_hz'], 'Hz', positive=True)
            if 'rate_hz' in data else None)
    sections, names = kalibr.noise(where, data)
    return Reading(config_of(where, sections, names), NAME, rate)


def transform(where: Where, value: Any) -> None:
    """``T_BS``: rows 4, cols 4, data of 16 finite numbers."""
    block = mapping(where, 'T_BS', value, 'rows, cols, data')
    only_keys(where, block, ('rows', 'cols', 'data'), 'T_BS.')
    if block.get('rows') != 4 or block.get('cols') != 4:
        raise where.refuse('T_BS', value, 'must have rows: 4 and cols: 4')
    data = block.get('data')
    if not isinstance(data, list) or len(data) != 16:
        raise where.refuse('T_BS.data', data, 'must be 16 numbers (the 4×4 matrix row-major)')
    for v in data:
        number(where, 'T_BS.data', v, 'm or dimensionless', low=None)


def write(config: ImuErrorConfig, rate_hz: Optional[float]) -> Written:
    """Return a sensor.yaml of the model's noise at ``rate_hz``, with the identity T_BS."""
    written = Written()
    noise_text = kalibr.noise_lines(config, written, 'EuRoC')
    list_not_held(config, written, 'EuRoC sensor.yaml',
                  {'gyroscope': {'noise_density', 'random_walk'},
                   'accelerometer': {'noise_density', 'random_walk'}}, markov_as_walk=True)
    written.conversions.append('the noise keys are N and K (continuous), as in Kalibr')
    identity = ', '.join(text(v) for v in np.eye(4).ravel())
    lines = ['sensor_type: imu', 'comment: IMU error model written by qref imu show',
             '# where the IMU is on the body (T_BS, row-major)',
             'T_BS:', '  cols: 4', '  rows: 4', f'  data: [{identity}]',
             f'rate_hz: {text(rate_hz)}', '# noise model, continuous densities'] + noise_text
    written.text = '\n'.join(lines) + '\n'
    return written

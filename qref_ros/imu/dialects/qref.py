"""
qref_ros's own error file: ``seed``, ``magnetic_field`` and a section per sensor (§8).

Its ``lever_arm`` and its ``timing:`` section (the timing faults, §11) are no error terms:
imu.files.load_lever_arm and load_timing read them.

A ``source`` text (where the numbers come from, as the presets give it) is read and not used.
"""
from __future__ import annotations

from typing import Any, List, Mapping, Optional

from qref_ros.checks import Refusal
from qref_ros.core.ideal_imu import DEFAULT_MAGNETIC_FIELD
from qref_ros.core.kinematics import check_lever_arm
from qref_ros.imu.dialects.base import Document, numbers_text, Reading, text, Where, Written
from qref_ros.imu.error_config import CHOICE_KEYS, ImuErrorConfig, sensor_keys, SENSORS, unit_of

NAME = 'qref'
TITLE = 'qref error file'
LEVER_ARM_KEY = 'lever_arm'
"""Where the IMU sits (body axes, m): not an error term; imu.files.load_lever_arm reads it."""
TIMING_KEY = 'timing'
"""The sensor's timing faults (imu.timing): not an error term; imu.files.load_timing reads it."""
KEYS = ('seed', 'magnetic_field', LEVER_ARM_KEY) + SENSORS + (TIMING_KEY,)
READING = ("the keys are the model's own (docs/imu-errors.md)",)
"""How the reader maps the dialect onto the model (stated by qref imu show)."""


def looks_like(document: Document) -> bool:
    """Tell whether the file is a mapping with a sensor section, ``seed`` or ``magnetic_field``."""
    data = document.data
    return (document.kind == 'yaml' and isinstance(data, Mapping)
            and any(key in data for key in KEYS))


def read(document: Document) -> Reading:
    """Return the error file's model; a refusal names the key as ``<sensor>.<key>``."""
    where = Where(document, TITLE)
    data = document.data
    if not isinstance(data, Mapping):
        raise where.refuse('file', rule=f'must be a mapping with {", ".join(KEYS)}')
    if 'source' in data and not isinstance(data['source'], str):
        raise where.refuse('source', data['source'], 'must be text (where the numbers come '
                           'from)')
    try:
        if LEVER_ARM_KEY in data:
            check_lever_arm(data[LEVER_ARM_KEY], LEVER_ARM_KEY)  # refused here, before any work
        return Reading(ImuErrorConfig.from_mapping(
            {k: v for k, v in data.items() if k not in ('source', LEVER_ARM_KEY, TIMING_KEY)}),
            NAME)
    except Refusal as refused:
        raise where.within(refused) from None
    except ValueError as error:  # an unknown key
        raise ValueError(f'{where.source}: {error}') from None


def write(config: ImuErrorConfig, rate_hz: Optional[float] = None) -> Written:
    """Return the error file of ``config``: the keys that are not zero, each with its unit."""
    lines: List[str] = [f'seed: {config.seed}']
    if tuple(config.magnetic_field) != tuple(DEFAULT_MAGNETIC_FIELD):
        lines.append(f'magnetic_field: {numbers_text(config.magnetic_field)}  # T, ENU')
    for sensor in SENSORS:
        term = getattr(config, sensor)
        entries = [(key, getattr(term, key)) for key in sensor_keys(sensor)
                   if _set(key, getattr(term, key))]
        if not entries:
            lines.append(f'{sensor}: {{}}')
            continue
        lines.append(f'{sensor}:')
        for key, value in entries:
            shown = (numbers_text(value) if isinstance(value, tuple) else
                     value if isinstance(value, str) else text(value))
            lines.append(f'  {key}: {shown}  # {unit_of(sensor, key)}')
    return Written('\n'.join(lines) + '\n')


def _set(key: str, value: Any) -> bool:
    """Tell whether a key differs from its default (unwritten keys are their default)."""
    if isinstance(value, tuple):
        return any(v != 0.0 for v in value)
    if key in CHOICE_KEYS:
        return value != CHOICE_KEYS[key][0]
    return bool(value)

"""
IMU descriptions in the dialects users have, told apart by content, read into one model.

One module per dialect, each with ``looks_like(document)``, ``read(document) -> Reading`` and
``write(config, rate_hz) -> Written``; ``DIALECTS`` is the table of them by name (the names of
``--imu-format`` and ``qref imu show --as``). What each dialect's keys mean and how they map
onto the model: docs/imu-errors.md, "Dialects".
"""
from __future__ import annotations

from pathlib import Path
import re
from types import ModuleType
from typing import Dict, List, Mapping, Optional
from xml.etree import ElementTree

from qref_ros.checks import Refusal
from qref_ros.config import parse_yaml
from qref_ros.imu.dialects import (euroc, gazebo, gnss_ins_sim, kalibr, openvins, qref, rotors,
                                   rwth)
from qref_ros.imu.dialects.base import Document, Reading, Written
from qref_ros.imu.error_config import ImuErrorConfig

DIALECTS: Dict[str, ModuleType] = {module.NAME: module for module in (
    qref, kalibr, openvins, euroc, gazebo, rotors, rwth, gnss_ins_sim)}
"""Dialect name → its module."""
NAMES = tuple(DIALECTS)
DETECTION_ORDER = ('openvins', 'rwth', 'euroc', 'qref', 'gazebo-sdf', 'rotors', 'gnss-ins-sim',
                   'kalibr')
"""Which dialect a file is when its content fits several (OpenVINS files are Kalibr files
with more; rotors' xacro spelling shares Kalibr's noise keys)."""
NEEDS_RATE = ('kalibr', 'openvins', 'euroc', 'gazebo-sdf', 'rwth')
"""Dialects whose files state a sample rate (to write one, a rate is needed)."""
XML = ('gazebo-sdf', 'rotors')
OPENCV_HEADER = re.compile(r'\A[\ufeff\s]*%YAML[:\s]\s*1\.\d+[^\n]*(\n|\Z)')
"""OpenCV's FileStorage first line (``%YAML:1.0``), which YAML 1.1 does not read."""
ESTIMATOR_KEYS = {
    'VINS-Fusion configuration': ('acc_n', 'gyr_n', 'acc_w', 'gyr_w'),
    'imu_utils result': ('Gyr', 'Acc'),
}
"""Files often taken for IMU descriptions that are not: refused with the reason."""
NOT_DESCRIPTIONS = {
    'VINS-Fusion configuration': 'an estimator configuration, not a sensor description: its '
    "acc_n, gyr_n, acc_w, gyr_w are the estimator's noise settings, continuous or discrete "
    "as the user tuned them (VINS-Mono #102); give the IMU's Kalibr imu.yaml",
    'imu_utils result': 'an Allan fit whose gyr_w, acc_w are bias-instability figures, not '
    'random-walk densities (imu_utils #4): write them into an error file as bias_stability '
    'with a correlation time, or as a Kalibr imu.yaml after converting',
}


def parse(path: Path, text: str, dialect: Optional[str] = None) -> Document:
    """Parse a description: XML (SDF, URDF), a Python dictionary, or YAML (OpenCV header too)."""
    source = f'imu = {str(path)!r}'
    start = text.lstrip('\ufeff \t\r\n')
    if start.startswith('<'):
        try:
            return Document(path, 'xml', ElementTree.fromstring(start))
        except ElementTree.ParseError as error:
            raise ValueError(f'{source} is not valid XML: {error}') from None
    if dialect in (None, gnss_ins_sim.NAME):
        assignments = gnss_ins_sim.python_assignments(text)
        if assignments is not None:
            return Document(path, 'python', assignments)
    header = OPENCV_HEADER.match(text)
    body = text[header.end():] if header else text
    return Document(path, 'yaml', parse_yaml(body, source), opencv_header=bool(header))


def detect(document: Document) -> str:
    """Return the dialect of a parsed file, told by its content; else refuse, saying why."""
    found = [name for name in DETECTION_ORDER if DIALECTS[name].looks_like(document)]
    if document.kind == 'xml' and len(found) > 1:
        raise Refusal('imu', str(document.path), 'it holds both a <sensor type="imu"> and IMU '
                      'plugin parameters: give --imu-format gazebo-sdf or rotors')
    if found:
        return found[0]
    data = document.data
    others = ('; the dialects read: ' + ', '.join(f'{m.TITLE} ({n})' for n, m in DIALECTS.items())
              + ' (--imu-format NAME forces one)')
    if isinstance(data, Mapping) and data:
        for what, keys in ESTIMATOR_KEYS.items():
            if any(key in data for key in keys):
                raise Refusal('imu', str(document.path), f'it is a {what}: '
                              + NOT_DESCRIPTIONS[what])
        first = sorted(str(k) for k in data)[0]
        raise Refusal(first, rule='not a key of an error file (' + ', '.join(qref.KEYS)
                      + ') nor of another IMU description' + others,
                      source=f'imu = {str(document.path)!r}')
    kind = {'xml': 'an XML file without a <sensor type="imu"> or IMU plugin parameters',
            'python': 'a Python file without a gnss-ins-sim error dictionary'}.get(
                document.kind, 'not a mapping of keys')
    raise Refusal('imu', str(document.path), f'not an IMU description: {kind}{others}')


def read_description(path: Path, dialect: Optional[str] = None) -> Reading:
    """Read the file at ``path`` in ``dialect`` (None: told by its content)."""
    if dialect is not None and dialect not in DIALECTS:
        raise Refusal('imu_format', dialect, f'must be one of {", ".join(NAMES)}')
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as error:
        reason = getattr(error, 'strerror', None) or str(error)
        raise ValueError(f'imu = {str(path)!r} cannot be read: {reason}') from None
    document = parse(path, text, dialect)
    return DIALECTS[dialect or detect(document)].read(document)


def needs_rate(dialect: str, config: ImuErrorConfig) -> bool:
    """Tell whether writing ``config`` in ``dialect`` needs a sample rate."""
    return dialect in NEEDS_RATE or (dialect == gnss_ins_sim.NAME
                                     and config.magnetometer.on('noise_density'))


def write_description(config: ImuErrorConfig, dialect: str,
                      rate_hz: Optional[float]) -> Written:
    """Return the model in ``dialect``; a dialect that states a rate needs ``rate_hz``."""
    return DIALECTS[dialect].write(config, rate_hz)


def comment(dialect: str, lines: List[str]) -> List[str]:
    """``lines`` as comments of the dialect's syntax (``#``, or one XML comment)."""
    if dialect in XML:
        body = [line.replace('--', '- -') for line in lines]
        return ['<!--'] + [f'  {line}' for line in body] + ['-->']
    return [f'# {line}' if line else '#' for line in lines]


__all__ = ['comment', 'detect', 'DIALECTS', 'NAMES', 'needs_rate', 'NEEDS_RATE', 'parse',
           'read_description', 'Reading', 'write_description', 'Written']

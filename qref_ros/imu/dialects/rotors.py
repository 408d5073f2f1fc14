"""
rotors_simulator / PX4 ``gazebo_imu_plugin`` parameters: an SDF ``<plugin>`` block, or YAML.

Meaning (rotors_gazebo_plugins/src/gazebo_imu_plugin.cpp, PX4-SITL_gazebo-classic
src/gazebo_imu_plugin.cpp; densities "two-sided", continuous): white noise N
(``*NoiseDensity``, discretised as N/√Δt), a Gauss–Markov bias of driving density q
(``*RandomWalk``) and correlation time T (``*BiasCorrelationTime``), so of steady state
σ = q·√(T/2) (Maybeck's exact discretisation), and a turn-on bias of σ ``*TurnOnBiasSigma``.
rotors starts the Gauss–Markov bias at 0 and adds the turn-on bias as a constant; PX4's plugin
(``libgazebo_imu_plugin.so``) starts the Gauss–Markov bias at the turn-on draw instead. rotors'
source reads the gyroscope's walk as ``gyroscopeBiasRandomWalk``, its models and PX4 write
``gyroscopeRandomWalk``: either is read. A missing parameter would be rotors' ADIS16448
default, so every one must be given. YAML files may spell them as rotors' xacro macro does
(``gyroscope_noise_density``, …).
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional, Tuple
from xml.etree import ElementTree

from qref_ros.imu.dialects.base import (config_of, Document, inverse, list_not_held, number,
                                        Reading, shown, text, walk_as_markov, WALK_AS_MARKOV_S,
                                        Where, Written)
from qref_ros.imu.dialects.xml_support import children, local, value
from qref_ros.imu.error_config import ImuErrorConfig, SensorTermConfig

NAME = 'rotors'
READING = ('N = *NoiseDensity; bias_stability = *RandomWalk·√(T_c/2), T_c = '
           '*BiasCorrelationTime; the Gauss–Markov bias starts at 0 (rotors) or at the turn-on '
           "draw (PX4's libgazebo_imu_plugin.so)",)
"""How the reader maps the dialect onto the model (stated by qref imu show)."""
TITLE = 'rotors/PX4 gazebo_imu_plugin parameters'
PARTS = {'NoiseDensity': ('noise_density', 'density'), 'RandomWalk': ('random_walk', 'walk'),
         'BiasCorrelationTime': ('bias_correlation_time', 's'),
         'TurnOnBiasSigma': ('turn_on_bias_sigma', 'value')}
SENSOR_WORDS = {'gyroscope': 'gyroscope', 'accelerometer': 'accelerometer'}
KEYS = [f'{sensor}{part}' for sensor in SENSOR_WORDS for part in PARTS]
ALIASES = {'gyroscopeBiasRandomWalk': 'gyroscopeRandomWalk'}
"""rotors' source spelling → the one its models (and PX4) write."""
SNAKE = {f'{sensor}_{ours}': f'{sensor}{part}' for sensor in SENSOR_WORDS
         for part, (ours, _) in PARTS.items()}
"""rotors' xacro macro parameters (and ImuParameters fields) → the plugin's names."""
PLUGIN_EXTRAS = ('robotNamespace', 'linkName', 'imuTopic')
"""Plugin children that are not errors: accepted, not used."""
DEFAULTS = {'gyroscopeNoiseDensity': 2.0 * 35.0 / 3600.0 / 180.0 * math.pi,
            'gyroscopeRandomWalk': 2.0 * 4.0 / 3600.0 / 180.0 * math.pi,
            'gyroscopeBiasCorrelationTime': 1.0e3,
            'gyroscopeTurnOnBiasSigma': 0.5 / 180.0 * math.pi,
            'accelerometerNoiseDensity': 2.0 * 2.0e-3,
            'accelerometerRandomWalk': 2.0 * 3.0e-3,
            'accelerometerBiasCorrelationTime': 300.0,
            'accelerometerTurnOnBiasSigma': 20.0e-3 * 9.8}
"""rotors' ADIS16448 defaults (gazebo_imu_plugin.h): what a missing parameter would be."""
PX4_LIBRARY = 'libgazebo_imu_plugin.so'


def plugins(root: ElementTree.Element) -> List[ElementTree.Element]:
    """Every element with a plugin parameter child (a ``<plugin>`` block)."""
    names = set(KEYS) | set(ALIASES)
    return [e for e in root.iter() if any(local(c.tag) in names for c in e)]


def looks_like(document: Document) -> bool:
    """Tell whether the file is an XML plugin block of the parameters, or a YAML mapping."""
    if document.kind == 'xml':
        return bool(plugins(document.data))
    data = document.data
    marks = list(KEYS) + list(ALIASES) + [k for k in SNAKE if 'correlation' in k
                                          or 'turn_on' in k]
    return (document.kind == 'yaml' and isinstance(data, Mapping)
            and any(k in data for k in marks))


def read(document: Document) -> Reading:
    """Return the parameters' model; PX4's plugin (its library name) starts the bias at turn-on."""
    where = Where(document, TITLE)
    px4 = False
    if document.kind == 'xml':
        found = plugins(document.data)
        if len(found) != 1:
            raise where.refuse('plugin', rule=f'one IMU plugin per file (this one has '
                               f'{len(found)})')
        block = found[0]
        px4 = block.get('filename', '') == PX4_LIBRARY
        given: Dict[str, Any] = {}
        for item in children(block):
            name = local(item.tag)
            if name in PLUGIN_EXTRAS:
                continue
            if name not in KEYS and name not in ALIASES:
                raise where.refuse(name, rule='not a parameter of gazebo_imu_plugin (its '
                                   'parameters: ' + ', '.join(KEYS + list(PLUGIN_EXTRAS)) + ')')
            given[name] = value(where, name, item, 'SI')
    else:
        given = _yaml(where, document.data)
    if 'gyroscopeBiasRandomWalk' in given:
        walk = given.pop('gyroscopeBiasRandomWalk')
        if given.get('gyroscopeRandomWalk', walk) != walk:
            raise where.refuse('gyroscopeBiasRandomWalk', walk, 'must equal '
                               f'gyroscopeRandomWalk = {given["gyroscopeRandomWalk"]!r} (the '
                               'same parameter: rotors reads the one, PX4 the other)')
        given['gyroscopeRandomWalk'] = walk
    for key in KEYS:
        if key not in given:
            raise where.refuse(key, rule=f'must be given: the plugin would take its ADIS16448 '
                               f'default {DEFAULTS[key]!r}')
    sections, names = {}, {}
    for sensor in SENSOR_WORDS:
        sections[sensor], names[sensor] = _term(where, sensor, given, px4)
    return Reading(config_of(where, sections, names), NAME)


def _yaml(where: Where, data: Any) -> Dict[str, Any]:
    """Return the parameters of a YAML mapping (plugin or xacro spelling), as numbers."""
    if not isinstance(data, Mapping):
        raise where.refuse('file', rule='must be a mapping of ' + ', '.join(KEYS))
    given = {}
    for key, raw in data.items():
        name = SNAKE.get(key, key)
        if name not in KEYS and name not in ALIASES:
            raise where.refuse(str(key), rule='not a parameter of gazebo_imu_plugin (its '
                               'parameters: ' + ', '.join(KEYS) + ')')
        given[name] = number(where, str(key), raw, 'SI', low=0.0)
    return given


def _term(where: Where, sensor: str, given: Mapping[str, float],
          px4: bool) -> Tuple[Dict[str, Any], Dict[str, str]]:
    density, walk = given[f'{sensor}NoiseDensity'], given[f'{sensor}RandomWalk']
    correlation = given[f'{sensor}BiasCorrelationTime']
    if not correlation > 0.0:
        raise where.refuse(f'{sensor}BiasCorrelationTime', correlation,
                           'must be > 0 s (the plugin asserts it)')
    term: Dict[str, Any] = {'noise_density': density,
                            'turn_on_bias_sigma': given[f'{sensor}TurnOnBiasSigma']}
    if walk > 0.0:
        term.update(bias_stability=walk * math.sqrt(correlation / 2.0),
                    bias_correlation_time=correlation,
                    gauss_markov_start='turn_on' if px4 else 'zero')
    names = {'noise_density': f'{sensor}NoiseDensity', 'bias_stability': f'{sensor}RandomWalk',
             'bias_correlation_time': f'{sensor}BiasCorrelationTime',
             'turn_on_bias_sigma': f'{sensor}TurnOnBiasSigma'}
    return term, names


def write(config: ImuErrorConfig, rate_hz: Optional[float] = None) -> Written:
    """Write rotors' plugin block (its library), both spellings of the gyroscope's walk."""
    written = Written()
    lines = ['<plugin name="rotors_gazebo_imu_plugin" '
             'filename="librotors_gazebo_imu_plugin.so">',
             '  <robotNamespace></robotNamespace>', '  <linkName>imu_link</linkName>',
             '  <imuTopic>imu</imuTopic>']
    for sensor in SENSOR_WORDS:
        term: SensorTermConfig = getattr(config, sensor)
        values = _values(sensor, term, written)
        for part in PARTS:
            lines.append(f'  <{sensor}{part}>{text(values[part])}</{sensor}{part}>')
            if sensor == 'gyroscope' and part == 'RandomWalk':
                lines.append(f'  <gyroscopeBiasRandomWalk>{text(values[part])}'
                             '</gyroscopeBiasRandomWalk>')
    lines.append('</plugin>')
    list_not_held(config, written, 'rotors',
                  {s: {'noise_density', 'bias_stability', 'bias_correlation_time',
                       'turn_on_bias_sigma', 'random_walk'} for s in SENSOR_WORDS})
    written.conversions[:0] = [
        '*NoiseDensity = N (continuous; rotors adds N/√Δt per sample)',
        "*RandomWalk q = σ·√(2/T_c): the driving density of rotors' Gauss–Markov bias, of "
        "steady state σ = q·√(T_c/2); gyroscopeBiasRandomWalk repeats it (rotors' source reads "
        'that name, its models and PX4 the other)']
    written.text = '\n'.join(lines) + '\n'
    return written


def _values(sensor: str, term: SensorTermConfig, written: Written) -> Dict[str, float]:
    """Return the four parameters of one sensor (one value for the three axes)."""
    out = {'NoiseDensity': max(term.axes('noise_density')),
           'TurnOnBiasSigma': max(term.axes('turn_on_bias_sigma')),
           'RandomWalk': 0.0, 'BiasCorrelationTime': DEFAULTS[f'{sensor}BiasCorrelationTime']}
    for key in ('noise_density', 'turn_on_bias_sigma', 'bias_stability',
                'bias_correlation_time', 'random_walk'):
        if isinstance(getattr(term, key), tuple):
            written.not_held.append(f'{sensor} {key} per axis {shown(getattr(term, key))}: '
                                    'rotors takes one value for the three axes; written: the '
                                    'largest')
    walk = walk_as_markov(sensor, term, written, 'rotors')
    if walk is not None:  # rotors' bias from 0 with driving density K: the random walk
        out['RandomWalk'] = max(term.axes('random_walk'))
        out['BiasCorrelationTime'] = WALK_AS_MARKOV_S
    elif term.on('bias_stability'):
        sigma = max(term.axes('bias_stability'))
        correlation = max(term.axes('bias_correlation_time'))
        half = math.sqrt(correlation / 2.0)
        out['RandomWalk'] = inverse(sigma, lambda q: q * half, sigma / half)
        out['BiasCorrelationTime'] = correlation
        if term.gauss_markov_start != 'zero':
            written.not_held.append(f'{sensor} Gauss–Markov start {term.gauss_markov_start}: '
                                    'rotors starts its bias at 0')
    else:
        written.conversions.append(f'{sensor}: no Gauss–Markov bias, so {sensor}RandomWalk 0 '
                                   f'(the correlation time, {out["BiasCorrelationTime"]:g} s, '
                                   'is then unused)')
    return out

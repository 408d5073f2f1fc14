"""
Gazebo / gz ``<sensor type="imu">`` in an SDF or a URDF ``<gazebo>`` block, per axis.

Meaning (gz-sensors src/GaussianNoiseModel.cc, Noise.cc; sdformat's noise.sdf): each sample at
the sensor's ``update_rate`` r gets ``mean`` + N(0, ``stddev``²), a per-sample σ not scaled by
the rate, so the density is N = stddev/√r whatever Δt the emulator runs at; a bias drawn once
from N(``bias_mean``, ``bias_stddev``²) and given a random sign; when ``dynamic_bias_stddev`` q
and ``dynamic_bias_correlation_time`` T are > 0, that bias then evolves as a Gauss–Markov
process of driving density q (steady state σ = q·√(T/2)), starting from the drawn value;
``gaussian_quantized`` rounds each sample to ``precision`` (not below 1e-6). The SDF 1.4 form
``<imu><noise><rate|accel>`` (one noise for the three axes) is read too.
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Tuple
from xml.etree import ElementTree

import numpy as np
from qref_ros.imu.dialects.base import (config_of, Document, inverse, list_not_held, per_axis,
                                        Reading, shown, text, three, walk_as_markov,
                                        WALK_AS_MARKOV_S, Where, Written)
from qref_ros.imu.dialects.xml_support import child, children, local, value
from qref_ros.imu.error_config import ImuErrorConfig, SensorTermConfig

NAME = 'gazebo-sdf'
READING = ("N = stddev/√update_rate (a per-sample σ at the sensor's rate); bias = mean",
           'turn_on_bias_sigma = √(bias_mean² + bias_stddev²): Gazebo gives the drawn bias a '
           'random sign, this model draws a normal of the same σ',
           'bias_stability = dynamic_bias_stddev·√(T_c/2), T_c = dynamic_bias_correlation_time; '
           'the Gauss–Markov bias starts at the turn-on draw (gauss_markov_start: turn_on)',
           'resolution = precision, each sample rounded (gaussian_quantized)')
"""How the reader maps the dialect onto the model (stated by qref imu show)."""
TITLE = 'Gazebo SDF <sensor type="imu">'
CHANNELS = {'angular_velocity': 'gyroscope', 'linear_acceleration': 'accelerometer'}
OLD_CHANNELS = {'rate': 'gyroscope', 'accel': 'accelerometer'}
NOISE_KEYS = ('mean', 'stddev', 'bias_mean', 'bias_stddev', 'dynamic_bias_stddev',
              'dynamic_bias_correlation_time', 'precision')
TYPES = ('none', 'gaussian', 'gaussian_quantized')
IMU_EXTRAS = ('orientation_reference_frame', 'enable_orientation', 'topic')
"""Children of ``<imu>`` that are not noise: accepted, not used."""
SMALLEST_PRECISION = 1e-6
"""gz-sensors does not quantise with a precision this close to 0 (math::equal(p, 0, 1e-6))."""


def imu_sensors(root: ElementTree.Element) -> List[ElementTree.Element]:
    """Every ``<sensor type="imu">`` of the file (the root itself included)."""
    return [e for e in root.iter() if local(e.tag) == 'sensor' and e.get('type') == 'imu']


def looks_like(document: Document) -> bool:
    """Tell whether the file is an XML file with a ``<sensor type="imu">``."""
    return document.kind == 'xml' and bool(imu_sensors(document.data))


def read(document: Document) -> Reading:
    """Return the model of the file's one IMU sensor."""
    where = Where(document, TITLE)
    sensors = imu_sensors(document.data) if document.kind == 'xml' else []
    if len(sensors) != 1:
        names = ', '.join(s.get('name', '?') for s in sensors) or 'none'
        raise where.refuse('sensor', rule=f'one <sensor type="imu"> per file (this one has '
                           f'{len(sensors)}: {names})')
    sensor = sensors[0]
    imu = child(sensor, 'imu')
    rate_element = child(sensor, 'update_rate')
    rate = (value(where, 'update_rate', rate_element, 'Hz', positive=True)
            if rate_element is not None else None)
    axes: Dict[str, List[Dict[str, Any]]] = {s: [{}, {}, {}] for s in CHANNELS.values()}
    if imu is not None:
        for item in children(imu):
            name = local(item.tag)
            if name in CHANNELS:
                for i, axis in enumerate('xyz'):
                    element = child(item, axis)
                    noise = child(element, 'noise') if element is not None else None
                    if noise is not None:
                        axes[CHANNELS[name]][i] = _noise(where, f'{name}.{axis}.noise', noise,
                                                         noise.get('type'))
            elif name == 'noise':  # SDF 1.4: one noise per channel for the three axes
                kind = child(item, 'type')
                for part in children(item):
                    if local(part.tag) in OLD_CHANNELS:
                        values = _noise(where, f'noise.{local(part.tag)}', part,
                                        (kind.text or '').strip() if kind is not None else None)
                        axes[OLD_CHANNELS[local(part.tag)]] = [values] * 3
                    elif local(part.tag) != 'type':
                        raise where.refuse(f'noise.{local(part.tag)}', rule='not a key of the '
                                           'SDF 1.4 <imu><noise> (type, rate, accel)')
            elif name not in IMU_EXTRAS:
                raise where.refuse(f'imu.{name}', rule='not a key of an SDF <imu> (its keys: '
                                   + ', '.join(tuple(CHANNELS) + ('noise',) + IMU_EXTRAS) + ')')
    sections, names = {}, {}
    for sensor_name, per in axes.items():
        sections[sensor_name], names[sensor_name] = _term(where, sensor_name, per, rate)
    return Reading(config_of(where, sections, names), NAME, rate)


def _noise(where: Where, key: str, noise: ElementTree.Element,
           kind: Optional[str]) -> Dict[str, Any]:
    """One axis's noise element: its values by SDF key (type none: no noise)."""
    if kind not in TYPES:
        raise where.refuse(f'{key}.type', kind, f'must be one of {", ".join(TYPES)}')
    values: Dict[str, Any] = {'type': kind, 'where': key}
    for item in children(noise):
        name = local(item.tag)
        if name == 'type':
            continue
        if name not in NOISE_KEYS:
            raise where.refuse(f'{key}.{name}', rule='not a key of an SDF noise (its keys: '
                               + ', '.join(NOISE_KEYS) + ')')
        signed = name in ('mean', 'bias_mean')
        values[name] = value(where, f'{key}.{name}', item, 'SI', low=None if signed else 0.0)
    return values if kind != 'none' else {'type': kind, 'where': key}


def _term(where: Where, sensor: str, per: List[Dict[str, Any]], rate: Optional[float]
          ) -> Tuple[Dict[str, Any], Dict[str, str]]:
    """Return the model's values of one channel from its three axes."""
    out: Dict[str, List[float]] = {k: [0.0, 0.0, 0.0] for k in (
        'noise_density', 'bias', 'turn_on_bias_sigma', 'bias_stability',
        'bias_correlation_time', 'resolution')}
    rounding = markov = False
    names: Dict[str, str] = {}
    for i, values in enumerate(per):
        key = values.get('where', '')
        stddev = values.get('stddev', 0.0)
        if stddev > 0.0:
            if rate is None:
                raise where.refuse(f'{key}.stddev', stddev, 'is a σ per sample at the '
                                   "sensor's update_rate, which this sensor does not give: "
                                   'add <update_rate> (Hz)')
            out['noise_density'][i] = stddev / math.sqrt(rate)
        out['bias'][i] = values.get('mean', 0.0)
        bias_mean, bias_stddev = values.get('bias_mean', 0.0), values.get('bias_stddev', 0.0)
        out['turn_on_bias_sigma'][i] = (bias_stddev if bias_mean == 0.0
                                        else math.hypot(bias_mean, bias_stddev))
        q = values.get('dynamic_bias_stddev', 0.0)
        correlation = values.get('dynamic_bias_correlation_time', 0.0)
        if q > 0.0:
            if not correlation > 0.0:
                raise where.refuse(f'{key}.dynamic_bias_correlation_time', correlation,
                                   'must be > 0 s when dynamic_bias_stddev > 0 (Gazebo '
                                   'drives no dynamic bias without it)')
            out['bias_stability'][i] = q * math.sqrt(correlation / 2.0)
            out['bias_correlation_time'][i] = correlation
            markov = True
        precision = values.get('precision', 0.0)
        if precision > 0.0:
            if values['type'] != 'gaussian_quantized':
                raise where.refuse(f'{key}.precision', precision, 'quantises only with '
                                   'noise type="gaussian_quantized" (Gazebo ignores it here)')
            if precision <= SMALLEST_PRECISION:
                raise where.refuse(f'{key}.precision', precision, f'must be > '
                                   f'{SMALLEST_PRECISION:g}: gz-sensors does not quantise '
                                   'with a smaller one')
            out['resolution'][i] = precision
            rounding = True
        names.update(noise_density=f'{key}.stddev', bias=f'{key}.mean',
                     turn_on_bias_sigma=f'{key}.bias_stddev',
                     bias_stability=f'{key}.dynamic_bias_stddev',
                     bias_correlation_time=f'{key}.dynamic_bias_correlation_time',
                     resolution=f'{key}.precision')
    term: Dict[str, Any] = {k: per_axis(v) for k, v in out.items()}
    term['bias'] = tuple(out['bias'])
    term['round_each_sample'] = rounding
    if markov:
        term['gauss_markov_start'] = 'turn_on'
    return term, names


# --- writing -------------------------------------------------------------------------------

def write(config: ImuErrorConfig, rate_hz: Optional[float]) -> Written:
    """Return the ``<sensor type="imu">`` block of the model at ``update_rate`` = ``rate_hz``."""
    written = Written()
    lines = ['<sensor name="imu_sensor" type="imu">', '  <always_on>1</always_on>',
             f'  <update_rate>{text(rate_hz)}</update_rate>', '  <imu>']
    held = {}
    for channel, sensor in CHANNELS.items():
        term: SensorTermConfig = getattr(config, sensor)
        precise = term.round_each_sample and np.all(
            (term.axes('resolution') == 0.0) | (term.axes('resolution') > SMALLEST_PRECISION))
        held[sensor] = {'noise_density', 'bias', 'turn_on_bias_sigma', 'bias_stability',
                        'bias_correlation_time', 'random_walk'} | ({'resolution'} if precise
                                                                   else set())
        if term.round_each_sample and not precise:
            written.not_held.append(f'{sensor} resolution {shown(term.resolution)}: gz-sensors '
                                    f'does not quantise with a precision <= '
                                    f'{SMALLEST_PRECISION:g} (not written)')
        lines.append(f'    <{channel}>')
        for axis, noise in zip('xyz', _axes(term, rate_hz, written, sensor)):
            kind = 'gaussian_quantized' if 'precision' in noise else 'gaussian'
            lines += [f'      <{axis}>', f'        <noise type="{kind}">']
            lines += [f'          <{k}>{text(v)}</{k}>' for k, v in noise.items()]
            lines += ['        </noise>', f'      </{axis}>']
        lines.append(f'    </{channel}>')
    list_not_held(config, written, 'Gazebo', held)
    lines += ['  </imu>', '</sensor>']
    written.conversions[:0] = [
        f'stddev = N·√update_rate: N is a density; Gazebo adds stddev to each sample at '
        f'{text(rate_hz)} Hz (a per-sample σ, not scaled by the rate)',
        'dynamic_bias_stddev q = σ·√(2/T_c): Gazebo drives its bias with density q, of steady '
        'state σ = q·√(T_c/2)',
        "mean = bias (constant); bias_mean 0 and bias_stddev = turn_on_bias_sigma (Gazebo's "
        'random sign changes nothing then)']
    written.text = '\n'.join(lines) + '\n'
    return written


def _axes(term: SensorTermConfig, rate: float, written: Written,
          sensor: str) -> List[Dict[str, float]]:
    """Return the noise values of the three axes, each exact when read back."""
    root = math.sqrt(rate)
    density, bias = three(term.noise_density), list(term.bias)
    sigma, turn_on = three(term.bias_stability), three(term.turn_on_bias_sigma)
    correlation, resolution = three(term.bias_correlation_time), three(term.resolution)
    markov, start = term.on('bias_stability'), term.gauss_markov_start
    if markov and start == 'stationary' and term.on('turn_on_bias_sigma'):
        written.not_held.append(f'{sensor}: a constant turn-on bias beside a stationary '
                                'Gauss–Markov bias (Gazebo starts its dynamic bias at the '
                                'turn-on draw and lets it decay)')
    if markov and start == 'zero' and term.on('turn_on_bias_sigma'):
        written.not_held.append(f'{sensor}: a constant turn-on bias beside a Gauss–Markov '
                                'bias from zero (Gazebo lets the turn-on draw decay)')
    walk = walk_as_markov(sensor, term, written, 'Gazebo')
    if walk is not None:  # K as Gazebo's dynamic bias from 0 (the turn-on draw, constant-ish)
        correlation = [WALK_AS_MARKOV_S] * 3
        sigma = [k * math.sqrt(WALK_AS_MARKOV_S / 2.0) for k in three(walk)]
        start, markov = 'zero', True
    rows = []
    for i in range(3):
        noise: Dict[str, float] = {'mean': bias[i]}
        if density[i] > 0.0:
            noise['stddev'] = inverse(density[i], lambda s: s / root, density[i] * root)
        start_sigma = turn_on[i]
        if sigma[i] > 0.0 and start == 'stationary' and not term.on('turn_on_bias_sigma'):
            start_sigma = sigma[i]  # Gazebo's start at the turn-on draw, drawn stationary
            if i == 0:
                written.conversions.append(
                    f'{sensor}: a stationary Gauss–Markov bias is written as bias_stddev = σ: '
                    'Gazebo starts its dynamic bias at that draw')
        noise['bias_mean'] = 0.0
        noise['bias_stddev'] = start_sigma
        if walk is not None and three(walk)[i] > 0.0:
            noise['dynamic_bias_stddev'] = three(walk)[i]
            noise['dynamic_bias_correlation_time'] = WALK_AS_MARKOV_S
        elif sigma[i] > 0.0:
            half = math.sqrt(correlation[i] / 2.0)
            noise['dynamic_bias_stddev'] = inverse(sigma[i], lambda q: q * half,
                                                   sigma[i] / half)
            noise['dynamic_bias_correlation_time'] = correlation[i]
        if term.round_each_sample and resolution[i] > SMALLEST_PRECISION:
            noise['precision'] = resolution[i]
        rows.append(noise)
    return rows

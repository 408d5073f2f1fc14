"""
rwth-irt IMU-Simulator's YAML (``imu_simulator: model_parameter_settings: …``), per axis.

Meaning (its src/imu_simulator.cpp, the "NBK" model after Farrell et al., IEEE CSM 2022):
N white-noise density (per sample N/√Δt); K bias random-walk density (from 0); B with
``correlation_time`` T a Gauss–Markov bias from 0 whose driving PSD is
2B²ln2/(π·0.4365²·T), so of steady state σ = B·√(ln2/π)/0.4365 (its hump peak equals the
flicker floor 0.664·B); every ``interval_*`` a uniform draw in ±interval once per run
(the scale factor in %; rotation angles about x, y, z; six non-orthogonality angles), here a
normal draw of the same σ = interval/√3; ``measurement_range`` saturates; ``resolution``
rounds each sample. Its ``model_enable_settings`` switch terms off; ``general_settings``
(sample time, seed) and ``environmental_settings`` (position, Earth rate and gravity) describe
the simulation, not the sensor.
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional, Tuple

from qref_ros.imu.dialects.base import (axes_values, config_of, Document, inverse,
                                        list_not_held, mapping, number, only_keys, per_axis,
                                        Reading, text, three, Where, Written)
from qref_ros.imu.error_config import ImuErrorConfig, SensorTermConfig, unit_of

NAME = 'rwth'
READING = ('N and K as they are; bias_stability = B·√(ln2/π)/0.4365 = 1.0761·B with '
           'correlation_time, from 0',
           '*_sigma = interval/√3 (a uniform draw in ±interval has this σ); scale factor in %',
           'resolution rounds each sample; general and environmental settings are the '
           "simulation's")
"""How the reader maps the dialect onto the model (stated by qref imu show)."""
TITLE = 'rwth-irt IMU-Simulator YAML'
ROOT = 'imu_simulator'
SECTIONS = ('general_settings', 'model_parameter_settings', 'model_enable_settings',
            'environmental_settings')
PARAMETERS = ('N', 'B', 'K', 'correlation_time', 'interval_turn_on_bias', 'measurement_range',
              'interval_scale_factor', 'interval_misalignment', 'interval_non_orthogonality',
              'resolution')
ENABLES = ('enable_local_ref_vec', 'enable_turn_on_bias', 'enable_scaling',
           'enable_misalignment', 'enable_stochastic_error', 'enable_saturation',
           'enable_quantization')
GENERAL = ('sample_time', 'seed', 'use_constant_seed', 'calc_accel_from_odometry_velocity')
PEAK_CONSTANT = 0.4365
"""IMU-Simulator's Allan peak of a Gauss–Markov bias per √(q·T) (S_B in its source)."""
ROOT3 = math.sqrt(3.0)


def b_to_sigma(b: float) -> float:
    """IMU-Simulator's steady-state σ of the Gauss–Markov bias of instability B."""
    return b * math.sqrt(math.log(2.0) / math.pi) / PEAK_CONSTANT


def looks_like(document: Document) -> bool:
    """Tell whether the file is a mapping with ``imu_simulator`` at the top."""
    return (document.kind == 'yaml' and isinstance(document.data, Mapping)
            and ROOT in document.data)


def _root(where: Where, data: Any) -> Mapping[str, Any]:
    top = mapping(where, 'file', data, ROOT)
    only_keys(where, top, (ROOT,))
    root = mapping(where, ROOT, top[ROOT], ', '.join(SECTIONS))
    if 'ros__parameters' in root:  # a ROS 2 parameter file of the node
        only_keys(where, root, ('ros__parameters',), f'{ROOT}.')
        root = mapping(where, f'{ROOT}.ros__parameters', root['ros__parameters'],
                       ', '.join(SECTIONS))
    only_keys(where, root, SECTIONS, f'{ROOT}.')
    return root


def read(document: Document) -> Reading:
    """Return the model of the simulator's accelerometer and gyroscope parameters."""
    where = Where(document, TITLE)
    root = _root(where, document.data)
    general = mapping(where, f'{ROOT}.general_settings', root.get('general_settings', {}),
                      ', '.join(GENERAL))
    only_keys(where, general, GENERAL, f'{ROOT}.general_settings.')
    rate = None
    if 'sample_time' in general:
        rate = 1.0 / number(where, f'{ROOT}.general_settings.sample_time',
                            general['sample_time'], 's', positive=True)
    seed = 0
    if general.get('use_constant_seed', False) is True and 'seed' in general:
        seed = general['seed']
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise where.refuse(f'{ROOT}.general_settings.seed', seed, 'must be an integer >= 0')
    environment = root.get('environmental_settings', {})
    mapping(where, f'{ROOT}.environmental_settings', environment, 'the simulated world')
    parameters = mapping(where, f'{ROOT}.model_parameter_settings',
                         root.get('model_parameter_settings', {}), 'accelerometer, gyroscope')
    enables = mapping(where, f'{ROOT}.model_enable_settings',
                      root.get('model_enable_settings', {}), 'accelerometer, gyroscope')
    only_keys(where, parameters, ('accelerometer', 'gyroscope'), f'{ROOT}.model_parameter_'
              'settings.')
    only_keys(where, enables, ('accelerometer', 'gyroscope'), f'{ROOT}.model_enable_settings.')
    sections, names = {}, {}
    for sensor in ('gyroscope', 'accelerometer'):
        prefix = f'{ROOT}.model_parameter_settings.{sensor}.'
        values = mapping(where, prefix[:-1], parameters.get(sensor, {}), ', '.join(PARAMETERS))
        only_keys(where, values, PARAMETERS, prefix)
        switch_prefix = f'{ROOT}.model_enable_settings.{sensor}.'
        switches = mapping(where, switch_prefix[:-1], enables.get(sensor, {}), ', '.join(ENABLES))
        only_keys(where, switches, ENABLES, switch_prefix)
        for key, flag in switches.items():
            if not isinstance(flag, bool):
                raise where.refuse(switch_prefix + key, flag, 'must be true or false')
        sections[sensor], names[sensor] = _term(where, sensor, prefix, values, switches)
    return Reading(config_of(where, sections, names, seed), NAME, rate)


def _term(where: Where, sensor: str, prefix: str, values: Mapping[str, Any],
          on: Mapping[str, bool]) -> Tuple[Dict[str, Any], Dict[str, str]]:
    unit = unit_of(sensor, 'bias')

    def axes(key: str, unit: str, size: int = 3) -> Tuple[float, ...]:
        return axes_values(where, prefix + key, values.get(key, 0.0), unit, size)

    stochastic = on.get('enable_stochastic_error', True)
    term: Dict[str, Any] = {}
    if stochastic:
        b, correlation = axes('B', unit), axes('correlation_time', 's')
        term['noise_density'] = per_axis(axes('N', unit_of(sensor, 'noise_density')))
        term['random_walk'] = per_axis(axes('K', unit_of(sensor, 'random_walk')))
        if any(v > 0.0 for v in b):  # T of an axis without the bias is not used
            term['bias_stability'] = per_axis([b_to_sigma(v) for v in b])
            term['bias_correlation_time'] = per_axis(
                [t if v > 0.0 else 0.0 for v, t in zip(b, correlation)])
            term['gauss_markov_start'] = 'zero'
    if on.get('enable_turn_on_bias', True):
        term['turn_on_bias_sigma'] = per_axis([v / ROOT3 for v in axes(
            'interval_turn_on_bias', unit)])
    if on.get('enable_scaling', True):
        term['scale_factor_sigma'] = per_axis([v / 100.0 / ROOT3 for v in axes(
            'interval_scale_factor', '%')])
    if on.get('enable_misalignment', True):
        term['misalignment_sigma'] = per_axis([v / ROOT3 for v in axes(
            'interval_misalignment', 'rad')])
        orthogonality = values.get('interval_non_orthogonality', 0.0)
        if isinstance(orthogonality, (list, tuple)) and len(orthogonality) == 3:
            raise where.refuse(prefix + 'interval_non_orthogonality', orthogonality,
                               'must be 1 or 6 finite numbers >= 0 (rad): IMU-Simulator takes '
                               'six angles, one per pair of axes (its configurations of three '
                               'are from before it took six)')
        term['non_orthogonality_sigma'] = per_axis([v / ROOT3 for v in axes(
            'interval_non_orthogonality', 'rad', 6)])
    if on.get('enable_saturation', True):
        term['measurement_range'] = per_axis(axes('measurement_range', unit))
    if on.get('enable_quantization', True):
        term['resolution'] = per_axis(axes('resolution', unit))
        term['round_each_sample'] = True
    names = {'noise_density': prefix + 'N', 'random_walk': prefix + 'K',
             'bias_stability': prefix + 'B', 'bias_correlation_time': prefix + 'correlation_time',
             'turn_on_bias_sigma': prefix + 'interval_turn_on_bias',
             'scale_factor_sigma': prefix + 'interval_scale_factor',
             'misalignment_sigma': prefix + 'interval_misalignment',
             'non_orthogonality_sigma': prefix + 'interval_non_orthogonality',
             'measurement_range': prefix + 'measurement_range',
             'resolution': prefix + 'resolution'}
    return term, names


# --- writing -------------------------------------------------------------------------------

def write(config: ImuErrorConfig, rate_hz: Optional[float]) -> Written:
    """Return the simulator's YAML of the model's gyroscope and accelerometer, per axis."""
    written = Written()
    step = inverse(rate_hz, lambda t: 1.0 / t, 1.0 / rate_hz)
    lines = [f'{ROOT}:', '  general_settings:', f'    sample_time: {text(step)}  # s',
             f'    seed: {config.seed}', '    use_constant_seed: true',
             '    calc_accel_from_odometry_velocity: false', '  model_parameter_settings:']
    switches: List[str] = ['  model_enable_settings:']
    held = {'noise_density', 'random_walk', 'bias_stability', 'bias_correlation_time',
            'turn_on_bias_sigma', 'scale_factor_sigma', 'misalignment_sigma',
            'non_orthogonality_sigma', 'measurement_range'}
    for sensor in ('accelerometer', 'gyroscope'):
        term: SensorTermConfig = getattr(config, sensor)
        values = _parameters(term)
        lines.append(f'    {sensor}:')
        lines += [f'      {key}: [{", ".join(text(v) for v in values[key])}]'
                  for key in PARAMETERS]
        flags = {'enable_local_ref_vec': False, 'enable_turn_on_bias': True,
                 'enable_scaling': True, 'enable_misalignment': True,
                 'enable_stochastic_error': True, 'enable_saturation': True,
                 'enable_quantization': term.on('resolution') and term.round_each_sample}
        switches.append(f'    {sensor}:')
        switches += [f'      {key}: {text(flag)}' for key, flag in flags.items()]
        if term.on('bias_stability') and term.gauss_markov_start != 'zero':
            written.not_held.append(f'{sensor} Gauss–Markov start {term.gauss_markov_start}: '
                                    'IMU-Simulator starts its bias at 0')
        if term.on('resolution') and not term.round_each_sample:
            written.not_held.append(f'{sensor} resolution with the remainder carried: '
                                    'IMU-Simulator rounds each sample (not written)')
    list_not_held(config, written, 'IMU-Simulator',
                  {'gyroscope': held | {'resolution'}, 'accelerometer': held | {'resolution'}},
                  holds_seed=True)
    written.conversions += [
        'B = σ·0.4365/√(ln2/π) = 0.9293·σ: IMU-Simulator drives a Gauss–Markov bias of steady '
        'state σ = B·√(ln2/π)/0.4365 (its S_B)',
        'interval_* = √3·σ: IMU-Simulator draws uniformly in ±interval, of σ = interval/√3 '
        '(here a normal draw of that σ); interval_scale_factor in %',
        "enable_local_ref_vec false: the Earth rate and local gravity are the simulator's "
        'world, not errors']
    lines += switches
    lines += ['  environmental_settings:', '    start_geo_position_llh: [0.0, 0.0, 0.0]',
              '    start_geo_velocity_ned: [0.0, 0.0, 0.0]']
    written.text = '\n'.join(lines) + '\n'
    return written


def _parameters(term: SensorTermConfig) -> Dict[str, List[float]]:
    """Every simulator parameter of one sensor, per axis, exact when read back."""
    def back(values: List[float], forward: Any, guess: Any) -> List[float]:
        return [inverse(v, forward, guess(v)) if v else 0.0 for v in values]

    sigma = three(term.bias_stability)
    return {
        'N': three(term.noise_density), 'K': three(term.random_walk),
        'B': back(sigma, b_to_sigma, lambda v: v / b_to_sigma(1.0)),
        'correlation_time': [t if s > 0.0 else 1.0 for s, t in zip(
            sigma, three(term.bias_correlation_time))],
        'interval_turn_on_bias': back(three(term.turn_on_bias_sigma), lambda i: i / ROOT3,
                                      lambda v: v * ROOT3),
        'measurement_range': three(term.measurement_range),
        'interval_scale_factor': back(three(term.scale_factor_sigma),
                                      lambda i: i / 100.0 / ROOT3, lambda v: v * 100.0 * ROOT3),
        'interval_misalignment': back(three(term.misalignment_sigma), lambda i: i / ROOT3,
                                      lambda v: v * ROOT3),
        'interval_non_orthogonality': back(list(term.axes('non_orthogonality_sigma')),
                                           lambda i: i / ROOT3, lambda v: v * ROOT3),
        'resolution': three(term.resolution) if term.round_each_sample else [0.0] * 3,
    }

"""
``qref allan``: the Allan deviation of the IMU's errors, fitted and set beside the configuration.

The errors are published minus exact: from a bag (``imu/delta_angle`` or ``imu/data_raw``
against the exact values regenerated from the bag's run description) or from an offline run
of the emulator's numbers (model options, ``--imu``, ``--seed``, ``--duration``). For each
sensor: a table of the fitted Q, N, B, K, R per axis beside the configured values, and a
log–log plot (imu.allan.plot_allan) with the slope guides; ``--json`` for one JSON object.
The reading of each term: docs/imu-errors.md, section 7.
"""
from __future__ import annotations

import argparse
import json
from typing import Any, Dict, List, Sequence, Tuple
import warnings

import numpy as np
from numpy.typing import NDArray
from qref_ros.checks import output_directory, Refusal, refuse
from qref_ros.cli.settings import (add_imu_options, add_model_options, model_parameters,
                                   number, option, resolve_imu, resolve_lever_arm)
from qref_ros.runs.settings import Spelling

SENSORS = ('gyroscope', 'accelerometer')
TOPICS = {'delta_angle': 'imu/delta_angle', 'data_raw': 'imu/data_raw'}
OFFLINE_DT_S = 0.01
OFFLINE_DURATION_S = 2000.0
"""The offline run's defaults of --dt and --duration."""
BATCH_TACTS = 8192
"""Tacts regenerated per call (memory: the error series itself, 48 bytes a tact)."""


def register(commands: Any) -> None:
    """Add ``qref allan`` to the ``qref`` parser."""
    allan = commands.add_parser('allan', help='Allan deviation of the IMU errors (bag or run)')
    allan.add_argument('bag', nargs='?', help='bag written by this package (omit for an '
                       'offline run of --imu over --duration)')
    add_model_options(allan)
    add_imu_options(allan)
    g = allan.add_argument_group('allan')
    g.add_argument('--dt', type=number, help=f'offline: tact Δt, s (default {OFFLINE_DT_S:g})')
    g.add_argument('--duration', type=number,
                   help=f'offline: model time, s (default {OFFLINE_DURATION_S:g}; at least 8 '
                   'tacts, ≥ 10⁵ read well)')
    g.add_argument('--sensor', choices=(*SENSORS, 'both'), default='both')
    g.add_argument('--gyro-topic', choices=tuple(TOPICS), default='delta_angle',
                   help='bag: the gyro errors from the increments (delta_angle) or the '
                   'rates (data_raw)')
    g.add_argument('--out', default='out/allan',
                   help='directory of the plots allan_<sensor>.png (default out/allan)')
    g.add_argument('--no-plot', action='store_true', help='write no plot')
    g.add_argument('--json', action='store_true', help='one JSON object on stdout')
    allan.set_defaults(handler=allan_command)


def allan_command(args: argparse.Namespace) -> int:
    """
    Compute, print and plot the Allan deviation of the IMU errors.

    A source whose errors do not vary (an ideal sensor, a constant bias alone: σ(τ) = 0) is
    refused before anything is written. Library warnings (matplotlib, allantools, NumPy) are
    kept off the terminal: what the command has to say is in its own lines.
    """
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        return _allan(args)


def _allan(args: argparse.Namespace) -> int:
    from qref_ros.imu.allan import allan_deviation, ConfiguredNoise, plot_allan, table_rows

    sensors = SENSORS if args.sensor == 'both' else (args.sensor,)
    out = None if args.no_plot else output_directory('--out', args.out)
    if args.bag is not None:
        source, dt, config, errors = bag_errors(args, sensors)
    else:
        source, dt, config, errors = offline_errors(args, sensors)
    results = {sensor: allan_deviation(errors[sensor][0], dt, sensor=sensor,
                                       kind=errors[sensor][1]) for sensor in sensors}
    check_varying(args, sensors, dt, errors, results)
    report: Dict[str, Any] = {'source': source, 'dt': dt, 'imu_errors': config.to_mapping()
                              if config is not None else None, 'sensors': {}}
    for sensor in sensors:
        result, kind = results[sensor], errors[sensor][1]
        configured = ConfiguredNoise.of(getattr(config, sensor), dt) if config else None
        entry = {**result.to_dict(), 'kind': kind,
                 'table': table_rows(result, configured), 'plot': None}
        if out is not None:
            entry['plot'] = str(plot_allan(result, out / f'allan_{sensor}.png', configured))
        report['sensors'][sensor] = entry
    if args.json:
        print(json.dumps(report))
        return 0
    print(f'source            {source}')
    print(f'samples           {len(next(iter(errors.values()))[0])} at Δt = {dt:g} s')
    for sensor, entry in report['sensors'].items():
        print(f'{sensor} (published − exact, {entry["kind"]}s), overlapping Allan deviation')
        print(f'  {"term":<17} {"":>2} {"slope":>5}  {"fitted x, y, z":^36}  '
              f'{"configured":>10}  unit')
        for row in entry['table']:
            fitted = ' '.join(f'{v:11.4e}' for v in row['fitted'])
            wanted = ('—' if row['configured'] is None else ','.join(
                f'{v:.4e}' for v in np.ravel(row['configured'])))
            print(f'  {row["term"]:<17} {row["symbol"]:>2} {row["slope"]:>+5g}  {fitted}  '
                  f'{wanted:>10}  {row["unit"]}')
        if entry['plot']:
            print(f'  plot              {entry["plot"]}')
    return 0


Errors = Dict[str, Tuple[NDArray[np.float64], str, float]]
"""Sensor → (published − exact (n, 3), 'increment' or 'rate', largest |published|)."""
ROUNDOFF = 1e4 * float(np.finfo(float).eps)
"""σ(τ) at most this share of the largest published value is round-off, not an error."""


def source_option(args: argparse.Namespace) -> Tuple[str, str]:
    """Return the option that named the errors and its value: BAG, --imu or --config."""
    if args.bag is not None:
        return 'bag', args.bag
    if args.imu is not None:
        return '--imu', args.imu
    return '--config', args.config


def no_errors(args: argparse.Namespace, sensors: Sequence[str], flat: Sequence[str],
              constant: bool) -> Refusal:
    """
    Return the refusal of a source in which the ``flat`` ones of ``sensors`` have no errors.

    ``constant``: their errors are a constant (a fixed bias) rather than zero.
    """
    name, value = source_option(args)
    which, plural = ' and '.join(flat), len(flat) > 1
    if constant:
        what = (f' that vary: the {which} error{"s are" if plural else " is"} constant (a fixed '
                'bias), so σ(τ) = 0')
    else:
        what = f': the {which} read{"" if plural else "s"} the exact values (an ideal sensor)'
    if len(flat) < len(sensors):
        rest = [s for s in sensors if s not in flat]
        return Refusal(name, value, f'no {which} errors in it{what}; --sensor {rest[0]} '
                       f'analyses the {rest[0]} alone')
    hint = ('record one with --imu FILE|PRESET' if name == 'bag'
            else 'give an error model with noise, e.g. --imu stim300')
    return Refusal(name, value, f'no sensor errors in it{what}; {hint}')


def check_varying(args: argparse.Namespace, sensors: Sequence[str], dt: float,
                  errors: Errors, results: Dict[str, Any]) -> None:
    """
    Refuse a source in which a sensor's errors do not vary: σ(τ) is 0 or round-off.

    Round-off: published − exact of an ideal sensor or a constant bias differs from tact to
    tact by a few units in the last place of the published value, so σ(τ) ≤ ROUNDOFF times
    the largest |published| (a rate; an increment over Δt) counts as no error.
    """
    def level(sensor: str) -> float:
        series, kind, largest = errors[sensor]
        return ROUNDOFF * (largest / dt if kind == 'increment' else largest)

    flat = [s for s in sensors if not np.max(results[s].adev, initial=0.0) > level(s)]
    if flat:
        constant = any(np.max(np.abs(errors[s][0]), initial=0.0) * (
            1.0 / dt if errors[s][1] == 'increment' else 1.0) > level(s) for s in flat)
        raise no_errors(args, sensors, flat, constant)


def offline_errors(args: argparse.Namespace, sensors: Tuple[str, ...]
                   ) -> Tuple[str, float, Any, Errors]:
    """Run the emulator's numbers offline (EmulatorCore with --imu) and take their errors."""
    from qref_ros.config import load_parameter_file
    from qref_ros.core.models import make_model, PARAMETERS
    from qref_ros.stream.processors import EmulatorCore

    config = resolve_imu(args)
    if config is None:
        raise Refusal('BAG or --imu',
                      rule='give a bag to read, or --imu FILE|PRESET for an offline run')
    if all(getattr(config, sensor).is_ideal for sensor in sensors):
        raise no_errors(args, sensors, sensors, constant=False)
    file = load_parameter_file(args.config) if args.config else {}
    given = {k: getattr(args, k) for k in ('model', 'dt', 'duration', *PARAMETERS)
             if getattr(args, k, None) is not None}
    from_config = frozenset(k for k in ('model', *PARAMETERS) if k in file and k not in given)
    spelling = Spelling({k: option(k) for k in ('model', 'dt', 'duration', *PARAMETERS)
                         if k not in from_config}, args.config, from_config)
    try:
        name, params, dt, duration, steps = _offline_run(file, given)
    except ValueError as error:
        raise spelling.error(error) from None
    core = EmulatorCore(make_model(name, **params), dt, duration, start_ns=0,
                        imu_errors=config, lever_arm=resolve_lever_arm(args))
    parts: Dict[str, List[NDArray[np.float64]]] = {s: [] for s in sensors}
    largest = dict.fromkeys(sensors, 0.0)
    for first in range(1, steps + 1, BATCH_TACTS):
        batch = core.batch(first, min(BATCH_TACTS, steps + 1 - first))
        published = {'gyroscope': (batch.increment, batch.tacts.increment),
                     'accelerometer': (batch.specific_force, batch.tacts.specific_force)}
        for sensor in sensors:
            values, exact = published[sensor]
            parts[sensor].append(values - exact)
            largest[sensor] = max(largest[sensor], float(np.max(np.abs(values))))
    kinds = {'gyroscope': 'increment', 'accelerometer': 'rate'}
    label = f'offline run: {name}, --imu {args.imu or "(--config)"}, seed {config.seed}'
    return label, dt, config, {s: (np.concatenate(parts[s]), kinds[s], largest[s])
                               for s in sensors}


def _offline_run(file: Dict[str, Any], given: Dict[str, Any]
                 ) -> Tuple[str, Dict[str, float], float, float, int]:
    """Return the offline run's model, parameters, Δt, duration and tacts; a Refusal if bad."""
    from qref_ros.core.models import make_model
    from qref_ros.core.timegrid import steps_for
    from qref_ros.imu.allan import MIN_SAMPLES

    name = given.get('model', file.get('model', 'precession'))
    params = model_parameters(name, file, given)
    make_model(name, **params)  # checks the parameters
    dt = given.get('dt', OFFLINE_DT_S)
    duration = given.get('duration', OFFLINE_DURATION_S)
    steps = steps_for(dt, duration)
    if steps < MIN_SAMPLES:
        raise refuse('duration', duration, f'must be >= {MIN_SAMPLES * dt:g} s: the Allan '
                     f'deviation needs >= {MIN_SAMPLES} tacts of --dt {dt:g} s, and {duration:g}'
                     f' s gives {steps}')
    return name, params, dt, duration, steps


def bag_errors(args: argparse.Namespace, sensors: Tuple[str, ...]
               ) -> Tuple[str, float, Any, Errors]:
    """Return a bag's published values minus the exact ones its description regenerates."""
    from qref_ros.bag import iter_messages
    from qref_ros.bag.description import bag_description
    from qref_ros.core.tacts import GyroStream
    from qref_ros.imu.allan import MIN_SAMPLES
    from qref_ros.imu.sensor_errors import ImuErrorConfig
    from qref_ros.stream import cdr

    offline = [k for k in ('imu', 'seed', 'lever_arm', 'model', 'config', 'dt', 'duration')
               if getattr(args, k, None) is not None]
    if offline:
        raise Refusal(f'--{offline[0].replace("_", "-")}',
                      rule="a bag's run description says what produced it")
    description = bag_description(args.bag)
    if description is None:
        raise refuse('bag', args.bag,
                     'it has no run description (custom_data qref_ros), so its exact values '
                     'cannot be regenerated')
    needs_raw = 'accelerometer' in sensors or args.gyro_topic == 'data_raw'
    topics = ['/' + TOPICS[args.gyro_topic]] + (['/imu/data_raw'] if needs_raw else [])
    messages: Dict[str, List[bytes]] = {t: [] for t in topics}
    for topic, _, _, data in iter_messages(args.bag, topics):
        messages[topic].append(data)
    imu = cdr.MESSAGES['sensor_msgs/msg/Imu']
    decoded = {}
    for topic, items in messages.items():
        if not items:
            raise refuse('bag', args.bag, f'it holds no {topic} messages')
        kind = ('geometry_msgs/msg/Vector3Stamped' if topic == '/imu/delta_angle'
                else 'sensor_msgs/msg/Imu')
        stamps, rows = cdr.decode(items, kind)
        order = np.argsort(stamps, kind='stable')
        decoded[topic] = (stamps[order], rows[order])
    stream = GyroStream(description.reference_model(), description.dt, description.start_ns,
                        gravity=description.gravity, lever_arm=tuple(description.lever_arm))
    errors: Errors = {}
    for sensor in sensors:
        topic = '/imu/data_raw' if sensor == 'accelerometer' else '/' + TOPICS[args.gyro_topic]
        stamps, rows = decoded[topic]
        index = _tacts(stamps, description.start_ns, stream.dt_ns, args.bag, topic)
        if len(index) < MIN_SAMPLES:
            raise refuse('bag', args.bag, f'it holds {len(index)} {topic} messages; the Allan '
                         f'deviation needs >= {MIN_SAMPLES}')
        exact = stream.batch(int(index[0]), len(index))
        if sensor == 'gyroscope' and topic == '/imu/delta_angle':
            published, kind, truth = rows, 'increment', exact.increment
        elif sensor == 'gyroscope':
            published, kind, truth = rows[:, imu['angular_velocity']], 'rate', exact.rate
        else:
            published, kind = rows[:, imu['linear_acceleration']], 'rate'
            truth = exact.specific_force
        errors[sensor] = (published - truth, kind, float(np.max(np.abs(published))))
    config = (ImuErrorConfig.from_mapping(description.imu_errors)
              if description.imu_errors is not None else None)
    return f'bag {args.bag}', description.dt, config, errors


def _tacts(stamps: NDArray[np.int64], start_ns: int, dt_ns: int, bag: str,
           topic: str) -> NDArray[np.int64]:
    """Tact indices of ``stamps``: consecutive from the first, else ValueError."""
    offset = stamps - start_ns
    index = offset // dt_ns
    if np.any(offset % dt_ns) or np.any(np.diff(index) != 1) or index[0] < 1:
        raise refuse('bag', bag,
                     f"{topic} is not one gap-free run of tacts on its description's time grid "
                     '(a lossy or restarted run)')
    return index

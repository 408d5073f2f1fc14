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
from pathlib import Path
from typing import Any, Dict, List, Tuple

import numpy as np
from numpy.typing import NDArray
from qref_ros.checks import Refusal, refuse
from qref_ros.cli.settings import add_imu_options, add_model_options, number, resolve_imu

SENSORS = ('gyroscope', 'accelerometer')
TOPICS = {'delta_angle': 'imu/delta_angle', 'data_raw': 'imu/data_raw'}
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
    g.add_argument('--dt', type=number, help='offline: tact Δt, s (default 0.01)')
    g.add_argument('--duration', type=number,
                   help='offline: model time, s (default 2000; ≥ 10⁵ tacts read well)')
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
    """Compute, print and plot the Allan deviation of the IMU errors."""
    from qref_ros.imu.allan import allan_deviation, ConfiguredNoise, plot_allan, table_rows

    sensors = SENSORS if args.sensor == 'both' else (args.sensor,)
    if args.bag is not None:
        source, dt, config, errors = bag_errors(args, sensors)
    else:
        source, dt, config, errors = offline_errors(args, sensors)
    report: Dict[str, Any] = {'source': source, 'dt': dt, 'imu_errors': config.to_mapping()
                              if config is not None else None, 'sensors': {}}
    for sensor in sensors:
        series, kind = errors[sensor]
        result = allan_deviation(series, dt, sensor=sensor, kind=kind)
        configured = ConfiguredNoise.of(getattr(config, sensor), dt) if config else None
        entry = {**result.to_dict(), 'kind': kind,
                 'table': table_rows(result, configured), 'plot': None}
        if not args.no_plot:
            entry['plot'] = str(plot_allan(result, Path(args.out) / f'allan_{sensor}.png',
                                           configured))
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


Errors = Dict[str, Tuple[NDArray[np.float64], str]]
"""Sensor → (published − exact (n, 3), 'increment' or 'rate')."""


def offline_errors(args: argparse.Namespace, sensors: Tuple[str, ...]
                   ) -> Tuple[str, float, Any, Errors]:
    """Run the emulator's numbers offline (EmulatorCore with --imu) and take their errors."""
    from qref_ros.config import load_parameter_file
    from qref_ros.core.models import make_model, MODELS, PARAMETERS
    from qref_ros.core.timegrid import steps_for
    from qref_ros.stream.processors import EmulatorCore

    config = resolve_imu(args)
    if config is None:
        raise Refusal('BAG or --imu',
                      rule='give a bag to read, or --imu FILE|PRESET for an offline run')
    file = load_parameter_file(args.config) if args.config else {}
    name = args.model or file.get('model', 'precession')
    if name not in MODELS:
        raise refuse('model', name, f'must be one of {", ".join(MODELS)}')
    entry = MODELS[name]
    given = {k: getattr(args, k) for k in PARAMETERS if getattr(args, k, None) is not None}
    params = {**entry.defaults(), **{k: file[k] for k in entry.parameter_names if k in file},
              **{k: v for k, v in given.items() if k in entry.parameter_names}}
    dt = args.dt if args.dt is not None else 0.01
    duration = args.duration if args.duration is not None else 2000.0
    steps = steps_for(dt, duration)
    core = EmulatorCore(make_model(name, **params), dt, duration, start_ns=0,
                        imu_errors=config)
    parts: Dict[str, List[NDArray[np.float64]]] = {s: [] for s in sensors}
    for first in range(1, steps + 1, BATCH_TACTS):
        batch = core.batch(first, min(BATCH_TACTS, steps + 1 - first))
        if 'gyroscope' in parts:
            parts['gyroscope'].append(batch.increment - batch.tacts.increment)
        if 'accelerometer' in parts:
            parts['accelerometer'].append(batch.specific_force - batch.tacts.specific_force)
    kinds = {'gyroscope': 'increment', 'accelerometer': 'rate'}
    label = f'offline run: {name}, --imu {args.imu or "(--config)"}, seed {config.seed}'
    return label, dt, config, {s: (np.concatenate(parts[s]), kinds[s]) for s in sensors}


def bag_errors(args: argparse.Namespace, sensors: Tuple[str, ...]
               ) -> Tuple[str, float, Any, Errors]:
    """Return a bag's published values minus the exact ones its description regenerates."""
    from qref_ros.bag import iter_messages
    from qref_ros.bag.description import bag_description
    from qref_ros.core.tacts import GyroStream
    from qref_ros.imu.sensor_errors import ImuErrorConfig
    from qref_ros.stream import cdr

    offline = [k for k in ('imu', 'seed', 'model', 'config', 'dt', 'duration')
               if getattr(args, k, None) is not None]
    if offline:
        raise Refusal(f'--{offline[0]}',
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
                        gravity=description.gravity)
    errors: Errors = {}
    for sensor in sensors:
        topic = '/imu/data_raw' if sensor == 'accelerometer' else '/' + TOPICS[args.gyro_topic]
        stamps, rows = decoded[topic]
        index = _tacts(stamps, description.start_ns, stream.dt_ns, args.bag, topic)
        exact = stream.batch(int(index[0]), len(index))
        if sensor == 'gyroscope' and topic == '/imu/delta_angle':
            errors[sensor] = (rows - exact.increment, 'increment')
        elif sensor == 'gyroscope':
            errors[sensor] = (rows[:, imu['angular_velocity']] - exact.rate, 'rate')
        else:
            errors[sensor] = (rows[:, imu['linear_acceleration']] - exact.specific_force,
                              'rate')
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

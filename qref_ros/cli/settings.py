"""
Run settings of every command: model, algorithm, tact and span, resolved and checked.

Precedence: the command's defaults < ``--config`` (a ROS 2 parameter file) < the options
given. The model options are generated from the model registry (core.models.MODELS), so a new
model's parameters become options by its entry alone. Everything is checked here, before a
command starts work: bad input is one ValueError naming the option, its value and the rule.
The IMU error options (``add_imu_options``, ``resolve_imu``, ``resolve_lever_arm``) are
separate, so any command that drives an emulator (eval, record, run, a hardware-in-the-loop
command) adds them in one call.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any, Callable, Collection, Dict, Optional, TYPE_CHECKING

from qref_ros.checks import Refusal, refuse
from qref_ros.config import load_parameter_file, ros_scalar
from qref_ros.core.algorithms import ALGORITHMS, DEFAULT_ALGORITHM, make_algorithm
from qref_ros.core.codes import FRAMES
from qref_ros.core.drift import check_frame
from qref_ros.core.kinematics import check_lever_arm, LEVER_ARM_RULE, LeverArm, NO_LEVER_ARM
from qref_ros.core.models import make_model, MODELS, PARAMETERS
from qref_ros.core.timegrid import (check_end, check_stamps, stamp_ns_from_seconds, steps_for,
                                    tact_ns)
from qref_ros.runs.settings import DEFAULT_MODEL, RunSettings, Spelling

if TYPE_CHECKING:
    from qref_ros.imu.sensor_errors import ImuErrorConfig
    from qref_ros.imu.timing import TimingConfig

RUN_KEYS = ('model', 'algorithm', 'dt', 'duration', 'frame', 'normalize')
"""Run settings a --config file may set besides the model parameters."""
SEED_MAX = 2 ** 63 - 1
"""Largest seed: the emulator's ``seed`` is a ROS integer parameter (int64)."""
IMU_SOURCE_KEY = 'imu_errors'
"""The --config key (the emulator's parameter) naming an error file or preset."""
LEVER_ARM_KEY = 'lever_arm'
"""The --config key (the emulator's parameter) of where the IMU sits."""
IMU_FORMAT_KEY = 'imu_format'
"""The --config key (the emulator's parameter) naming that file's dialect."""


def number(text: str) -> float:
    """
    Parse a number as a ROS parameter file types one (config.ros_scalar: strtol, strtod).

    NaN and inf pass, so the check that refuses them names the option; ``1_000`` and
    ``0.5s`` are not numbers, and ``1e400`` or ``1e-400`` are beyond a double's range.
    """
    value = ros_scalar(text)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    try:
        python = float(text)
    except ValueError:
        python = None
    if python is not None and '_' not in text and text.strip() == text:
        raise argparse.ArgumentTypeError(
            f'{text!r} is not allowed: beyond the range of a double (±{sys.float_info.max:.3g}, '
            f'normal numbers from {sys.float_info.min:.3g})')
    raise argparse.ArgumentTypeError(f'{text!r} is not a number')


def positive(text: str) -> float:
    """Parse a finite float > 0."""
    value = number(text)
    if not value > 0.0 or value == math.inf:
        raise argparse.ArgumentTypeError(f'{text!r} is not allowed: must be a finite number > 0')
    return value


def option(name: str) -> str:
    """Return the command-line spelling of a setting: ``half_angle`` → ``--half-angle``."""
    return '--' + name.replace('_', '-')


GRID_HELP = '; a grid: START:STOP:NUM (inclusive) or a comma list'
"""Help suffix of an option that takes a grid of values (``qref sweep``)."""


def _value_type(name: str, grid: Collection[str]) -> Callable[[str], object]:
    """Parse a number, or keep the text of an option that takes a grid (parsed later)."""
    return str if name in grid else number


def add_model_options(parser: argparse.ArgumentParser, grid: Collection[str] = ()) -> None:
    """
    --model, --config and one option per model parameter of the registry.

    Options named in ``grid`` keep their text, for a grid of values parsed by the command.
    """
    g = parser.add_argument_group('model')
    g.add_argument('--model', help='; '.join(f'{e.name}: {e.description}'
                                             for e in MODELS.values())
                   + f' (default {DEFAULT_MODEL})')
    for p in PARAMETERS.values():
        unit = f' {p.unit}' if p.unit else ''
        g.add_argument(option(p.name), dest=p.name, type=_value_type(p.name, grid),
                       help=f'{p.description}, {p.rule()} (default {p.default:g}{unit})'
                       + (GRID_HELP if p.name in grid else ''))
    g.add_argument('--config', help='ROS 2 parameter file (e.g. config/paper_fig3.yaml); '
                   'options given here override it')


def add_run_options(parser: argparse.ArgumentParser, dt: float, duration: float,
                    grid: Collection[str] = ()) -> None:
    """
    Model, algorithm, tact and span options shared by eval, record, run and the rest.

    Options named in ``grid`` (model parameters, ``dt``, ``algorithm``) keep their text.
    """
    add_model_options(parser, grid)
    g = parser.add_argument_group('run')
    g.add_argument('--algorithm', help='; '.join(f'{name}: {spec.description}'
                                                 for name, spec in ALGORITHMS.items())
                   + f' (default {DEFAULT_ALGORITHM})'
                   + ('; a comma list or all' if 'algorithm' in grid else ''))
    g.add_argument('--dt', type=_value_type('dt', grid),
                   help=f'tact Δt, s (default {dt:g})' + (GRID_HELP if 'dt' in grid else ''))
    g.add_argument('--duration', type=number, help=f'model time, s (default {duration:g})')
    g.add_argument('--frame', help=f'error frame: {", ".join(FRAMES)} (default inertial)')
    g.add_argument('--normalize', action='store_const', const=True,
                   help='renormalise Λ after each update (the paper does not)')
    g.add_argument('--quiet', action='store_true', help='no progress bar')
    parser.set_defaults(run_defaults={'model': DEFAULT_MODEL, 'algorithm': DEFAULT_ALGORITHM,
                                      'dt': dt, 'duration': duration, 'frame': FRAMES[0],
                                      'normalize': False})


def resolve_run(args: argparse.Namespace, stamped: bool = False) -> RunSettings:
    """
    Resolve the run options (defaults < --config < command line); ValueError if bad.

    ``stamped``: the run publishes or records stamps, so Δt must be whole nanoseconds.
    A refusal names the option as given (``--dt``), or the --config file and its key.
    """
    given = {k: v for k, v in vars(args).items()
             if v is not None and (k in RUN_KEYS or k in PARAMETERS)}
    path = getattr(args, 'config', None)
    config = load_parameter_file(path) if path else {}
    from_config = frozenset(k for k in config
                            if k not in given and (k in RUN_KEYS or k in PARAMETERS))
    spelling = Spelling({k: option(k) for k in (*RUN_KEYS, *PARAMETERS)
                         if k not in from_config}, path, from_config)
    try:
        return _resolve(args.run_defaults, config, given, stamped, spelling)
    except ValueError as error:
        raise spelling.error(error) from None


def model_parameters(name: Any, config: Dict[str, Any], given: Dict[str, Any]
                     ) -> Dict[str, float]:
    """
    Return model ``name``'s parameters: its defaults, then a --config file's, then the options.

    A refusal names the model when it is not one, and an option the model does not take.
    """
    if not isinstance(name, str) or name not in MODELS:
        raise refuse('model', name, f'must be one of {", ".join(MODELS)}')
    entry = MODELS[name]
    foreign = sorted(k for k in PARAMETERS if k in given and k not in entry.parameter_names)
    if foreign:
        raise refuse(foreign[0], given[foreign[0]],
                     f'model {name!r} has no such parameter (its parameters are '
                     f'{", ".join(entry.parameter_names)})')
    return {**entry.defaults(), **{k: config[k] for k in entry.parameter_names if k in config},
            **{k: given[k] for k in entry.parameter_names if k in given}}


def _resolve(defaults: Dict[str, Any], config: Dict[str, Any], given: Dict[str, Any],
             stamped: bool, spelling: Spelling) -> RunSettings:
    settings = {**defaults, **{k: config[k] for k in RUN_KEYS if k in config},
                **{k: given[k] for k in RUN_KEYS if k in given}}
    name = settings['model']
    params = model_parameters(name, config, given)
    model = make_model(name, **params)
    if not isinstance(settings['normalize'], bool):
        raise refuse('normalize', settings['normalize'], 'must be true or false')
    if not isinstance(settings['algorithm'], str):
        raise refuse('algorithm', settings['algorithm'],
                     f'must be one of {", ".join(ALGORITHMS)}')
    algorithm = make_algorithm(settings['algorithm'], normalize=settings['normalize'])
    dt, duration = settings['dt'], settings['duration']
    if stamped:
        tact_ns(dt)
    steps = steps_for(dt, duration)
    frame = settings['frame']
    if not isinstance(frame, str):
        raise refuse('frame', frame, f'must be one of {", ".join(FRAMES)}')
    return RunSettings(str(name), dict(model.params), model, algorithm, float(dt),
                       float(duration), check_frame(frame), steps, spelling)


def seed_number(text: str) -> int:
    """Parse a seed: an integer in [0, 2⁶³ − 1]."""
    try:
        value = int(text, 10)
    except ValueError:
        value = -1
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f'{text!r} is not allowed: must be an integer in '
                                         f'[0, {SEED_MAX}]')
    return value


def lever_arm_text(text: str) -> LeverArm:
    """Parse ``X,Y,Z`` (m, body axes) as core.kinematics.check_lever_arm allows it."""
    try:
        return check_lever_arm([number(part) for part in text.split(',')], '--lever-arm')
    except (argparse.ArgumentTypeError, ValueError):
        raise argparse.ArgumentTypeError(
            f'{text!r} is not allowed: {LEVER_ARM_RULE}, written X,Y,Z') from None


def add_imu_options(parser: argparse.ArgumentParser) -> None:
    """--imu FILE|PRESET, --imu-format NAME, --seed N, --lever-arm X,Y,Z: the IMU of a run."""
    from qref_ros.imu.dialects import NAMES
    from qref_ros.imu.files import PRESETS

    g = parser.add_argument_group('IMU errors (docs/imu-errors.md)')
    g.add_argument('--imu', metavar='FILE|PRESET',
                   help='IMU error model: a description file in any dialect (an error file, '
                   'Kalibr, OpenVINS, EuRoC, Gazebo SDF, rotors, IMU-Simulator, gnss-ins-sim) '
                   'or a preset (' + ', '.join(PRESETS) + '); default: an ideal sensor')
    g.add_argument('--imu-format', choices=NAMES, metavar='NAME',
                   help="the dialect of --imu's file, when its content should not tell it: "
                   + ', '.join(NAMES))
    g.add_argument('--seed', type=seed_number, metavar='N',
                   help="seed of the error streams, an integer >= 0 (default: the file's)")
    g.add_argument('--lever-arm', type=lever_arm_text, metavar='X,Y,Z',
                   help='where the IMU sits from the rotation centre, body axes, m (write '
                   "--lever-arm=-0.3,0.2,0.1 for a negative x; default: the error file's "
                   'lever_arm, else 0,0,0)')


def resolve_imu(args: argparse.Namespace) -> Optional[ImuErrorConfig]:
    """
    Return the IMU error model of ``--imu``/``--seed`` (and --config); None: an ideal sensor.

    A --config file may name ``imu_errors`` (a file or preset) and set the emulator's nested
    error parameters (``gyroscope: {noise_density: …}``, ``seed``, ``magnetic_field``), which
    override that file's values; ``--imu`` replaces its ``imu_errors``, ``--seed`` every seed.
    Raises ValueError naming the option or key, its value and what is allowed.
    """
    from qref_ros.imu.files import config_from_parameters, load_imu_errors

    path = getattr(args, 'config', None)
    config = load_parameter_file(path) if path else {}
    source = getattr(args, 'imu', None)
    in_file = source is None and bool(config.get(IMU_SOURCE_KEY))
    if in_file:
        source = config[IMU_SOURCE_KEY]
        if not isinstance(source, str):
            raise refuse(IMU_SOURCE_KEY, source, 'must be an error file or a preset name'
                         ).within(f'--config {path!r}')
    flat = _imu_parameters(config)
    dialect = imu_format(args, config, source)
    seed = getattr(args, 'seed', None)
    if source is None and not flat:
        if seed is not None and not _has_timing(args, config):
            raise refuse('--seed', seed, 'needs --imu or --timing (an ideal sensor on time '
                         'draws no random numbers)')
        return None
    try:
        base = load_imu_errors(source, dialect=dialect) if source is not None else None
    except Refusal as refused:  # the file or preset itself: named as the user gave it
        if refused.name != 'imu' or refused.source:
            raise
        raise (refused.named({'imu': IMU_SOURCE_KEY}).within(f'--config {path!r}') if in_file
               else refused.named({'imu': '--imu'})) from None
    errors = config_from_parameters(flat, base)
    return errors if seed is None else errors.with_seed(seed)


def _has_timing(args: argparse.Namespace, config: Dict[str, Any]) -> bool:
    return getattr(args, 'timing', None) is not None or isinstance(config.get('timing'), dict)


def add_timing_option(parser: argparse.ArgumentParser) -> None:
    """Add --timing FILE: the sensor's timing faults (an error file's ``timing:`` section)."""
    parser.add_argument('--timing', metavar='FILE',
                        help="timing faults of the sensor: a file's timing: section (stamp "
                        'jitter, drops, duplicates, bursts, delay, clock offset, drift, jump; '
                        "docs/imu-errors.md); default: the --imu file's, else none")


def resolve_timing(args: argparse.Namespace,
                   errors: Optional[ImuErrorConfig]) -> Optional[TimingConfig]:
    """
    Return the timing faults of a run (None: every sample on time, once, stamped exactly).

    The ``timing:`` section of the --imu file (or of the --config's ``imu_errors`` file),
    over it the --config's ``timing:`` keys; ``--timing FILE`` replaces them all. One seed
    seeds the sensor: ``--seed``, else the error model's, else the timing file's.
    """
    from qref_ros.imu.files import load_timing, timing_from_section

    config = load_parameter_file(args.config) if getattr(args, 'config', None) else {}
    given = getattr(args, 'timing', None)
    if given is not None:
        timing = load_timing(given)
        if timing is None:
            raise refuse('--timing', given, 'the file has no timing: section')
    else:
        source = getattr(args, 'imu', None) or config.get(IMU_SOURCE_KEY)
        timing = load_timing(source, description=True) if isinstance(source, str) else None
        section = config.get('timing')
        if section is not None:
            if not isinstance(section, dict):
                raise refuse('timing', section, 'must be a mapping of timing keys '
                             '(docs/imu-errors.md)')
            base = timing.to_mapping() if timing is not None else {}
            try:
                timing = timing_from_section({**base, **section}, base.get('seed', 0))
            except Refusal as refused:
                raise refused.within(f'--config {args.config!r}') from None
    if timing is None or timing.is_ideal:
        return None
    seed = getattr(args, 'seed', None)
    seed = seed if seed is not None else errors.seed if errors is not None else None
    return timing if seed is None else timing.with_seed(seed)


def resolve_lever_arm(args: argparse.Namespace) -> LeverArm:
    """
    Return where the IMU sits (m, body axes), from the first of four sources that has it.

    --lever-arm, else --config's ``lever_arm``, else the ``lever_arm`` of the error file
    (--imu, or --config's ``imu_errors``), else the rotation centre.
    """
    from qref_ros.imu.files import load_lever_arm

    given = getattr(args, 'lever_arm', None)
    if given is not None:
        return given
    path = getattr(args, 'config', None)
    config = load_parameter_file(path) if path else {}
    if LEVER_ARM_KEY in config:
        try:
            return check_lever_arm(config[LEVER_ARM_KEY], LEVER_ARM_KEY)
        except Refusal as refused:
            raise refused.within(f'--config {path!r}') from None
    source = getattr(args, 'imu', None) or config.get(IMU_SOURCE_KEY)
    found = load_lever_arm(source) if isinstance(source, str) and source else None
    return found if found is not None else NO_LEVER_ARM


def imu_format(args: argparse.Namespace, config: Dict[str, Any],
               source: Optional[str]) -> Optional[str]:
    """Return the dialect of the IMU file: --imu-format, else a --config file's ``imu_format``."""
    given = getattr(args, 'imu_format', None)
    if given is None and config.get(IMU_FORMAT_KEY):
        given = config[IMU_FORMAT_KEY]
    if given is not None and source is None:
        raise refuse('--imu-format', given, 'needs --imu (the file it says the dialect of)')
    return given


def _imu_parameters(config: Dict[str, Any]) -> Dict[str, Any]:
    """Return the error parameters of a --config file, flat (``gyroscope.noise_density``)."""
    from qref_ros.imu.sensor_errors import SENSORS

    flat: Dict[str, Any] = {k: config[k] for k in ('seed', 'magnetic_field') if k in config}
    for sensor in SENSORS:
        section = config.get(sensor)
        if section is None:
            continue
        if not isinstance(section, dict):
            raise refuse(sensor, section, 'must be a mapping of error keys (docs/imu-errors.md)')
        flat.update({f'{sensor}.{key}': value for key, value in section.items()})
    return flat


def run_start_ns(run: RunSettings, text: Optional[str] = None,
                 name: str = '--start-time') -> int:
    """
    Return the stamp of tact 0 (``text`` in s since the epoch; 0 or None: now), checked.

    Every stamp of the run, start + n·Δt up to the last tact, must fit builtin_interfaces/Time;
    when the start is now, the refusal names the duration as the user gave it.
    """
    given = 0 if text is None else stamp_ns_from_seconds(name, text)
    start = given if given > 0 else time.time_ns()
    last = start + run.steps * tact_ns(run.dt)
    if given > 0:
        check_stamps(name, start, last)
    else:
        check_end(run.spelling.label('duration'), run.duration, start, last)
    return start

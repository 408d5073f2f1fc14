"""
Run settings of every command: model, algorithm, tact and span, resolved and checked.

Precedence: the command's defaults < ``--config`` (a ROS 2 parameter file) < the options
given. The model options are generated from the model registry (core.models.MODELS), so a new
model's parameters become options by its entry alone. Everything is checked here, before a
command starts work: bad input is one ValueError naming the option, its value and the rule.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
import time
from typing import Callable, Collection, Dict, Optional

from qref_ros.core.algorithms import (ALGORITHMS, CoefficientAlgorithm, DEFAULT_ALGORITHM,
                                      make_algorithm)
from qref_ros.core.checks import refuse
from qref_ros.core.drift import check_frame, FRAMES
from qref_ros.core.models import make_model, MODELS, PARAMETERS, ReferenceModel
from qref_ros.core.timegrid import stamp_ns_from_seconds, steps_for, tact_ns
from qref_ros.params import load_parameter_file

DEFAULT_MODEL = 'precession'
RUN_KEYS = ('model', 'algorithm', 'dt', 'duration', 'frame', 'normalize')
"""Run settings a --config file may set besides the model parameters."""


def number(text: str) -> float:
    """Parse a float; NaN and inf pass, so the check that refuses them names the option."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None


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


@dataclass(frozen=True)
class RunSettings:
    """Resolved and validated run options."""

    model_name: str
    params: Dict[str, float]
    model: ReferenceModel
    algorithm: CoefficientAlgorithm
    dt: float
    duration: float
    frame: str
    steps: int


def resolve_run(args: argparse.Namespace, stamped: bool = False) -> RunSettings:
    """
    Resolve the run options (defaults < --config < command line); ValueError if bad.

    ``stamped``: the run publishes or records stamps, so Δt must be whole nanoseconds.
    """
    given = {k: v for k, v in vars(args).items() if v is not None}
    config = load_parameter_file(args.config) if getattr(args, 'config', None) else {}
    settings = {**args.run_defaults, **{k: config[k] for k in RUN_KEYS if k in config},
                **{k: given[k] for k in RUN_KEYS if k in given}}
    name = settings['model']
    if name not in MODELS:
        raise refuse('model', name, f'must be one of {", ".join(MODELS)}')
    entry = MODELS[name]
    foreign = sorted(k for k in PARAMETERS if k in given and k not in entry.parameter_names)
    if foreign:
        raise ValueError(f'{foreign[0]} = {given[foreign[0]]!r} is not allowed for model '
                         f'{name!r}: its parameters are {", ".join(entry.parameter_names)}')
    params = {**entry.defaults(), **{k: config[k] for k in entry.parameter_names if k in config},
              **{k: given[k] for k in entry.parameter_names if k in given}}
    model = make_model(name, **params)
    if not isinstance(settings['normalize'], bool):
        raise refuse('normalize', settings['normalize'], 'must be true or false')
    algorithm = make_algorithm(settings['algorithm'], normalize=settings['normalize'])
    dt, duration = settings['dt'], settings['duration']
    if stamped:
        tact_ns(dt)
    steps = steps_for(dt, duration)
    return RunSettings(str(name), dict(model.params), model, algorithm, float(dt),
                       float(duration), check_frame(str(settings['frame'])), steps)


def make_run(model: str = DEFAULT_MODEL, params: Optional[Dict[str, float]] = None,
             dt: float = 0.01, duration: float = 10.0, algorithm: str = DEFAULT_ALGORITHM,
             normalize: bool = False, frame: str = FRAMES[0]) -> RunSettings:
    """Build RunSettings from Python values (registry defaults for parameters not given)."""
    if model not in MODELS:
        raise refuse('model', model, f'must be one of {", ".join(MODELS)}')
    values = {**MODELS[model].defaults(), **(params or {})}
    built = make_model(model, **values)
    tact_ns(dt)
    return RunSettings(model, dict(built.params), built,
                       make_algorithm(algorithm, normalize=normalize), float(dt),
                       float(duration), check_frame(frame), steps_for(dt, duration))


def start_stamp_ns(text: Optional[str], name: str = 'start_time') -> int:
    """Stamp of tact 0 in ns from seconds since the epoch as text (0 or None: now)."""
    stamp = 0 if text is None else stamp_ns_from_seconds(name, text)
    return stamp if stamp > 0 else time.time_ns()

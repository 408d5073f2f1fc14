"""
``qref imu show``: an IMU error model in the dialect of another tool, ready to paste there.

SOURCE is a preset (config/imu), a description file in any dialect, or a bag (the error model
of its run description). The output is the model written in ``--as``'s dialect, headed by
comments in that dialect's syntax: how the source was read, each conversion the writer made,
the model's figures per sample at the rate and as a bias-instability figure, and every term
the target cannot hold. Reading the output back gives the same model (docs/imu-errors.md,
"Dialects").
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, List, Optional, Tuple

from qref_ros.checks import Refusal, refuse
from qref_ros.cli.settings import positive


def register(commands: Any) -> None:
    """Add ``qref imu show`` to the ``qref`` parser."""
    from qref_ros.imu.dialects import NAMES

    imu = commands.add_parser('imu', help='IMU error models in the dialects of other tools')
    actions = imu.add_subparsers(dest='imu_command', required=True, parser_class=type(imu),
                                 metavar='show')
    show = actions.add_parser('show', help='write an IMU error model in another dialect')
    show.add_argument('source', metavar='SOURCE',
                      help='a preset, a description file (any dialect), or a bag')
    show.add_argument('--as', dest='dialect', choices=NAMES, default='qref', metavar='DIALECT',
                      help='the dialect to write: ' + ', '.join(NAMES) + ' (default qref)')
    show.add_argument('--rate', type=positive, metavar='HZ',
                      help="the sample rate the target states (Kalibr's update_rate, Gazebo's "
                      "update_rate, ...; default: the source's own, a bag's 1/Δt)")
    show.add_argument('--imu-format', choices=NAMES, metavar='NAME',
                      help="the dialect of SOURCE's file, when its content should not tell it")
    show.set_defaults(handler=show_command)


def show_command(args: argparse.Namespace) -> int:
    """Print SOURCE's error model in ``--as``'s dialect."""
    from qref_ros.imu.dialects import comment, DIALECTS, needs_rate, write_description
    from qref_ros.imu.dialects.base import model_notes

    label, reading_dialect, config, source_rate = read_source(args.source, args.imu_format)
    rate = args.rate if args.rate is not None else source_rate
    target = DIALECTS[args.dialect]
    if rate is None and needs_rate(args.dialect, config):
        raise Refusal('--rate', rule=f'{target.TITLE} states a sample rate and {label} has '
                      'none: give --rate HZ')
    written = write_description(config, args.dialect, rate)
    lines = [f'qref imu show: the IMU error model of {label}, as {target.TITLE}.']
    sections: List[Tuple[str, List[str]]] = [
        ('read from ' + (DIALECTS[reading_dialect].TITLE if reading_dialect else 'a bag'),
         list(DIALECTS[reading_dialect].READING) if reading_dialect else
         ["the run description's error model, as recorded"]),
        ('written', written.conversions),
        ('the model' + (f' at {rate:g} Hz' if rate else ''), model_notes(config, rate)),
        (f'not held by {target.TITLE} (left out)', written.not_held),
    ]
    for title, notes in sections:
        if notes:
            lines.append(f'{title}:')
            lines += [f'  - {note}' for note in notes]
    print(written.with_comments(comment(args.dialect, lines)), end='')
    return 0


def read_source(source: str, dialect: Optional[str]
                ) -> Tuple[str, Optional[str], Any, Optional[float]]:
    """Return (label, dialect read or None for a bag, model, rate) of a preset, file or bag."""
    from qref_ros.imu.files import load_description, PRESETS

    path = Path(source)
    if path.is_dir() or path.suffix == '.mcap':
        return _bag(source, dialect)
    reading = load_description(source, dialect)
    label = (f'preset {source}' if source in PRESETS and not path.exists()
             else repr(str(source)))
    return label, reading.dialect, reading.config, reading.rate_hz


def _bag(source: str, dialect: Optional[str]) -> Tuple[str, Optional[str], Any, float]:
    from qref_ros.bag.description import bag_description
    from qref_ros.imu.sensor_errors import ImuErrorConfig

    if dialect is not None:
        raise refuse('--imu-format', dialect, 'is for a description file; SOURCE is a bag')
    if not Path(source).exists():
        raise refuse('SOURCE', source, 'no such file, bag or preset')
    description = bag_description(source)
    if description is None:
        raise refuse('SOURCE', source, 'a bag without a run description (custom_data '
                     'qref_ros): it names no error model')
    if description.imu_errors is None:
        raise refuse('SOURCE', source, 'its run had an ideal sensor: no error model to show')
    return (f'bag {source!r}', None, ImuErrorConfig.from_mapping(description.imu_errors),
            1.0 / description.dt)

"""The live commands over DDS: ``qref run`` and ``qref hil``."""
from __future__ import annotations

import argparse
from pathlib import Path
import signal
import sys
from typing import Any, Dict, Optional, Tuple, TYPE_CHECKING

from qref_ros.checks import refuse
from qref_ros.cli.bags import add_bag_output
from qref_ros.cli.settings import (add_imu_options, add_run_options, number, positive, resolve_imu,
                                   resolve_run, RunSettings)
from qref_ros.core.reference import ALIGNMENTS
from qref_ros.runs.hil import THRESHOLDS
from qref_ros.runs.pipeline import RECORDER_IDLE_HELP

if TYPE_CHECKING:
    from qref_ros.runs.pipeline import PipelineOptions


def register(commands: Any) -> None:
    """Add the live subcommands to the ``qref`` parser."""
    run = commands.add_parser('run', help='the live ROS 2 pipeline over DDS')
    add_run_options(run, dt=0.01, duration=60.0)
    add_imu_options(run)
    run.add_argument('--clock', default='fast', choices=('realtime', 'fast'))
    run.add_argument('--rate-factor', type=positive, default=1.0,
                     help='realtime: model seconds per wall second')
    run.add_argument('--separate-processes', action='store_true',
                     help='integrator and evaluator in a process each (default: composed in one)')
    run.add_argument('--recorder-idle', action='store_true', help=RECORDER_IDLE_HELP)
    add_bag_output(run, required=False)
    run.set_defaults(handler=run_command)

    hil = commands.add_parser('hil', help='judge an outside attitude stack against the truth')
    add_run_options(hil, dt=0.005, duration=30.0)
    add_imu_options(hil)
    g = hil.add_argument_group('stack under test')
    g.add_argument('--estimate-topic', default='imu/data', help='its estimate (default imu/data)')
    g.add_argument('--estimate-type', default='Imu',
                   help='Imu, QuaternionStamped, PoseStamped, PoseWithCovarianceStamped, '
                   'Odometry (default Imu)')
    g.add_argument('--alignment', default='gravity', help='none, initial or gravity (default: '
                   'gravity, only the vertical is shared; heading free)')
    g.add_argument('--wait', type=positive, default=30.0,
                   help='s to wait for its publisher and subscription (default 30)')
    g.add_argument('--clock', default='realtime', choices=('realtime', 'fast'))
    g.add_argument('--rate-factor', type=positive, default=1.0,
                   help='realtime: model seconds per wall second')
    g = hil.add_argument_group('verdict (exit 0 when every given threshold holds, 1 if not)')
    for name, (_, meaning) in THRESHOLDS.items():
        g.add_argument('--' + name.replace('_', '-'), dest=name, type=number,
                       help=f'the largest {meaning} allowed')
    hil.add_argument('--recorder-idle', action='store_true', help=RECORDER_IDLE_HELP)
    hil.add_argument('--report', help='write the JSON report here')
    add_bag_output(hil, required=False)
    hil.set_defaults(handler=hil_command)


def run_command(args: argparse.Namespace) -> int:
    """Run the live ROS pipeline (qref_ros.runs.pipeline)."""
    from qref_ros.runs import pipeline

    return int(pipeline.run_pipeline(*resolve(args)))


def hil_command(args: argparse.Namespace) -> int:
    """Run ``qref hil``: 0 when every threshold holds, 1 when one fails or no stack came."""
    from qref_ros.runs import pipeline
    from qref_ros.runs.hil import HilOptions, HilSession

    settings = resolve_run(args, stamped=True)
    options = HilOptions(
        emulator_extra=_imu_parameters(args),
        estimate_topic=args.estimate_topic, estimate_type=args.estimate_type,
        alignment=args.alignment, wait_s=args.wait, clock=args.clock,
        rate_factor=args.rate_factor, bag=Path(args.bag or 'out/qref_hil'),
        overwrite=args.overwrite, recorder_idle=args.recorder_idle,
        thresholds={k: getattr(args, k) for k in THRESHOLDS if getattr(args, k) is not None})
    if options.alignment not in ALIGNMENTS:
        raise refuse('--alignment', options.alignment, f'must be one of {", ".join(ALIGNMENTS)}')
    previous = {s: signal.signal(s, lambda signum, frame: pipeline.SIGNALS.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with HilSession(settings, options) as session:
            report = session.run()
    except RuntimeError as error:
        print(f'qref hil: error: {error}', file=sys.stderr)
        return 1
    except pipeline.Interrupted:
        print('qref hil: interrupted; the bag holds what was recorded', file=sys.stderr)
        return 128 + (pipeline.SIGNALS[0] if pipeline.SIGNALS else signal.SIGINT)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if args.report:
        Path(args.report).write_text(report.to_json() + '\n', encoding='utf-8')
    print(f'bag               {report.bag}')
    if report.plot:
        print(f'plot              {report.plot}')
    print(f'qref hil: {report.verdict()}')
    return 0 if report.passed else 1


def resolve(args: argparse.Namespace, emulator_extra: Optional[Dict[str, object]] = None
            ) -> Tuple[RunSettings, 'PipelineOptions']:
    """
    Return the run settings and pipeline options of parsed ``qref run`` arguments.

    The IMU error model (--imu, --seed) reaches the emulator as its nested parameters
    (imu.files.parameters_from_config: every key, so the node builds the same model).
    """
    from qref_ros.runs.pipeline import PipelineOptions

    run = resolve_run(args, stamped=True)
    imu = _imu_parameters(args)
    return run, PipelineOptions(
        clock=args.clock, rate_factor=args.rate_factor, bag=Path(args.bag or 'out/qref_run'),
        overwrite=args.overwrite, quiet=args.quiet,
        emulator_extra={**imu, **(emulator_extra or {})},
        compose=not getattr(args, 'separate_processes', False),
        recorder_idle=bool(getattr(args, 'recorder_idle', False)))


def _imu_parameters(args: argparse.Namespace) -> Dict[str, object]:
    """Return the emulator's nested parameters of --imu/--seed (none: the ideal sensor)."""
    from qref_ros.imu.files import parameters_from_config

    errors = resolve_imu(args)
    return {} if errors is None else parameters_from_config(errors)

"""The live commands over DDS: ``qref run`` and ``qref hil``."""
from __future__ import annotations

import argparse
from typing import Any, Dict, Optional, Tuple

from qref_ros.checks import named_path, Refusal
from qref_ros.cli.bags import add_bag_output
from qref_ros.cli.settings import (add_imu_options, add_run_options, add_timing_option, number,
                                   positive, resolve_imu, resolve_lever_arm, resolve_run,
                                   resolve_timing)
from qref_ros.core.reference import ALIGNMENTS
from qref_ros.ros.topics import ESTIMATE_TYPES
from qref_ros.runs.hil import CLOCKS, DEFAULT_THRESHOLDS, THRESHOLDS
from qref_ros.runs.pipeline import PipelineOptions
from qref_ros.runs.processes import default_bag, RECORDER_IDLE_HELP
from qref_ros.runs.settings import RunSettings
from qref_ros.signals import noted

CLOCK_HELP = ('realtime: tact n goes out at start + n·Δt/rate-factor on the wall clock, '
              'stamped with the wall clock; fast: as fast as the nodes take them')
PLAY_FIXED = ('model', 'dt', 'duration', 'config', 'imu', 'seed', 'lever_arm', 'timing',
              'algorithm', 'normalize')
"""What ``qref hil --play`` takes from the played bag, refused as an option."""
HIL_NAMES = {'estimate_type': '--estimate-type', 'alignment': '--alignment', 'clock': '--clock',
             'play': '--play',
             'wait_s': '--wait', 'rate_factor': '--rate-factor',
             **{name: '--' + name.replace('_', '-') for name in THRESHOLDS}}
"""HilOptions' names → the ``qref hil`` options that set them."""


def register(commands: Any) -> None:
    """Add the live subcommands to the ``qref`` parser."""
    run = commands.add_parser('run', help='the live ROS 2 pipeline over DDS')
    add_run_options(run, dt=0.01, duration=60.0)
    add_imu_options(run)
    add_timing_option(run)
    run.add_argument('--clock', default='fast', choices=CLOCKS, help=CLOCK_HELP + ' (default '
                     'fast)')
    run.add_argument('--rate-factor', type=positive, default=1.0,
                     help='realtime: model seconds per wall second (default 1)')
    run.add_argument('--separate-processes', action='store_true',
                     help='integrator and evaluator in a process each (default: composed in one)')
    run.add_argument('--recorder-idle', action='store_true', help=RECORDER_IDLE_HELP)
    add_bag_output(run, required=False, default='out/qref_run_<UTC date-time>, new each run')
    run.set_defaults(handler=run_command)

    hil = commands.add_parser('hil', help='judge an outside attitude stack against the truth')
    add_run_options(hil, dt=0.005, duration=30.0)
    add_imu_options(hil)
    add_timing_option(hil)
    g = hil.add_argument_group('stack under test')
    g.add_argument('--estimate-topic', default='imu/data',
                   help='the topic its estimate comes on (default imu/data)')
    g.add_argument('--estimate-type', default='Imu',
                   help=f'the estimate\'s type: {", ".join(ESTIMATE_TYPES)} (default Imu)')
    g.add_argument('--alignment', default='gravity',
                   help=f'{", ".join(ALIGNMENTS)}: what frame the estimate shares with the truth '
                   '(default gravity: only the vertical, the heading is free)')
    g.add_argument('--wait', type=positive, default=30.0,
                   help='s to wait for its publisher and subscription (default 30)')
    g.add_argument('--clock', default='realtime', choices=CLOCKS,
                   help=CLOCK_HELP + ' (default realtime)')
    g.add_argument('--rate-factor', type=positive, default=1.0,
                   help='realtime: model seconds per wall second (default 1)')
    g.add_argument('--play', metavar='BAG',
                   help='play a bag written by qref_ros (qref record, run, hil) to the stack '
                   'instead of running the emulator, restamped to now; the model, run, IMU '
                   'and timing options come from its run description')
    g = hil.add_argument_group('verdict (exit 0 when every threshold holds, 1 if not)')
    for name, (_, meaning, unit) in THRESHOLDS.items():
        default = DEFAULT_THRESHOLDS.get(name)
        g.add_argument('--' + name.replace('_', '-'), dest=name, type=number, metavar=unit.upper(),
                       help=f'fail when the {meaning} exceeds this, {unit}'
                       + (f' (default {default:g})' if default is not None else ''))
    hil.add_argument('--recorder-idle', action='store_true', help=RECORDER_IDLE_HELP)
    hil.add_argument('--report', metavar='FILE',
                     help='write the JSON report here (checked before the run)')
    add_bag_output(hil, required=False, default='out/qref_hil_<UTC date-time>, new each run')
    hil.set_defaults(handler=hil_command)


def run_command(args: argparse.Namespace) -> int:
    """Run the live ROS pipeline (qref_ros.runs.pipeline)."""
    from qref_ros.runs import pipeline

    return int(pipeline.run_pipeline(*resolve(args)))


def hil_options(args: argparse.Namespace) -> Any:
    """Return the HilOptions of parsed ``qref hil`` arguments; a refusal names the option."""
    from qref_ros.runs.hil import HilOptions

    given = {k: getattr(args, k) for k in THRESHOLDS if getattr(args, k) is not None}
    if args.play is not None:
        from qref_ros.core.models import PARAMETERS

        fixed = [k for k in (*PLAY_FIXED, *PARAMETERS) if getattr(args, k, None) is not None]
        if fixed:
            raise Refusal(f'--{fixed[0].replace("_", "-")}',
                          rule="--play takes it from the played bag's run description")
    errors = resolve_imu(args)
    try:
        return HilOptions(
            emulator_extra=_imu_parameters(args, errors), timing=resolve_timing(args, errors),
            estimate_topic=args.estimate_topic,
            estimate_type=args.estimate_type, alignment=args.alignment, wait_s=args.wait,
            clock=args.clock, rate_factor=args.rate_factor,
            bag=None if args.bag is None else named_path('--bag', args.bag),
            overwrite=args.overwrite, recorder_idle=args.recorder_idle,
            thresholds={**DEFAULT_THRESHOLDS, **given},
            report=None if args.report is None else named_path('--report', args.report),
            play=None if args.play is None else named_path('--play', args.play))
    except Refusal as refused:
        raise refused.named(HIL_NAMES) from None


def hil_command(args: argparse.Namespace) -> int:
    """Run ``qref hil``: 0 when every threshold holds, 1 when one fails or no stack came."""
    from qref_ros.runs.hil import HilFailed, HilSession

    settings = resolve_run(args, stamped=True)
    options = hil_options(args)
    with noted() as signals:
        session = HilSession(settings, options, signals)
        try:
            with session:
                report = session.run()
        except HilFailed as failed:
            report = failed.report
    print(f'bag               {report.bag}')
    if report.plot:
        print(f'plot              {report.plot}')
    if options.report is not None:
        print(f'report            {options.report}')
    print(f'qref hil: {report.verdict()}')
    if report.interrupted:
        return 130 if report.interrupted == 'SIGINT' else 143
    return 0 if report.passed else 1


def resolve(args: argparse.Namespace, emulator_extra: Optional[Dict[str, object]] = None
            ) -> Tuple[RunSettings, PipelineOptions]:
    """
    Return the run settings and pipeline options of parsed ``qref run`` arguments.

    The IMU error model (--imu, --seed) reaches the emulator as its nested parameters
    (imu.files.parameters_from_config: every key, so the node builds the same model), the
    lever arm resolved here as its ``lever_arm``, the timing faults (--timing) as its
    ``timing.<key>`` parameters.
    """
    run = resolve_run(args, stamped=True)
    errors = resolve_imu(args)
    timing = resolve_timing(args, errors)
    imu = {**_imu_parameters(args, errors), **(timing.parameters() if timing is not None else {})}
    return run, PipelineOptions(
        clock=args.clock, rate_factor=args.rate_factor,
        bag=default_bag('qref_run') if args.bag is None else named_path('--bag', args.bag),
        overwrite=args.overwrite, quiet=args.quiet,
        emulator_extra={**imu, **(emulator_extra or {})}, timing=timing,
        compose=not getattr(args, 'separate_processes', False),
        recorder_idle=bool(getattr(args, 'recorder_idle', False)))


def _imu_parameters(args: argparse.Namespace, errors: Any) -> Dict[str, object]:
    """
    Return the emulator's parameters of the error model ``errors`` and of --lever-arm.

    None for an ideal sensor at the rotation centre.
    """
    from qref_ros.imu.files import parameters_from_config

    lever_arm = resolve_lever_arm(args)
    return {**({} if errors is None else parameters_from_config(errors)),
            **({'lever_arm': list(lever_arm)} if any(lever_arm) else {})}

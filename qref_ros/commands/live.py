"""The live commands over DDS: ``qref run``."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, TYPE_CHECKING

from qref_ros.commands.bags import add_bag_output
from qref_ros.settings import (add_imu_options, add_run_options, positive, resolve_imu,
                               resolve_run, RunSettings)

if TYPE_CHECKING:
    from qref_ros.pipeline import PipelineOptions


def register(commands: Any) -> None:
    """Add the live subcommands to the ``qref`` parser."""
    run = commands.add_parser('run', help='the live ROS 2 pipeline over DDS')
    add_run_options(run, dt=0.01, duration=60.0)
    add_imu_options(run)
    run.add_argument('--clock', default='fast', choices=('realtime', 'fast'))
    run.add_argument('--rate-factor', type=positive, default=1.0,
                     help='realtime: model seconds per wall second')
    add_bag_output(run, required=False)
    run.set_defaults(handler=run_command)


def run_command(args: argparse.Namespace) -> int:
    """Run the live ROS pipeline (qref_ros.pipeline)."""
    from qref_ros import pipeline

    return int(pipeline.run_pipeline(*resolve(args)))


def resolve(args: argparse.Namespace, emulator_extra: Optional[Dict[str, object]] = None
            ) -> Tuple[RunSettings, 'PipelineOptions']:
    """
    Return the run settings and pipeline options of parsed ``qref run`` arguments.

    The IMU error model (--imu, --seed) reaches the emulator as its nested parameters
    (imu_config.parameters_from_config: every key, so the node builds the same model).
    """
    from qref_ros.imu_config import parameters_from_config
    from qref_ros.pipeline import PipelineOptions

    run = resolve_run(args, stamped=True)
    errors = resolve_imu(args)
    imu = {} if errors is None else parameters_from_config(errors)
    return run, PipelineOptions(
        clock=args.clock, rate_factor=args.rate_factor, bag=Path(args.bag or 'out/qref_run'),
        overwrite=args.overwrite, quiet=args.quiet,
        emulator_extra={**imu, **(emulator_extra or {})})

"""Offline commands: ``qref eval``, ``table``, ``figures`` and ``rates``."""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import Any, Dict

import numpy as np

from qref_ros.commands.ui import progress, summary_lines, warn_wrap
from qref_ros.core.algorithms import algorithm_names, DEFAULT_ALGORITHM
from qref_ros.core.checks import refuse
from qref_ros.core.drift import RAD_S_TO_DEG_H
from qref_ros.settings import (add_imu_options, add_run_options, number, positive,
                               resolve_imu, resolve_run)

PAPER_FIGURES = (1, 2, 3, 4)


def register(commands: Any) -> None:
    """Add the offline subcommands to the ``qref`` parser."""
    from qref_ros.figures import DEFAULT_DT_S, DEFAULT_DURATION_S

    rates = commands.add_parser('rates', help='body rates of the paper figures 1-4')
    rates.add_argument('--duration', type=positive, default=2000.0, help='model time, s')
    rates.add_argument('--step', type=positive, default=100.0, help='table step, s')
    rates.set_defaults(handler=rates_command)

    ev = commands.add_parser('eval', help='drift of one algorithm on one model (offline)')
    add_run_options(ev, dt=1.0, duration=20000.0)
    add_imu_options(ev)
    ev.add_argument('--json', action='store_true', help='one JSON object on stdout')
    ev.set_defaults(handler=eval_command)

    table = commands.add_parser('table', help='drift table of the four paper cases')
    table.add_argument('--algorithm', default=DEFAULT_ALGORITHM, help='registry algorithm')
    table.add_argument('--dt', type=number, default=DEFAULT_DT_S, help='tact, s')
    table.add_argument('--duration', type=number, default=DEFAULT_DURATION_S,
                       help='model time, s')
    table.add_argument('--json', action='store_true', help='a JSON list on stdout')
    table.set_defaults(handler=table_command)

    fig = commands.add_parser('figures', help='paper figures 1-8, summary.md and .csv')
    fig.add_argument('--out', required=True, help='output directory')
    fig.add_argument('--dt', type=number, default=DEFAULT_DT_S, help='tact, s')
    fig.add_argument('--duration', type=number, default=DEFAULT_DURATION_S,
                     help='model time, s')
    fig.add_argument('--quiet', action='store_true', help='no progress lines')
    fig.set_defaults(handler=figures_command)


def eval_command(args: argparse.Namespace) -> int:
    """
    Run one offline experiment and print its drift summary.

    With ``--imu`` the increments carry that sensor's errors, and the same algorithm also runs
    on the ideal sensor, so the summary shows the drift with errors, the algorithm's own drift
    and the sensor's part (their difference).
    """
    from qref_ros.core.experiment import run_experiment

    run = resolve_run(args)
    errors = resolve_imu(args)
    runs = [('with sensor errors', errors)] if errors is not None else []
    results = []
    for label, config in runs + [('ideal sensor', None)]:
        bar = progress(args, 'eval' if config is None else 'eval (sensor errors)')
        try:
            results.append(run_experiment(run.model, run.algorithm, run.dt, run.duration,
                                          frame=run.frame, progress=bar, imu_errors=config))
        finally:
            if bar is not None:
                bar.close()
    result, ideal = results[0], results[-1]
    s = result.summary
    sensor = np.subtract(s.drift_rate_rad_s, ideal.summary.drift_rate_rad_s)
    if args.json:
        report = {
            'model': run.model_name, 'params': run.params, 'algorithm': run.algorithm.name,
            'dt': run.dt, 'duration': run.duration, 'steps': s.steps,
            **_drift_keys(result), 'elapsed_s': result.elapsed_s,
            'steps_per_s': result.steps_per_s}
        if errors is not None:  # an ideal run keeps the keys it always had
            report['imu_errors'] = errors.to_mapping()
            report['ideal'] = {**_drift_keys(ideal), 'elapsed_s': ideal.elapsed_s,
                               'steps_per_s': ideal.steps_per_s}
            report['sensor_drift_rate_rad_s'] = sensor.tolist()
            report['sensor_drift_rate_deg_h'] = float(np.linalg.norm(sensor)) * RAD_S_TO_DEG_H
        print(json.dumps(report))
    else:
        params = ', '.join(f'{k} = {v:g}' for k, v in run.params.items())
        print(f'model             {run.model_name} ({params})')
        print(f'algorithm         {run.algorithm.name}'
              f'{" (normalised)" if run.algorithm.normalize else ""}, {run.frame} frame')
        print(f'dt, duration      {run.dt:g} s, {run.duration:g} s ({s.steps} steps)')
        if errors is not None:
            print(f'sensor            {args.imu or "--config"}, seed {errors.seed} '
                  '(gyroscope errors; the error is taken against the exact truth)')
        for (label, _), item in zip(runs + [('ideal sensor', None)], results):
            if errors is not None:
                suffix = ": the algorithm's own drift" if item is ideal else ''
                print(f'{label}{suffix}')
            print('\n'.join(summary_lines(item.summary)))
            print(f'  speed             {item.steps_per_s:,.0f} steps/s '
                  f'({item.elapsed_s:.3f} s)')
        if errors is not None:
            rate = ', '.join(f'{x:.6e}' for x in sensor)
            print("the sensor's part (with errors − ideal)")
            print(f'  drift rate        [{rate}] rad/s')
            print(f'  |drift rate|      {float(np.linalg.norm(sensor)) * RAD_S_TO_DEG_H:.6e} '
                  'deg/h')
    warn_wrap('eval', s)
    return 0


def _drift_keys(result: Any) -> Dict[str, Any]:
    """Return the drift keys of ``qref eval --json`` for one run."""
    s = result.summary
    return {'drift_rate_rad_s': list(s.drift_rate_rad_s),
            'drift_rate_deg_h': s.drift_rate_deg_h, 'max_error_rad': s.max_error_rad,
            'final_error_rad': list(s.final_error_rad),
            'harmonic_amplitude_rad': s.harmonic_amplitude_rad}


def rates_command(args: argparse.Namespace) -> int:
    """Print the body rates of the paper's figures 1–4 as tables."""
    from qref_ros.figures import paper_case

    times = np.arange(0.0, args.duration + 0.5 * args.step, args.step)
    for figure in PAPER_FIGURES:
        case = paper_case(figure)
        model = case.model()
        rates = model.angular_velocity(times)
        print(f'Figure {figure}: model {case.model_name}, '
              + ', '.join(f'{k} = {v:g}' for k, v in model.params.items()))
        print(f'{"t, s":>8} {"w1, rad/s":>12} {"w2, rad/s":>12} {"w3, rad/s":>12} '
              f'{"|w|, rad/s":>12}')
        for t, w in zip(times, rates):
            print(f'{t:8.0f} {w[0]:12.6f} {w[1]:12.6f} {w[2]:12.6f} {np.linalg.norm(w):12.6f}')
        print()
    return 0


def table_command(args: argparse.Namespace) -> int:
    """Print the drift table of the four paper cases for one algorithm."""
    from qref_ros import figures
    from qref_ros.core.timegrid import steps_for

    if args.algorithm not in algorithm_names():
        raise refuse('algorithm', args.algorithm, f'must be one of {", ".join(algorithm_names())}')
    steps_for(args.dt, args.duration)
    rows = figures.drift_table([args.algorithm], args.dt, args.duration)
    if args.json:
        print(json.dumps([{'figure': r.case.figure + 4, 'model': r.case.model_name,
                           'params': r.case.params, 'algorithm': r.algorithm, 'dt': r.dt,
                           'duration': r.duration, **r.summary.as_dict(),
                           'growth_ratio': figures.growth_ratio(r.summary),
                           'looks': figures.verdict(r.summary)} for r in rows]))
        return 0
    print(f'Drift of {args.algorithm} on the paper cases, dt = {args.dt:g} s, '
          f'duration = {args.duration:g} s, inertial error vector φ')
    print(f'{"fig":>3}  {"drift rate x, y, z (rad/s)":^38}  {"|rate| deg/h":>12}  '
          f'{"harmonic rad":>12}  {"max err rad":>11}  {"growth":>7}  looks')
    for r in rows:
        s = r.summary
        rate = ' '.join(f'{x:12.4e}' for x in s.drift_rate_rad_s)
        print(f'{r.case.figure + 4:>3}  {rate}  {s.drift_rate_deg_h:12.4e}  '
              f'{s.harmonic_amplitude_rad:12.4e}  {s.max_error_rad:11.4e}  '
              f'{figures.growth_ratio(s):7.3g}  {figures.verdict(s)}')
    print('growth = |drift rate|·duration / harmonic amplitude: > '
          f'{figures.GROWING_RATIO:g} growing, < {figures.HARMONIC_RATIO:g} harmonic. Cases: '
          + '; '.join(f'{c.figure + 4}: {c.label()}' for c in figures.paper_cases()))
    return 0


def figures_command(args: argparse.Namespace) -> int:
    """Write the paper's figures 1–8 and the summary files."""
    from qref_ros import figures
    from qref_ros.core.timegrid import steps_for

    out = Path(args.out)
    steps_for(args.dt, args.duration)
    if out.exists() and not out.is_dir():
        raise refuse('--out', str(out), 'must be a directory (it is a file)')

    def report(name: str) -> None:
        if not args.quiet:
            print(f'wrote {out / name}', file=sys.stderr)

    for path in figures.write_figures(out, args.dt, args.duration, progress=report):
        print(path)
    return 0

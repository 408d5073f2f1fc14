"""Offline commands: ``qref eval``, ``table``, ``figures`` and ``rates``."""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import sys
import tempfile
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
from qref_ros.checks import output_directory, Refusal, refuse
from qref_ros.cli.settings import (add_imu_options, add_run_options, number, positive, resolve_imu,
                                   resolve_run)
from qref_ros.cli.ui import progress, summary_lines, warn_wrap
from qref_ros.core.algorithms import algorithm_names, DEFAULT_ALGORITHM
from qref_ros.core.drift import RAD_S_TO_DEG_H
from qref_ros.signals import Interrupted, noted

PAPER_FIGURES = (1, 2, 3, 4)
MAX_RATE_ROWS = 10 ** 6
"""Most rows ``qref rates`` prints per figure."""
STAGING_PREFIX = '.qref-figures-'
"""``qref figures`` writes into a hidden directory of this name in --out, then moves."""


def register(commands: Any) -> None:
    """Add the offline subcommands to the ``qref`` parser."""
    from qref_ros.studies.paper import DEFAULT_DT_S, DEFAULT_DURATION_S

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
    fig = commands.add_parser('figures', help='paper figures 1-8, summary.md and .csv')
    fig.add_argument('--out', required=True, help='output directory')
    for parser in (table, fig):
        parser.add_argument('--dt', type=number, default=DEFAULT_DT_S,
                            help=f'tact, s (default {DEFAULT_DT_S:g})')
        parser.add_argument('--duration', type=number, default=DEFAULT_DURATION_S,
                            help=f'model time, s (default {DEFAULT_DURATION_S:g})')
    table.add_argument('--json', action='store_true', help='a JSON list on stdout')
    table.set_defaults(handler=table_command)
    fig.add_argument('--quiet', action='store_true', help='no progress lines')
    fig.set_defaults(handler=figures_command)


def eval_command(args: argparse.Namespace) -> int:
    """
    Run one offline experiment and print its drift summary.

    With ``--imu`` the increments carry that sensor's errors, and the same algorithm also runs
    on the ideal sensor, so the summary shows the drift with errors, the algorithm's own drift
    and the sensor's part (their difference).
    """
    from qref_ros.core.experiment import check_run_length, run_experiment
    from qref_ros.imu.chain import GyroErrorChain

    run = resolve_run(args)
    errors = resolve_imu(args)
    try:
        check_run_length(run.algorithm, run.dt, run.duration)
    except ValueError as error:
        raise run.spelling.error(error) from None
    runs = [('with sensor errors', errors)] if errors is not None else []
    results = []
    for label, config in runs + [('ideal sensor', None)]:
        bar = progress(args, 'eval' if config is None else 'eval (sensor errors)')
        try:
            chain = GyroErrorChain(config) if config is not None else None
            results.append(run_experiment(run.model, run.algorithm, run.dt, run.duration,
                                          frame=run.frame, progress=bar, gyro_errors=chain))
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


def _span(args: argparse.Namespace) -> int:
    """Check --dt and --duration of table and figures; return the steps of one run."""
    from qref_ros.core.timegrid import steps_for

    try:
        return steps_for(args.dt, args.duration)
    except Refusal as error:
        raise error.named({'dt': '--dt', 'duration': '--duration'}) from None


def _rate_times(duration: float, step: float) -> Any:
    """Return the table times 0, step, … ≤ duration, after checking the row count."""
    from qref_ros.core.timegrid import MAX_DURATION_S

    if duration > MAX_DURATION_S:
        raise refuse('--duration', duration, f'must be at most {MAX_DURATION_S:.0f} s')
    rows = duration / step + 1
    if rows > MAX_RATE_ROWS:
        raise refuse('--step', step, f'gives {rows:.3g} rows over --duration = {duration:g} s;'
                     f' at most {MAX_RATE_ROWS} are allowed')
    return np.arange(0.0, duration + 0.5 * step, step)


def rates_command(args: argparse.Namespace) -> int:
    """Print the body rates of the paper's figures 1–4 as tables."""
    from qref_ros.studies.paper import paper_case

    times = _rate_times(args.duration, args.step)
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
    from qref_ros.core.drift import growth_ratio
    from qref_ros.studies import paper

    if args.algorithm not in algorithm_names():
        raise refuse('--algorithm', args.algorithm,
                     f'must be one of {", ".join(algorithm_names())}')
    _span(args)
    rows = paper.drift_table([args.algorithm], args.dt, args.duration)
    if args.json:
        print(json.dumps([{'figure': r.case.figure + 4, 'model': r.case.model_name,
                           'params': r.case.params, 'algorithm': r.algorithm, 'dt': r.dt,
                           'duration': r.duration, **r.summary.as_dict(),
                           'growth_ratio': growth_ratio(r.summary),
                           'looks': paper.verdict(r.summary)} for r in rows]))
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
              f'{growth_ratio(s):7.3g}  {paper.verdict(s)}')
    print('growth = |drift rate|·duration / harmonic amplitude: > '
          f'{paper.GROWING_RATIO:g} growing, < {paper.HARMONIC_RATIO:g} harmonic. Cases: '
          + '; '.join(f'{c.figure + 4}: {c.label()}' for c in paper.paper_cases()))
    return 0


def figures_command(args: argparse.Namespace) -> int:
    """
    Write the paper's figures 1–8 and the summary files.

    Everything is written into a hidden directory in --out first and moved into place at
    the end, so a failure or a signal leaves --out as it was (SIGINT/SIGTERM during the move
    let it finish).
    """
    from qref_ros.studies import figures, paper

    _span(args)
    out = output_directory('--out', args.out)
    _refuse_in_the_way(args.out, out, figures.output_names(paper.paper_cases()))
    created = _first_missing(out)
    out.mkdir(parents=True, exist_ok=True)
    staging: Optional[Path] = None
    moved: List[Path] = []
    try:
        staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out))
        written = figures.write_figures(staging, args.dt, args.duration)
        _refuse_in_the_way(args.out, out, [p.name for p in written])  # again: time has passed
        with noted() as signals:
            for path in written:
                os.replace(path, out / path.name)
                moved.append(out / path.name)
        if signals:
            raise Interrupted(signals[0], f'the {len(moved)} files in {out} are complete')
    except OSError as error:  # a failure during the work (a full disk): exit 1, not 2
        raise OSError(error.errno, f'writing in --out {args.out!r} failed ({error.strerror}); '
                      'it is left as it was') from None
    finally:
        with noted():
            _clean_up(staging, out if not moved else None, created)
    for path in moved:
        if not args.quiet:
            print(f'wrote {path}', file=sys.stderr)
        print(path)
    return 0


def _refuse_in_the_way(given: str, out: Path, names: Sequence[str]) -> None:
    """Refuse ``--out`` when one of ``names`` there is not a regular file (a directory…)."""
    in_the_way = [name for name in names
                  if os.path.lexists(out / name) and not (out / name).is_file()]
    if in_the_way:
        raise refuse('--out', given, f'{", ".join(in_the_way)} there '
                     f'{"is" if len(in_the_way) == 1 else "are"} not a regular file; not '
                     'replacing it')


def _first_missing(path: Path) -> Optional[Path]:
    """Return the highest level of ``path`` that does not exist yet (None if it exists)."""
    missing = None
    for level in (path, *path.parents):
        if os.path.lexists(level):
            break
        missing = level
    return missing


def _clean_up(staging: Optional[Path], out: Optional[Path], created: Optional[Path]) -> None:
    """Remove the staging directory and, when nothing was moved, the levels created."""
    if staging is not None:
        shutil.rmtree(staging, ignore_errors=True)
    if out is None or created is None:
        return
    for level in (out, *out.parents):
        try:
            level.rmdir()
        except OSError:
            return
        if level == created:
            return

"""Sweep commands: ``qref sweep`` (a grid of cases) and ``qref worst`` (the worst motion)."""
from __future__ import annotations

import argparse
from contextlib import nullcontext
import json
from pathlib import Path
import re
import sys
import time
from typing import Any, Callable, Dict, List, Sequence, Tuple

from qref_ros.checks import refuse
from qref_ros.cli.settings import add_run_options, number, option, positive, resolve_run
from qref_ros.cli.ui import Progress
from qref_ros.core.algorithms import ALGORITHMS, DEFAULT_ALGORITHM
from qref_ros.core.drift import WRAP_WARNING_RAD
from qref_ros.signals import Interrupted
from qref_ros.studies.sweep import Case, CaseResult, GRID_NAMES, PARAMETER_COLUMNS

EVAL_DT_S = 1.0
EVAL_DURATION_S = 20000.0
"""The defaults of ``qref eval``, which a sweep shares."""
NEGATIVE_GRID = re.compile(r'^-(\d|\.\d)[0-9eE.+\-:,]*$')
"""A value such as -0.02:-0.01:3 or -1,0: argparse must take it for a value, not an option."""


def integer(low: int) -> Callable[[str], int]:
    """Return an argparse type that parses an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if value < low:
            raise argparse.ArgumentTypeError(f'{text!r} is not allowed: must be an integer '
                                             f'>= {low}')
        return value
    return parse


def _add_engine_options(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group('engine')
    g.add_argument('--scheduler', help='tcp://HOST:PORT of a running Dask scheduler (default: '
                   'a local process pool)')
    g.add_argument('--workers', type=integer(1), help='local pool size (default: the cores)')
    g.add_argument('--json', action='store_true', help='one JSON object on stdout')


def register(commands: Any) -> None:
    """Add the sweep subcommands to the ``qref`` parser."""
    from qref_ros.studies.paper import DEFAULT_DT_S, DEFAULT_DURATION_S
    from qref_ros.studies.worst import DEFAULT_BOUNDS

    sweep = commands.add_parser('sweep', help='drift over a grid of models, algorithms and Δt')
    add_run_options(sweep, dt=EVAL_DT_S, duration=EVAL_DURATION_S,
                    grid=(*GRID_NAMES, 'algorithm'))
    sweep.add_argument('--out', required=True, help='directory for results.csv and sweep.png')
    sweep.add_argument('--resume', action='store_true',
                       help='continue the sweep in --out: run only the cases without a row')
    sweep.add_argument('--overwrite', action='store_true',
                       help='replace results.csv and sweep.png in --out')
    _add_engine_options(sweep)
    sweep.set_defaults(handler=sweep_command)
    # argparse reads '-0.02:0.02:5' as an option unless it matches its negative-number rule.
    sweep._negative_number_matcher = NEGATIVE_GRID

    box = ','.join(f'{k}={lo:g}:{hi:g}' for k, (lo, hi) in DEFAULT_BOUNDS.items())
    worst = commands.add_parser('worst', help='the precession motion of the largest drift')
    worst.add_argument('--algorithm', default=DEFAULT_ALGORITHM,
                       help=f'one of {", ".join(ALGORITHMS)} (default {DEFAULT_ALGORITHM})')
    worst.add_argument('--dt', type=number, default=DEFAULT_DT_S,
                       help=f'tact Δt, s (default {DEFAULT_DT_S:g}, as qref table)')
    worst.add_argument('--duration', type=number, default=DEFAULT_DURATION_S,
                       help=f'model time, s (default {DEFAULT_DURATION_S:g})')
    worst.add_argument('--bounds', default=box, help='the box searched, NAME=LO:HI joined by '
                       f'commas (names left out keep the default; LO = HI holds one fixed); '
                       f'η = +√(1 − ξ²) (default {box})')
    worst.add_argument('--max-rate', type=positive, help='bound on |ω| over the run, rad/s')
    worst.add_argument('--seed', type=integer(0), default=0, help='seed of the search (default 0)')
    worst.add_argument('--max-evaluations', type=integer(1), default=2000,
                       help='runs the search may make (default 2000)')
    worst.add_argument('--quiet', action='store_true', help='no progress bar')
    _add_engine_options(worst)
    worst.set_defaults(handler=worst_command)


def _check_engine(args: argparse.Namespace) -> None:
    from qref_ros.studies.engine import check_scheduler

    if args.scheduler is not None:
        check_scheduler(args.scheduler)
        if args.workers is not None:
            raise refuse('workers', args.workers, 'is for the local pool; a Dask cluster has '
                         'the workers started on it (omit --workers with --scheduler)')


def resolve_cases(args: argparse.Namespace) -> Tuple[List[Case], List[Tuple[str, Sequence]]]:
    """Return the grid's cases and its varying axes (name, values); ValueError if bad."""
    from qref_ros.studies.sweep import eta_of, grid_cases, parse_algorithms, parse_grid

    axes = {name: parse_grid(option(name), getattr(args, name)) for name in GRID_NAMES
            if getattr(args, name) is not None}
    algorithms = parse_algorithms(args.algorithm) if args.algorithm is not None else None
    if 'xi' in axes and args.eta is not None:
        raise refuse('eta', args.eta, 'with --xi, eta = +sqrt(1 - xi²) for each xi; omit '
                     '--eta')
    base = argparse.Namespace(**vars(args))
    for name, values in axes.items():
        setattr(base, name, values[0])
    if 'xi' in axes:
        base.eta = eta_of(axes['xi'][0])
    if algorithms is not None:
        base.algorithm = algorithms[0]
    run = resolve_run(base)
    algorithms = algorithms or (run.algorithm.name,)
    cases = grid_cases(run.model_name, run.params, axes, algorithms, run.dt, run.duration,
                       run.frame, run.algorithm.normalize)
    varying = [(name, values) for name, values in axes.items() if len(values) > 1
               and name != 'dt']
    if len(algorithms) > 1:
        varying.append(('algorithm', algorithms))
    if len(axes.get('dt', ())) > 1:
        varying.append(('dt', axes['dt']))
    return cases, varying


def _check_out(out: Path, resume: bool, overwrite: bool) -> None:
    """Refuse an OUT holding results unless resumed or overwritten, and foreign files."""
    from qref_ros.studies.sweep_output import OUTPUT_NAMES, read_earlier

    if resume and overwrite:
        raise refuse('resume', True, 'cannot be combined with --overwrite (choose one)')
    if out.exists() and not out.is_dir():
        raise refuse('out', str(out), 'must be a directory (it is a file)')
    held = [name for name in OUTPUT_NAMES if (out / name).exists()]
    if held and not (resume or overwrite):
        raise refuse('out', str(out), f'it holds {" and ".join(held)} of a sweep; pass '
                     '--resume to continue it or --overwrite to replace it')
    if overwrite:
        read_earlier(out)  # refuses a results.csv that no sweep wrote


def _engine_text(engine: Any) -> str:
    if engine is None:
        return 'nothing to run'
    if engine.scheduler is None:
        return f'local pool of {engine.workers} workers'
    return f'Dask cluster {engine.scheduler} ({engine.workers} worker threads)'


def sweep_command(args: argparse.Namespace) -> int:
    """Run every case of a grid and write OUT/results.csv (and OUT/sweep.png)."""
    from qref_ros.studies.engine import open_engine
    from qref_ros.studies.sweep import batch_size_for, run_sweep
    from qref_ros.studies.sweep_output import (Earlier, OUTPUT_NAMES, PLOT_NAME, plot_sweep,
                                               read_earlier, ResultsFile, row_values)

    cases, varying = resolve_cases(args)
    if not cases:
        raise refuse('grid', 0, 'an empty grid has no cases')
    out = Path(args.out)
    _check_out(out, args.resume, args.overwrite)
    _check_engine(args)
    earlier = read_earlier(out) if args.resume else Earlier({}, 0)
    todo = [case for case in cases if case.cells() not in earlier.rows]
    begin = time.monotonic()
    interrupted = 0
    with open_engine(args.scheduler, args.workers) if todo else nullcontext() as engine:
        out.mkdir(parents=True, exist_ok=True)
        if args.overwrite:
            for name in OUTPUT_NAMES:
                (out / name).unlink(missing_ok=True)
        results = ResultsFile(out, earlier)
        bar = None if args.quiet else Progress('sweep', unit='cases')
        done = 0

        def finished(rows: Sequence[Tuple[Case, CaseResult]]) -> None:
            nonlocal done
            results.append(rows)
            done += len(rows)
            if bar is not None:
                bar(done, len(todo))

        try:
            if todo:
                run_sweep(todo, engine.executor, finished,
                          batch_size_for(len(todo), engine.workers))
        except Interrupted as stop:
            interrupted = stop.signum
        finally:
            results.close()
            if bar is not None:
                bar.close()
    if interrupted:
        raise Interrupted(interrupted, f'{done} of the {len(todo)} cases to run are in '
                          f'{results.path}; --resume runs the rest')
    elapsed = time.monotonic() - begin
    results.rewrite(cases)
    plot = None
    if varying:  # a heat map over two axes, a line over one, nothing over three or more
        plot = plot_sweep(out / PLOT_NAME, varying, cases, results.rows,
                          _plot_title(cases, varying))
    rows = [row_values(results.rows[case.cells()]) for case in cases]
    report = {'out': str(out), 'results': str(results.path),
              'plot': None if plot is None else str(plot), 'cases': len(cases),
              'ran': len(todo), 'resumed': len(cases) - len(todo),
              'engine': {'scheduler': getattr(engine, 'scheduler', None),
                         'workers': getattr(engine, 'workers', 0)},
              'elapsed_s': elapsed, 'cases_per_s': len(todo) / elapsed if elapsed > 0 else 0.0,
              'axes': {name: list(values) for name, values in varying}, 'rows': rows}
    if args.json:
        print(json.dumps(report))
    else:
        _print_sweep(report, engine)
    wrapped = sum(1 for row in rows if row['max_error_rad'] > WRAP_WARNING_RAD)
    if wrapped:
        print(f'qref sweep: warning: {wrapped} of {len(rows)} cases have a max error near π, '
              'where φ wraps; their LS drift fit is meaningless (see max_error_rad)',
              file=sys.stderr)
    return 0


def _plot_title(cases: Sequence[Case], varying: Sequence[Tuple[str, Sequence]]) -> str:
    first = cases[0]
    names = {name for name, _ in varying}
    fixed = [f'{k}={v:.4g}' for k, v in first.params if k not in names
             and not (k == 'eta' and 'xi' in names)]
    fixed += [] if 'algorithm' in names else [first.algorithm]
    fixed += [] if 'dt' in names else [f'Δt={first.dt:g}\N{NO-BREAK SPACE}s']
    # No-break spaces keep a number with its unit when the plot wraps the title.
    return (f'{first.model}: drift rate over {first.duration:g}\N{NO-BREAK SPACE}s; '
            + ', '.join(fixed))


def _print_sweep(report: Dict[str, Any], engine: Any) -> None:
    print(f'sweep             {report["cases"]} cases: {report["ran"]} run, '
          f'{report["resumed"]} resumed, {report["elapsed_s"]:.2f} s '
          f'({report["cases_per_s"]:,.1f} cases/s), {_engine_text(engine)}')
    print(f'results           {report["results"]}')
    if report['plot']:
        print(f'plot              {report["plot"]}')
    best = max(report['rows'], key=lambda row: row['drift_rate_deg_h'])
    where = ', '.join(f'{k}={best[k]:.6g}' if isinstance(best[k], float) else f'{k}={best[k]}'
                      for k in PARAMETER_COLUMNS if best[k] is not None
                      and k not in ('duration', 'frame', 'normalize'))
    print(f'largest drift     {best["drift_rate_deg_h"]:.6e} deg/h at {where}')


def worst_command(args: argparse.Namespace) -> int:
    """Search the precession family for the motion of the largest drift rate."""
    from qref_ros.studies.engine import open_engine
    from qref_ros.studies.worst import parse_bounds
    from qref_ros.studies.worst_report import find_worst, WorstSettings

    settings = WorstSettings(args.algorithm, args.dt, args.duration, parse_bounds(args.bounds),
                             args.max_rate, args.seed, args.max_evaluations)
    settings.check()
    _check_engine(args)
    bar = None if args.quiet else Progress('worst', unit='runs')
    begin = time.monotonic()
    try:
        with open_engine(args.scheduler, args.workers) as engine:
            report = find_worst(settings, engine.executor.map, bar)
    finally:
        if bar is not None:
            bar.close()
    report['engine'] = {'scheduler': engine.scheduler, 'workers': engine.workers}
    report['elapsed_s'] = time.monotonic() - begin
    if args.json:
        print(json.dumps(report))
    else:
        _print_worst(report)
    if not report['worst']['admissible']:
        print('qref worst: warning: no case within the bounds kept |ω| <= --max-rate and the '
              'error below 0.9π; widen --bounds or raise --max-rate', file=sys.stderr)
        return 1
    return 0


def _print_worst(report: Dict[str, Any]) -> None:
    from qref_ros.studies.worst_report import exclusion_text

    w = report['worst']
    print(f'worst of {report["algorithm"]} at Δt = {report["dt"]:g} s over '
          f'{report["duration"]:g} s, {report["evaluations"]} runs, seed {report["seed"]}'
          + (f', |ω| <= {report["max_rate"]:g} rad/s' if report['max_rate'] else ''))
    print('  ' + ', '.join(f'{k} = {w[k]:.9g}' for k in ('k1', 'k2', 'k3', 'xi', 'eta')))
    print(f'  drift {w["drift_rate_deg_h"]:.6e} deg/h, harmonic amplitude '
          f'{w["harmonic_amplitude_rad"]:.3e} rad, growth ratio {w["growth_ratio"]:.3g}, '
          f'max |ω| {w["max_rate_rad_s"]:.4g} rad/s')
    print('paper cases, evaluated the same way:')
    for c in report['paper_cases']:
        why = exclusion_text(c['excluded_by'], report['max_rate'])
        print(f'  fig. {c["figure"]}: drift {c["drift_rate_deg_h"]:.6e} deg/h, max |ω| '
              f'{c["max_rate_rad_s"]:.4g} rad/s, worst/case {c["worst_to_case"]:.3g}'
              + (f' ({why})' if why else ''))

"""The ``qref`` command line: offline evaluation, figures, recording and the ROS pipeline."""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import decimal
import json
import math
import os
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, TextIO

import numpy as np

from qref_ros.core.algorithms import algorithm_names, CoefficientAlgorithm, make_algorithm
from qref_ros.core.drift import check_frame, DriftSummary, FRAMES
from qref_ros.core.models import make_model, model_parameter_names, MODELS, ReferenceModel
from qref_ros.params import load_parameter_file

PAPER_FIGURES = (1, 2, 3, 4)
MODEL_DEFAULTS: Dict[str, float] = {
    'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8,
    'half_angle': 0.01, 'coning_rate': 2.0 * math.pi}
"""Model parameters not given on the command line or in --config (gyro_emulator's)."""
RUN_DEFAULTS: Dict[str, Any] = {'model': 'precession', 'algorithm': 'third_order', 'dt': 1.0,
                                'duration': 20000.0, 'frame': 'inertial', 'normalize': False}
WRAP_WARNING_RAD = 0.9 * math.pi
"""A max error above this is near the wrap of φ at π: the LS fit means nothing."""
PROGRESS_AFTER_S = 2.0


def _number(text: str) -> float:
    """Parse a float; NaN and inf pass, so the core names the parameter that refuses them."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None


def _positive(text: str) -> float:
    value = _number(text)
    if not value > 0.0 or value == float('inf'):
        raise argparse.ArgumentTypeError(f'{text!r} is not allowed: must be a finite number > 0')
    return value


class _Parser(argparse.ArgumentParser):
    """Argparse that reports a usage error as one line and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse hook
        name = self.prog.split()[-1]
        self.exit(2, f'{"qref" if name == "qref" else "qref " + name}: error: {message}\n')


class Progress:
    """A one-line progress bar on stderr, drawn only once a run has taken ``after_s``."""

    def __init__(self, label: str, stream: TextIO = sys.stderr,
                 after_s: float = PROGRESS_AFTER_S) -> None:
        self.label = label
        self.stream = stream
        self.after_s = after_s
        self.begin = time.monotonic()
        self.last_draw = -1.0
        self.drawn = False

    def __call__(self, done: int, total: int) -> None:
        """Report ``done`` of ``total`` units."""
        now = time.monotonic() - self.begin
        if now < self.after_s or (now - self.last_draw < 0.2 and done < total):
            return
        fraction = done / total if total else 1.0
        eta = now / fraction - now if fraction > 0 else 0.0
        bar = '#' * int(30 * fraction)
        self.stream.write(f'\r{self.label} [{bar:<30}] {100 * fraction:5.1f}% '
                          f'{now:6.1f} s, {eta:6.1f} s left')
        self.stream.flush()
        self.last_draw = now
        self.drawn = True

    def close(self) -> None:
        """End the bar's line if one was drawn."""
        if self.drawn:
            self.stream.write('\n')
            self.stream.flush()


def add_run_options(parser: argparse.ArgumentParser, dt: float = RUN_DEFAULTS['dt'],
                    duration: float = RUN_DEFAULTS['duration']) -> None:
    """Model, algorithm, tact and span options shared by eval, record and run."""
    g = parser.add_argument_group('model')
    g.add_argument('--model', help=f'{", ".join(MODELS)} (default precession)')
    for name in sorted({p for m in MODELS for p in model_parameter_names(m)},
                       key=list(MODEL_DEFAULTS).index):
        g.add_argument(f'--{name.replace("_", "-")}', dest=name, type=_number,
                       help=f'default {MODEL_DEFAULTS[name]:g}')
    g.add_argument('--config', help='ROS 2 parameter file (e.g. config/paper_fig3.yaml); '
                   'options given here override it')
    g = parser.add_argument_group('run')
    g.add_argument('--algorithm', help=f'{", ".join(algorithm_names())} (default third_order)')
    g.add_argument('--dt', type=_number, help=f'tact Δt, s (default {dt:g})')
    g.add_argument('--duration', type=_number, help=f'model time, s (default {duration:g})')
    g.add_argument('--frame', help=f'error frame: {", ".join(FRAMES)} (default inertial)')
    g.add_argument('--normalize', action='store_const', const=True,
                   help='renormalise Λ after each update (the paper does not)')
    g.add_argument('--quiet', action='store_true', help='no progress bar')
    parser.set_defaults(run_defaults={**RUN_DEFAULTS, 'dt': dt, 'duration': duration})


@dataclass(frozen=True)
class RunInputs:
    """Resolved and validated run options: defaults < --config < command line."""

    model_name: str
    params: Dict[str, float]
    model: ReferenceModel
    algorithm: CoefficientAlgorithm
    dt: float
    duration: float
    frame: str


def run_inputs(args: argparse.Namespace) -> RunInputs:
    """Resolve the shared options; raise ValueError naming what is wrong."""
    given = {k: v for k, v in vars(args).items() if v is not None}
    config = load_parameter_file(args.config) if args.config else {}
    settings = {**args.run_defaults, **{k: config[k] for k in RUN_DEFAULTS if k in config},
                **{k: given[k] for k in RUN_DEFAULTS if k in given}}
    name = settings['model']
    names = model_parameter_names(str(name))
    params = {**{k: MODEL_DEFAULTS[k] for k in names}, **{k: config[k] for k in names
                                                          if k in config}}
    params.update({k: given[k] for k in MODEL_DEFAULTS if k in given})
    model = make_model(name, **params)
    algorithm = str(settings['algorithm'])
    if algorithm not in algorithm_names():
        raise ValueError(f'algorithm = {algorithm!r} is not allowed: must be one of '
                         f'{", ".join(algorithm_names())}')
    if not isinstance(settings['normalize'], bool):
        raise ValueError(f'normalize = {settings["normalize"]!r} is not allowed: must be '
                         'true or false')
    return RunInputs(str(name), dict(model.params), model,
                     make_algorithm(algorithm, normalize=settings['normalize']),
                     settings['dt'], settings['duration'],
                     check_frame(str(settings['frame'])))


def _progress(args: argparse.Namespace, label: str) -> Optional[Progress]:
    return None if getattr(args, 'quiet', False) else Progress(label)


def _warn_wrap(command: str, summary: DriftSummary) -> None:
    if summary.max_error_rad > WRAP_WARNING_RAD:
        print(f'qref {command}: warning: max error {summary.max_error_rad:.3g} rad is near π, '
              'where φ wraps; the LS drift fit is meaningless (shorten --duration or --dt)',
              file=sys.stderr)


def _summary_lines(summary: DriftSummary) -> List[str]:
    rate = ', '.join(f'{x:.6e}' for x in summary.drift_rate_rad_s)
    final = ', '.join(f'{x:.6e}' for x in summary.final_error_rad)
    return [f'  drift rate        [{rate}] rad/s',
            f'  |drift rate|      {summary.drift_rate_deg_h:.6e} deg/h',
            f'  max error         {summary.max_error_rad:.6e} rad',
            f'  final error       [{final}] rad',
            f'  harmonic ampl.    {summary.harmonic_amplitude_rad:.6e} rad']


def _eval(args: argparse.Namespace) -> int:
    """Run one offline experiment and print its drift summary."""
    from qref_ros.core.experiment import run_experiment

    inputs = run_inputs(args)
    progress = _progress(args, 'eval')
    try:
        result = run_experiment(inputs.model, inputs.algorithm, inputs.dt, inputs.duration,
                                frame=inputs.frame, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    s = result.summary
    if args.json:
        print(json.dumps({
            'model': inputs.model_name, 'params': inputs.params,
            'algorithm': inputs.algorithm.name, 'dt': inputs.dt, 'duration': inputs.duration,
            'steps': s.steps, 'drift_rate_rad_s': list(s.drift_rate_rad_s),
            'drift_rate_deg_h': s.drift_rate_deg_h, 'max_error_rad': s.max_error_rad,
            'final_error_rad': list(s.final_error_rad),
            'harmonic_amplitude_rad': s.harmonic_amplitude_rad, 'elapsed_s': result.elapsed_s,
            'steps_per_s': result.steps_per_s}))
    else:
        params = ', '.join(f'{k} = {v:g}' for k, v in inputs.params.items())
        print(f'model             {inputs.model_name} ({params})')
        print(f'algorithm         {inputs.algorithm.name}'
              f'{" (normalised)" if inputs.algorithm.normalize else ""}, {inputs.frame} frame')
        print(f'dt, duration      {inputs.dt:g} s, {inputs.duration:g} s ({s.steps} steps)')
        print('\n'.join(_summary_lines(s)))
        print(f'  speed             {result.steps_per_s:,.0f} steps/s ({result.elapsed_s:.3f} s)')
    _warn_wrap('eval', s)
    return 0


def _rates(args: argparse.Namespace) -> int:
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


def _table(args: argparse.Namespace) -> int:
    """Print the drift table of the four paper cases for one algorithm."""
    from qref_ros import figures

    if args.algorithm not in algorithm_names():
        raise ValueError(f'algorithm = {args.algorithm!r} is not allowed: must be one of '
                         f'{", ".join(algorithm_names())}')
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


def _figures(args: argparse.Namespace) -> int:
    """Write the paper's figures 1–8 and the summary files."""
    from pathlib import Path

    from qref_ros import figures

    def report(name: str) -> None:
        if not args.quiet:
            print(f'wrote {Path(args.out) / name}', file=sys.stderr)

    paths = figures.write_figures(Path(args.out), args.dt, args.duration, progress=report)
    for path in paths:
        print(path)
    return 0


def _start_ns(text: str) -> int:
    """Stamp of tact 0 in integer ns from seconds since the epoch given as text (0 = now)."""
    try:
        seconds = decimal.Decimal(text)
    except decimal.InvalidOperation:
        seconds = decimal.Decimal('nan')
    if not seconds.is_finite() or seconds < 0:
        raise ValueError(f'start_time = {text!r} is not allowed: must be a finite number >= 0 s '
                         'since the epoch (0 = now)')
    return int((seconds * 10 ** 9).to_integral_value()) if seconds > 0 else time.time_ns()


def _record(args: argparse.Namespace) -> int:
    """Write the pipeline's bag directly, without DDS."""
    from qref_ros.record import record_bag

    inputs = run_inputs(args)
    if os.path.lexists(args.bag) and not args.overwrite:
        raise ValueError(f'bag = {args.bag!r} is not allowed: it exists; choose another '
                         'directory or pass --overwrite to replace a bag there')
    progress = _progress(args, 'record')
    try:
        result = record_bag(args.bag, inputs.model, inputs.algorithm, inputs.dt,
                            inputs.duration, frame=inputs.frame,
                            start_ns=_start_ns(args.start_time), overwrite=args.overwrite,
                            compression=args.compression, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    if args.json:
        print(json.dumps({'bag': str(result.path), 'counts': result.counts,
                          'messages': result.messages, 'elapsed_s': result.elapsed_s,
                          'messages_per_s': result.messages_per_s, 'status': result.status}))
        return 0
    print(f'bag               {result.path}')
    for topic, count in result.counts.items():
        print(f'  {topic:<24} {count}')
    print(f'messages          {result.messages} in {result.elapsed_s:.2f} s '
          f'({result.messages_per_s:,.0f} msg/s)')
    status = result.status
    if 'drift_rate_deg_h' in status:
        print(f'drift (live fit)  {status["drift_rate_deg_h"]:.6e} deg/h, max error '
              f'{status["max_error_rad"]:.6e} rad; `qref bag-info {result.path}` for the '
              'full summary')
    return 0


def _bag_report(info: Any, drift: Any) -> Dict[str, Any]:
    return {'path': str(info.path), 'complete': info.complete, 'state': info.state,
            'files': info.files,
            'start_ns': info.start_ns, 'duration_ns': info.duration_ns,
            'message_count': info.message_count,
            'topics': {name: {'type': t.msgtype, 'count': t.message_count}
                       for name, t in info.topics.items()},
            'problems': list(info.problems),
            'messages_lost': info.messages_lost, 'chunks_lost': info.chunks_lost,
            'lost_ranges': {f: [[r.start, r.end] for r in ranges]
                            for f, ranges in info.lost_ranges.items()},
            'drift': None if drift is None else {'frame': drift.frame_id,
                                                 **drift.summary.as_dict()}}


def _print_bag(report: Dict[str, Any]) -> None:
    from qref_ros.core.drift import DriftSummary

    start = report['start_ns']
    stamp = time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(start // 10**9))
    print(f'bag               {report["path"]} ({report["state"]})')
    print(f'files             {", ".join(report["files"])}')
    print(f'start             {stamp}.{start % 10**9:09d} UTC ({start} ns)')
    print(f'duration          {report["duration_ns"] / 1e9:.9f} s')
    print(f'messages          {report["message_count"]}')
    for name, topic in report['topics'].items():
        print(f'  {name:<24} {topic["type"]:<38} {topic["count"]}')
    for problem in report['problems']:
        print(f'problem           {problem}')
    drift = report['drift']
    if drift is None:
        print('drift             no /drift/error series (fewer than 2 messages)')
        return
    fields = {k: v for k, v in drift.items() if k != 'frame'}
    fields['drift_rate_rad_s'] = tuple(fields['drift_rate_rad_s'])
    fields['final_error_rad'] = tuple(fields['final_error_rad'])
    summary = DriftSummary(**fields)
    print(f'drift             /drift/error, {summary.samples} samples, {drift["frame"]} frame, '
          f'{summary.steps} steps')
    print('\n'.join(_summary_lines(summary)))


def _bag_info(args: argparse.Namespace) -> int:
    """Print topics, counts, span and the drift summary of a bag."""
    from qref_ros.bag import read_bag_info
    from qref_ros.record import bag_drift

    report = _bag_report(read_bag_info(args.bag), bag_drift(args.bag))
    if args.json:
        print(json.dumps(report))
    else:
        _print_bag(report)
    return 0


def _bag_repair(args: argparse.Namespace) -> int:
    """Repair a bag whose writer died, then print what bag-info prints."""
    from qref_ros.bag import repair_bag
    from qref_ros.record import bag_drift

    info = repair_bag(args.bag, keep_original=not args.discard_original)
    report = _bag_report(info, bag_drift(args.bag))
    report['recovered_messages'] = info.message_count
    report['original'] = None if info.original is None else str(info.original)
    if args.json:
        print(json.dumps(report))
    elif not info.changed:
        print(f'nothing to repair: {info.path} is complete; nothing changed')
        _print_bag(report)
    else:
        print(f'recovered         {info.message_count} messages')
        _print_bag(report)
    if info.data_lost:
        print(f'qref bag-repair: {info.loss_line()}', file=sys.stderr)
        return 1
    return 0


def _run(args: argparse.Namespace) -> int:
    """Run the live ROS pipeline (qref_ros.pipeline)."""
    from qref_ros import pipeline

    return int(pipeline.run(args))


def _add_bag_output(parser: argparse.ArgumentParser, required: bool) -> None:
    parser.add_argument('--bag', required=required, help='bag directory to write')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an existing bag directory')


def build_parser() -> argparse.ArgumentParser:
    """Return the ``qref`` argument parser with every subcommand."""
    from qref_ros.figures import DEFAULT_DT_S, DEFAULT_DURATION_S

    parser = _Parser(prog='qref', description=__doc__)
    commands = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    rates = commands.add_parser('rates', help='body rates of the paper figures 1-4')
    rates.add_argument('--duration', type=_positive, default=2000.0, help='model time, s')
    rates.add_argument('--step', type=_positive, default=100.0, help='table step, s')
    rates.set_defaults(handler=_rates)

    ev = commands.add_parser('eval', help='drift of one algorithm on one model (offline)')
    add_run_options(ev)
    ev.add_argument('--json', action='store_true', help='one JSON object on stdout')
    ev.set_defaults(handler=_eval)

    table = commands.add_parser('table', help='drift table of the four paper cases')
    table.add_argument('--algorithm', default='third_order', help='registry algorithm')
    table.add_argument('--dt', type=_number, default=DEFAULT_DT_S, help='tact, s')
    table.add_argument('--duration', type=_number, default=DEFAULT_DURATION_S,
                       help='model time, s')
    table.add_argument('--json', action='store_true', help='a JSON list on stdout')
    table.set_defaults(handler=_table)

    fig = commands.add_parser('figures', help='paper figures 1-8, summary.md and .csv')
    fig.add_argument('--out', required=True, help='output directory')
    fig.add_argument('--dt', type=_number, default=DEFAULT_DT_S, help='tact, s')
    fig.add_argument('--duration', type=_number, default=DEFAULT_DURATION_S,
                     help='model time, s')
    fig.add_argument('--quiet', action='store_true', help='no progress lines')
    fig.set_defaults(handler=_figures)

    rec = commands.add_parser('record', help='write the pipeline bag without DDS')
    add_run_options(rec, dt=0.01, duration=60.0)
    _add_bag_output(rec, required=True)
    rec.add_argument('--compression', default='none', choices=('none', 'zstd', 'lz4'))
    rec.add_argument('--start-time', default='0',
                     help='stamp of tact 0, s since the epoch (default 0 = now)')
    rec.add_argument('--json', action='store_true', help='one JSON object on stdout')
    rec.set_defaults(handler=_record)

    for name, handler, text in (('bag-info', _bag_info, 'topics, counts, drift of a bag'),
                                ('bag-repair', _bag_repair, 'repair a cut or damaged bag')):
        sub = commands.add_parser(name, help=text)
        sub.add_argument('bag', help='bag directory')
        sub.add_argument('--json', action='store_true', help='one JSON object on stdout')
        sub.set_defaults(handler=handler)
    commands.choices['bag-repair'].add_argument(
        '--discard-original', action='store_true',
        help='replace the damaged MCAP instead of keeping it as <file>.damaged')

    run = commands.add_parser('run', help='the live ROS 2 pipeline over DDS')
    add_run_options(run, dt=0.01, duration=60.0)
    run.add_argument('--clock', default='fast', choices=('realtime', 'fast'))
    run.add_argument('--rate-factor', type=_positive, default=1.0,
                     help='realtime: model seconds per wall second')
    _add_bag_output(run, required=False)
    run.set_defaults(handler=_run)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the ``qref`` command; bad input gives one line on stderr and exit code 2."""
    args, extra = build_parser().parse_known_args(argv)
    if extra:
        print(f'qref {args.command}: error: unrecognized arguments: {" ".join(extra)}',
              file=sys.stderr)
        return 2
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except ValueError as error:  # BagError included
        print(f'qref {args.command}: error: {error}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        sys.stderr.close()
        return 0


if __name__ == '__main__':
    sys.exit(main())

"""Bag commands: ``qref record``, ``bag-info`` and ``bag-repair``."""
from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from typing import Any, Dict, List, Optional, Tuple

from qref_ros.checks import named_path, Refusal, refuse
from qref_ros.cli.settings import (add_imu_options, add_run_options, add_timing_option,
                                   resolve_imu, resolve_lever_arm, resolve_run, resolve_timing,
                                   run_start_ns)
from qref_ros.cli.ui import progress, summary_lines
from qref_ros.signals import Interrupted, keeping, noted


def add_bag_output(parser: argparse.ArgumentParser, required: bool,
                   default: Optional[str] = None) -> None:
    """--bag and --overwrite (``default``: what an omitted --bag means, for the help)."""
    parser.add_argument('--bag', required=required, metavar='DIR',
                        help='bag directory to write' + (f' (default {default})' if default
                                                         else ''))
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an existing bag directory')


def register(commands: Any) -> None:
    """Add the bag subcommands to the ``qref`` parser."""
    rec = commands.add_parser('record', help='write the pipeline bag without DDS')
    add_run_options(rec, dt=0.01, duration=60.0)
    add_imu_options(rec)
    add_timing_option(rec)
    add_bag_output(rec, required=True)
    rec.add_argument('--compression', default='none', choices=('none', 'zstd', 'lz4'))
    rec.add_argument('--start-time',
                     help='stamp of tact 0, s since the epoch (default 0 = now)')
    rec.add_argument('--mag', action='store_true', help='also record /imu/mag')
    rec.add_argument('--reproduce', metavar='SRC',
                     help="write SRC's sensor and truth streams again, bit for bit, from its "
                     'run description (model, dt, start stamp, duration, IMU errors, timing '
                     'faults, seed)')
    rec.add_argument('--json', action='store_true', help='one JSON object on stdout')
    rec.set_defaults(handler=record_command)

    for name, handler, text in (('bag-info', bag_info_command, 'topics, counts, drift of a bag'),
                                ('bag-repair', bag_repair_command,
                                 'repair a cut or damaged bag')):
        sub = commands.add_parser(name, help=text)
        sub.add_argument('bag', help='bag directory')
        sub.add_argument('--json', action='store_true', help='one JSON object on stdout')
        sub.set_defaults(handler=handler)
    commands.choices['bag-repair'].add_argument(
        '--discard-original', action='store_true',
        help='replace the damaged MCAP instead of keeping it as <file>.damaged')
    commands.choices['bag-info'].add_argument(
        '--no-drift', action='store_true',
        help='skip the drift summary, which reads the whole /drift/error series')


def check_bag_option(bag: str, overwrite: bool) -> None:
    """Refuse ``--bag`` before anything is created: what is there, and that it can be written."""
    from qref_ros.bag.writer import refusal

    refused = refusal('--bag', named_path('--bag', bag), overwrite, '--overwrite')
    if refused:
        raise refused


def record_command(args: argparse.Namespace) -> int:
    """Write the pipeline's bag directly, without DDS; SIGINT/SIGTERM finalise it early."""
    from qref_ros.bag.errors import BagWriteFailed
    from qref_ros.runs.record import record_bag

    if args.reproduce is not None:
        settings = reproduce_arguments(args)
        spelling = None
    else:
        run = resolve_run(args, stamped=True)
        errors = resolve_imu(args)
        settings = {'model': run.model, 'algorithm': run.algorithm, 'dt': run.dt,
                    'duration': run.duration, 'frame': run.frame,
                    'start_ns': run_start_ns(run, args.start_time), 'imu_errors': errors,
                    'lever_arm': resolve_lever_arm(args), 'timing': resolve_timing(args, errors),
                    'magnetometer': args.mag}
        spelling = run.spelling
    check_bag_option(args.bag, args.overwrite)
    bar = progress(args, 'record')
    model, algorithm = settings.pop('model'), settings.pop('algorithm')
    dt, duration = settings.pop('dt'), settings.pop('duration')
    with noted() as signals:
        try:
            result = record_bag(args.bag, model, algorithm, dt, duration,  # type: ignore[arg-type]
                                overwrite=args.overwrite, compression=args.compression,
                                progress=bar, command_line=shlex.join(['qref', *args.argv]),
                                stop=lambda: bool(signals), **settings)  # type: ignore[arg-type]
        except BagWriteFailed:  # data lost during the run (exit 1), not bad input
            raise
        except ValueError as error:
            if spelling is None:
                raise
            raise spelling.error(error) from None
        finally:
            if bar is not None:
                bar.close()
        if not signals:
            _print_record(args, result)
    if signals:
        raise Interrupted(signals[0], _kept(result))
    return 0


def _kept(result: Any) -> str:
    """Say what an interrupted ``qref record`` kept."""
    span = result.tacts * result.dt_ns / 1e9
    which = (f'the first {result.tacts} of {result.steps}' if result.stopped
             else f'all {result.steps}')
    return (f'the bag {result.path} is complete with {which} tacts ({span:g} s of model time, '
            f'{result.messages} messages)')


def _print_record(args: argparse.Namespace, result: Any) -> None:
    """Print what ``qref record`` wrote."""
    if args.json:
        print(json.dumps({'bag': str(result.path), 'counts': result.counts,
                          'messages': result.messages, 'elapsed_s': result.elapsed_s,
                          'messages_per_s': result.messages_per_s, 'status': result.status}))
        return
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


REPRODUCE_FIXED = ('model', 'dt', 'duration', 'config', 'imu', 'seed', 'lever_arm',
                   'start_time', 'timing')
"""Settings that ``--reproduce`` takes from the source bag's description. The evaluation side
(--algorithm, --normalize, --frame) may be given: it changes no sensor or truth message, and a
live bag's description names no algorithm (the default is taken then)."""


def reproduce_arguments(args: argparse.Namespace) -> Dict[str, object]:
    """Return record_bag's settings from the description of ``--reproduce``'s bag."""
    from qref_ros.core.models import PARAMETERS
    from qref_ros.runs.record import reproduce_settings

    given = [k for k in (*REPRODUCE_FIXED, *PARAMETERS) if getattr(args, k, None) is not None]
    if given:
        raise Refusal(f'--{given[0].replace("_", "-")}',
                      rule="--reproduce takes it from the source bag's run description")
    if os.path.abspath(args.reproduce) == os.path.abspath(args.bag):
        raise refuse('bag', args.bag, 'it is the --reproduce source')
    settings = reproduce_settings(args.reproduce)
    settings['magnetometer'] = bool(settings['magnetometer'] or args.mag)
    if args.algorithm is not None or args.normalize is not None:
        from qref_ros.core.algorithms import make_algorithm

        described = settings['algorithm']
        settings['algorithm'] = make_algorithm(
            args.algorithm or described.name,  # type: ignore[attr-defined]
            normalize=bool(args.normalize or described.normalize))  # type: ignore[attr-defined]
    if args.frame is not None:
        from qref_ros.core.drift import check_frame

        settings['frame'] = check_frame(args.frame)
    return settings


def bag_report(info: Any, drift: Any, description: Any = None,
               outcome: Any = None) -> Dict[str, Any]:
    """
    Return what bag-info reports, as a JSON-able dict.

    ``description``: the run description as decoded JSON; ``outcome``: the RunOutcome (what
    the recording wrote and why it ended), or None when the bag does not say.
    """
    return {'description': description,
            'outcome': None if outcome is None else {'ended': outcome.ended,
                                                     'tacts': outcome.tacts},
            'path': str(info.path), 'complete': info.complete,
            'state': info.state,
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


def print_bag(report: Dict[str, Any]) -> None:
    """Print a bag report for people."""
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
    lines = description_lines(report.get('description'), report.get('outcome'),
                              report['topics'])
    for line in lines:
        print(line)
    drift = report['drift']
    if report.get('drift_skipped'):
        print('drift             not summarised (--no-drift)')
        return
    if drift is None:
        print('drift             no /drift/error series (fewer than 2 messages)')
        return
    fields = {k: v for k, v in drift.items() if k != 'frame'}
    fields['drift_rate_rad_s'] = tuple(fields['drift_rate_rad_s'])
    fields['final_error_rad'] = tuple(fields['final_error_rad'])
    summary = DriftSummary(**fields)
    print(f'drift             /drift/error, {summary.samples} samples, {drift["frame"]} frame, '
          f'{summary.steps} steps (summarised in {report["drift_seconds"]:.2f} s)')
    print('\n'.join(summary_lines(summary)))


def _description(path: str) -> Any:
    """Return the bag's run description as decoded JSON; None when it has none or is bad."""
    from qref_ros.bag.description import description_mapping

    try:
        return description_mapping(path)
    except (ValueError, OSError):
        return None


def description_lines(description: Any, outcome: Any = None,
                      topics: Optional[Dict[str, Any]] = None) -> List[str]:
    """Return what produced the bag, for people: its run description and its outcome."""
    if not isinstance(description, dict):
        return ['produced by       (no run description in this bag)']
    d = description
    params = ', '.join(f'{k} = {v:g}' for k, v in (d.get('params') or {}).items())
    dt, duration = d.get('dt') or 0.0, d.get('duration') or 0.0
    planned = (f'{duration!r} s ({round(duration / dt)} tacts)' if duration and dt
               else 'unbounded (until stopped)')
    lines = [f'produced by       qref_ros {d.get("package_version", "?")}: model '
             f'{d.get("model")} ({params})',
             f'  dt, tact 0        {dt!r} s, stamp {d.get("start_ns")} ns',
             f'  planned           {planned}',
             f'  written           {_written(outcome, dt, topics or {})}',
             f'  estimates         {_estimator(d)}']
    extra = d.get('extra') or {}
    emulator = extra.get('emulator')
    if isinstance(emulator, dict):
        lines.append('  emulator          ' + ', '.join(f'{k} {v}' for k, v in emulator.items()))
    errors = d.get('imu_errors')
    if errors is None:
        lines.append('  IMU               ideal (no sensor errors)')
    else:
        terms = [f'{sensor}.{key} = {value!r}' for sensor in
                 ('gyroscope', 'accelerometer', 'magnetometer')
                 for key, value in (errors.get(sensor) or {}).items()
                 if value not in (0.0, [0.0] * 3, [0.0] * 9)]
        lines.append(f'  IMU errors        seed {errors.get("seed")}: '
                     + ('; '.join(terms) if terms else 'every term zero'))
    lever_arm = d.get('lever_arm') or [0.0, 0.0, 0.0]
    if any(lever_arm):
        lines.append('  lever arm         ' + ', '.join(f'{v:g}' for v in lever_arm)
                     + ' m (body axes)')
    timing = d.get('timing')
    if isinstance(timing, dict):
        from qref_ros.imu.timing import timing_keys

        faults = [f'{key} = {timing[key]!r}' for key, default in timing_keys()
                  if key in timing and timing[key] != default]
        lines.append(f'  timing faults     seed {timing.get("seed")}: ' + '; '.join(faults))
    if d.get('command_line'):
        lines.append(f'  command line      {d["command_line"]}')
    return lines


def _written(outcome: Any, dt: float, topics: Dict[str, Any]) -> str:
    """Say how much of the run the bag holds and why the recording ended."""
    if isinstance(outcome, dict):
        tacts = outcome['tacts']
        return f'{tacts * dt:.9g} s ({tacts} tacts): {outcome["ended"]}'
    held = topics.get('/imu/delta_angle', {}).get('count')
    return ('not said (an older bag, or its writer was killed: bag-repair says so)'
            + (f'; it holds {held} tacts ({held * dt:.9g} s)' if held is not None and dt
               else ''))


def _estimator(d: Dict[str, Any]) -> str:
    """Say what made the estimates the bag judges: an algorithm of ours, or an outside stack."""
    evaluator = (d.get('extra') or {}).get('evaluator') or {}
    if d.get('algorithm'):
        return (f'{d["algorithm"]}{" (normalised)" if d.get("normalize") else ""}, '
                f'{d.get("frame")} frame')
    if evaluator and evaluator.get('estimate_topic') != 'attitude/orientation':
        return (f'an outside stack on {evaluator.get("estimate_topic")} '
                f'({evaluator.get("estimate_type")}), alignment {evaluator.get("alignment")}, '
                f'{d.get("frame")} frame')
    return f'algorithm not named, {d.get("frame")} frame'


def bag_info_command(args: argparse.Namespace) -> int:
    """Print topics, counts, span, what produced the bag and its drift summary."""
    from qref_ros.bag import read_bag_info

    info = read_bag_info(args.bag)
    report = _full_report(args.bag, info, skip_drift=args.no_drift)
    if args.json:
        print(json.dumps(report))
    else:
        print_bag(report)
    return 0


def _full_report(bag: str, info: Any, skip_drift: bool = False) -> Dict[str, Any]:
    """bag_report with the run description, the outcome and (timed) the drift summary."""
    from qref_ros.bag.description import bag_outcome
    from qref_ros.bag.series import bag_drift

    begin = time.perf_counter()
    drift = None if skip_drift else bag_drift(bag, info)
    report = bag_report(info, drift, _description(bag), bag_outcome(bag))
    report['drift_skipped'] = skip_drift
    report['drift_seconds'] = time.perf_counter() - begin
    return report


def _listing(bag: str) -> List[Tuple[str, int, int, int]]:
    """Name, inode, size and mtime of each entry of a directory (empty when unreadable)."""
    try:
        with os.scandir(bag) as entries:
            stats = [(e.name, e.stat(follow_symlinks=False)) for e in entries]
    except OSError:
        return []
    return sorted((name, st.st_ino, st.st_size, st.st_mtime_ns) for name, st in stats)


def bag_repair_command(args: argparse.Namespace) -> int:
    """Repair a cut or damaged bag, then print what bag-info prints; 1 when data was lost."""
    from qref_ros.bag import repair_bag

    before = _listing(args.bag)
    try:
        info = repair_bag(args.bag, keep_original=not args.discard_original)
    except Interrupted as stop:
        kept = (f'bag {args.bag} is unchanged (the repair under way was discarded)'
                if _listing(args.bag) == before else
                f'bag {args.bag} was being replaced by its repair when stopped; run qref '
                'bag-repair on it again')
        raise Interrupted(stop.signum, kept) from None
    with keeping(f'bag {args.bag} was repaired before it'
                 + ('' if not info.data_lost else f' ({info.loss_line()})')):
        report = _full_report(args.bag, info)
        report['recovered_messages'] = info.message_count
        report['original'] = None if info.original is None else str(info.original)
        if args.json:
            print(json.dumps(report))
        elif not info.changed:
            print(f'nothing to repair: {info.path} is complete; nothing changed')
            print_bag(report)
        else:
            print(f'recovered         {info.message_count} messages')
            print_bag(report)
    if info.data_lost:
        print(f'qref bag-repair: {info.loss_line()}', file=sys.stderr)
        return 1
    return 0

"""
Soak: ``qref run`` at 1 kHz real time for N minutes; message counts, loss and node RSS.

The three node processes are sampled with psutil once a second. RSS "start" is taken once the
emulator has published for ``--warmup`` seconds (imports, discovery and the first buffers
are done), "end" just before the pipeline stops. Loss is what the bag lacks against what the
emulator published (every topic, by count) plus what the evaluator reported missing or
unmatched; it must be 0. The bag is deleted afterwards unless ``--keep`` (so ``--bag`` must be
a new path). Then the machine's floor runs in the same invocation (benchmarks/realtime_floor.py:
a bare rclpy publisher of the emulator's topics at the same rate and priority): the emulator's
CPU is judged against it.

    .venv/bin/python benchmarks/soak.py --minutes 10 [--dt 0.001] [--bag DIR] [--keep]
        [--floor-seconds 60]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import os
from pathlib import Path
import shutil
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional, Tuple

import psutil
from qref_ros.bag import read_bag_info
from qref_ros.cli import live
from qref_ros.cli import main as cli
from qref_ros.core.timegrid import steps_for
from qref_ros.runs import pipeline, processes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realtime_floor import floor_line, run_floor  # noqa: E402

NODES = ('gyro_emulator', 'consumers', 'attitude_integrator', 'drift_evaluator')
"""Node processes: the emulator, and the composed consumers or the two apart."""
MB = 1024.0 * 1024.0


class NodeSampler(threading.Thread):
    """Samples RSS and CPU time of this process's node children once a second."""

    def __init__(self, warmup_s: float) -> None:
        super().__init__(daemon=True)
        self.warmup_s = warmup_s
        self.stop = threading.Event()
        self.start_rss: Dict[str, int] = {}
        self.end_rss: Dict[str, int] = {}
        self.peak_rss: Dict[str, int] = {}
        self.cpu_s: Dict[str, float] = {}
        self.cpu_start: Dict[str, float] = {}
        self.cpu_end: Dict[str, float] = {}
        self.window_s = 0.0
        """Seconds between the warm-up sample and the last one (where cpu_end was taken)."""
        self._window_start = 0.0
        self.emulator_seen: Optional[float] = None
        self.samples: List[Tuple[float, Dict[str, int]]] = []

    def _nodes(self) -> Dict[str, psutil.Process]:
        found = {}
        for child in psutil.Process().children():
            try:
                line = ' '.join(child.cmdline())
            except psutil.Error:
                continue
            for name in NODES:
                if f'qref_ros.ros.nodes.{name}' in line:
                    found[name] = child
        return found

    def run(self) -> None:
        """Sample until stopped."""
        while not self.stop.wait(1.0):
            nodes = self._nodes()
            rss: Dict[str, int] = {}
            for name, proc in nodes.items():
                try:
                    rss[name] = proc.memory_info().rss
                    times = proc.cpu_times()
                    self.cpu_s[name] = times.user + times.system
                except psutil.Error:
                    continue
            if 'gyro_emulator' in rss and self.emulator_seen is None:
                self.emulator_seen = time.monotonic()
            apart = {'attitude_integrator', 'drift_evaluator'}
            consumers = 'consumers' in rss or apart <= set(rss)
            if not consumers or self.emulator_seen is None:
                continue
            now = time.monotonic()
            self.samples.append((now, rss))
            if not self.start_rss and now - self.emulator_seen >= self.warmup_s:
                self.start_rss = dict(rss)
                self.cpu_start, self._window_start = dict(self.cpu_s), now
            if self.start_rss and 'gyro_emulator' in rss:
                self.end_rss = dict(rss)
                self.cpu_end, self.window_s = dict(self.cpu_s), now - self._window_start
            for name, value in rss.items():
                self.peak_rss[name] = max(self.peak_rss.get(name, 0), value)


def expected_counts(steps: int) -> Dict[str, int]:
    """Messages the bag must hold per topic for ``steps`` tacts (tact 0: truth only)."""
    return {'/imu/data_raw': steps, '/imu/delta_angle': steps, '/imu/delta_velocity': steps,
            '/truth/orientation': steps + 1, '/attitude/orientation': steps, '/imu/data': steps,
            '/drift/error': steps}


def last_status(bag: Path) -> Dict[str, str]:
    """Key-value pairs of the last drift/status the evaluator recorded."""
    from diagnostic_msgs.msg import DiagnosticArray
    from qref_ros.bag import iter_messages
    from rclpy.serialization import deserialize_message

    values: Dict[str, str] = {}
    for _, _, _, data in iter_messages(bag, ['/drift/status']):
        values = {kv.key: kv.value for kv in
                  deserialize_message(data, DiagnosticArray).status[0].values}
    return values


def soak(minutes: float, dt: float, bag: Path, warmup_s: float, quiet: bool = False,
         separate: bool = False) -> Dict[str, object]:
    """Run the soak; return the figures."""
    duration = round(minutes * 60.0, 6)
    argv = ['run', '--config', str(Path(__file__).resolve().parents[1] / 'config'
                                   / 'paper_fig3.yaml'),
            '--dt', repr(dt), '--duration', repr(duration), '--clock', 'realtime',
            '--bag', str(bag), '--overwrite', '--quiet']
    settings, options = live.resolve(cli.build_parser().parse_args(
        argv + (['--separate-processes'] if separate else [])))
    sampler = NodeSampler(warmup_s)
    sampler.start()
    output = io.StringIO()
    began = time.monotonic()
    with contextlib.redirect_stdout(output):
        code = pipeline.run_pipeline(settings, options)
    wall_s = time.monotonic() - began
    sampler.stop.set()
    sampler.join()
    if not quiet:
        sys.stdout.write(output.getvalue())
    steps = steps_for(dt, duration)
    info = read_bag_info(bag)
    counts = {name: topic.message_count for name, topic in info.topics.items()}
    expected = expected_counts(steps)
    missing = {topic: n - counts.get(topic, 0) for topic, n in expected.items()}
    status = last_status(bag)
    reported = {key: int(float(status.get(key, '0'))) for key in (
        'unmatched_truth', 'unmatched_estimate', 'missing_truth_tacts',
        'missing_estimate_tacts', 'restarts')}
    lateness = next((line for line in (bag.parent / f'{bag.name}_logs'
                                       / 'gyro_emulator.log').read_text().splitlines()
                     if 'lateness over' in line), '')
    return {'exit_code': code, 'wall_s': wall_s, 'steps': steps, 'counts': counts,
            'missing': missing, 'loss': sum(max(0, n) for n in missing.values())
            + sum(v for k, v in reported.items() if k != 'restarts'), 'reported': reported,
            'start_rss': sampler.start_rss, 'end_rss': sampler.end_rss,
            'peak_rss': sampler.peak_rss, 'cpu_s': sampler.cpu_s,
            'window_cpu_s': {k: sampler.cpu_end[k] - sampler.cpu_start.get(k, 0.0)
                             for k in sampler.cpu_end}, 'window_s': sampler.window_s,
            'sampled_s': (sampler.samples[-1][0] - sampler.samples[0][0]
                          if len(sampler.samples) > 1 else 0.0),
            'rss_quarters': [sampler.samples[min(len(sampler.samples) - 1,
                                                 k * len(sampler.samples) // 4)][1]
                             for k in range(5)] if sampler.samples else [],
            'lateness': lateness}


def print_report(r: Dict[str, object], minutes: float, dt: float) -> None:
    """Print the figures of one soak."""
    print(f'soak              {minutes:g} min at {1 / dt:g} Hz real time, {r["steps"]} tacts, '
          f'{r["wall_s"]:.1f} s wall, exit code {r["exit_code"]}')
    for topic, n in r['counts'].items():
        lack = r['missing'].get(topic)
        print(f'  {topic:<24} {n:>9}' + ('' if lack is None else f'  missing {lack}'))
    print(f'evaluator         {r["reported"]}')
    print(f'loss              {r["loss"]}')
    print(f'rss (MB)          start -> end (peak), start after warm-up, '
          f'{r["sampled_s"]:.0f} s sampled')
    present = [name for name in NODES if name in r['cpu_s']]
    window = max(r['window_s'], 1e-9)
    cpu = r['window_cpu_s']
    tacts = window / dt
    print(f'cpu while publishing (after warm-up, {window:.1f} s, {tacts:.0f} tacts): '
          f'{sum(cpu.values()) / window:.3f} cores, {sum(cpu.values()) / tacts * 1e6:.0f} us per '
          'tact; ' + ', '.join(f'{n} {cpu.get(n, 0.0) / window:.3f} cores' for n in present))
    for name in present:
        start = r['start_rss'].get(name, 0) / MB
        end = r['end_rss'].get(name, 0) / MB
        peak = r['peak_rss'].get(name, 0) / MB
        print(f'  {name:<20} {start:7.1f} -> {end:7.1f} ({peak:7.1f}), growth '
              f'{end - start:+.1f} MB, cpu {r["cpu_s"].get(name, 0.0):.1f} s in all')
    if r['rss_quarters']:
        print('rss at 0/25/50/75/100 % of the run (MB): ' + '; '.join(
            f'{name} ' + ' '.join(f'{q.get(name, 0) / MB:.1f}' for q in r['rss_quarters'])
            for name in present))
    if r['lateness']:
        print(r['lateness'])


def main(argv: Optional[List[str]] = None) -> int:
    """Run the soak and print its figures; exit 1 on any loss or a failed run."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--dt', type=float, default=0.001)
    parser.add_argument('--warmup', type=float, default=5.0, help='s before the start RSS')
    parser.add_argument('--bag', help='bag directory (default: a temporary one)')
    parser.add_argument('--keep', action='store_true', help='keep the bag')
    parser.add_argument('--floor-seconds', type=float, default=60.0,
                        help="then the machine's floor (realtime_floor.py) this long, s "
                        '(0: none)')
    parser.add_argument('--separate-processes', action='store_true',
                        help='integrator and evaluator in a process each (the old layout)')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if args.bag and Path(args.bag).exists():
        print(f'soak.py: error: --bag {args.bag} exists; the soak deletes its bag afterwards, '
              'so it must be a new path', file=sys.stderr)
        return 2
    root = Path(tempfile.mkdtemp(prefix='qref_soak_'))
    bag = Path(args.bag) if args.bag else root / 'bag'
    try:
        result = soak(args.minutes, args.dt, bag, min(args.warmup, args.minutes * 30.0),
                      separate=args.separate_processes)
        print_report(result, args.minutes, args.dt)
        if args.floor_seconds > 0:
            floor = run_floor(1.0 / args.dt, args.floor_seconds, processes.REALTIME_PRIORITY,
                              root, outside=False)
            window = max(result['window_s'], 1e-9)
            emulator = result['window_cpu_s'].get('gyro_emulator', 0.0) / window
            print(f'{floor_line(floor)}; the emulator used {emulator / floor["cores"]:.2f}x '
                  'the floor')
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
            if args.bag:
                shutil.rmtree(bag, ignore_errors=True)
                shutil.rmtree(bag.parent / f'{bag.name}_logs', ignore_errors=True)
    return 0 if result['exit_code'] == 0 and result['loss'] == 0 else 1


if __name__ == '__main__':
    raise SystemExit(main())

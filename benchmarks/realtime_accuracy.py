"""
Real-time accuracy of ``qref run --clock realtime``: rate, stamps, lag and lateness.

For each rate the whole pipeline runs (the emulator and the composed consumers, the evaluator
recording every topic) and is judged on

* stamps, from the bag: consecutive differences of ``/imu/delta_angle`` log times (= header
  stamps), gaps (a difference that is not Δt), and every stamp equal to start + n·Δt;
* counts: every topic holds what was published (steps, truth steps + 1);
* lateness, from the emulator (``lateness_file``): send time of tact n minus its due time
  t0 + n·Δt on the monotonic clock, p50/p99/max, the mean of the first and last 1000 tacts
  and the least-squares trend (cumulative lag shows as a positive trend);
* rate: tacts per wall second at the recorder (bag receive times, first to last) against
  1/Δt, and the recorder's end-to-end lag (receive time of tact n − n·Δt, less its minimum
  over the run), which also catches consumers falling behind;
* CPU seconds of each node (psutil);
* the machine's floor first, in the same run (benchmarks/realtime_floor.py): a bare rclpy
  publisher of the same topics at the same rate and priority, its CPU, its lateness and the
  outside subscriber's jitter, as the pipeline's figures are judged against them;
* what an outside stack sees: a separate rclpy process subscribed to ``imu/data_raw``
  (best effort, as imu_tools subscribes) records each message's age, its rmw reception time
  minus its header stamp; the delivery jitter is p99 − p50 of the age.

Each rate runs with the ideal sensor and then, in the same invocation, with the IMU error model
``--imu`` (default benchmarks/imu_full.yaml: every term of every sensor on; ``none`` skips it),
so the lateness with errors stands beside its baseline; with ``--recorder-idle`` each of those
runs again with ``qref run --recorder-idle`` (the consumers at SCHED_IDLE), right after it.

    .venv/bin/python benchmarks/realtime_accuracy.py [--rates 200,1000,2000] [--seconds 60]
        [--priority 20] [--spin-before 0.00005] [--imu FILE|PRESET|none] [--recorder-idle]
        [--floor-seconds 20] [--keep DIR]
"""
from __future__ import annotations

import argparse
import contextlib
import io
import itertools
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from typing import Dict, List, Optional

import numpy as np
import psutil
from qref_ros.bag.reader import mcap_files
from qref_ros.bag.recovery.scan import FileScan
from qref_ros.cli import live
from qref_ros.cli import main as cli
from qref_ros.core.timegrid import steps_for
from qref_ros.ros.nodes.realtime import REALTIME_SPECS
from qref_ros.runs import pipeline, processes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realtime_floor import floor_line, outside_ages, OUTSIDE_SUBSCRIBER, run_floor  # noqa: E402

NODES = ('gyro_emulator', 'consumers', 'attitude_integrator', 'drift_evaluator')
"""Node processes: the emulator, and the composed consumers or the two apart."""
WINDOW = 1000


class CpuSampler(threading.Thread):
    """CPU seconds of the node children of this process, sampled until stopped."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.stop = threading.Event()
        self.cpu_s: Dict[str, float] = {}

    def run(self) -> None:
        """Sample every 0.5 s; the last sample before a node exits is its total."""
        while not self.stop.wait(0.5):
            for child in psutil.Process().children():
                try:
                    line = ' '.join(child.cmdline())
                    times = child.cpu_times()
                except psutil.Error:
                    continue
                for name in NODES:
                    if f'qref_ros.ros.nodes.{name}' in line:
                        self.cpu_s[name] = times.user + times.system


def bag_times(bag: Path) -> Dict[str, Dict[str, np.ndarray]]:
    """Log times (stamps) and publish times (receive times) per topic, ns, in file order."""
    stamps: Dict[str, List[int]] = {}
    received: Dict[str, List[int]] = {}
    for file in mcap_files(bag)[1]:
        for channel, message in FileScan(file).messages():
            stamps.setdefault(channel.topic, []).append(message.log_time)
            received.setdefault(channel.topic, []).append(message.publish_time)
    return {topic: {'stamp': np.array(stamps[topic], dtype=np.int64),
                    'received': np.array(received[topic], dtype=np.int64)} for topic in stamps}


def percentiles_us(values_ns: np.ndarray) -> Dict[str, float]:
    """p50, p99 and max of ``values_ns`` in µs."""
    if values_ns.size == 0:
        return {'p50': float('nan'), 'p99': float('nan'), 'max': float('nan')}
    return {'p50': float(np.percentile(values_ns, 50)) / 1e3,
            'p99': float(np.percentile(values_ns, 99)) / 1e3,
            'max': float(values_ns.max()) / 1e3}


TREND_WINDOW_S = 0.25
"""Trends are fitted to the medians of windows this long (model time)."""


def trend_us_per_s(values_ns: np.ndarray, dt: float) -> float:
    """
    Slope of ``values_ns`` over model time, µs per s (0 = no lag builds); robust to a stall.

    Theil–Sen (the median of the pairwise slopes) through the medians of TREND_WINDOW_S
    windows: lag that builds moves every window, while a one-off stall the emulator then
    catches up on moves one or two of them (a least-squares slope would take it for a trend).
    Stalls are reported as the maximum lateness instead.
    """
    per = max(1, round(TREND_WINDOW_S / dt))
    count = values_ns.size // per
    if count < 2:
        return 0.0
    medians = np.median(values_ns[:count * per].reshape(count, per), axis=1) / 1e3
    t = (np.arange(count) + 0.5) * per * dt
    i, j = np.triu_indices(count, 1)
    return float(np.median((medians[j] - medians[i]) / (t[j] - t[i])))


def analyse(bag: Path, lateness_file: Path, dt: float, duration: float) -> Dict[str, object]:
    """Judge one run by its bag and the emulator's lateness file."""
    steps = steps_for(dt, duration)
    dt_ns = round(dt * 1e9)
    times = bag_times(bag)
    counts = {topic: int(t['stamp'].size) for topic, t in times.items()}
    delta = times.get('/imu/delta_angle', {'stamp': np.zeros(0, np.int64),
                                           'received': np.zeros(0, np.int64)})
    truth = times.get('/truth/orientation', {'stamp': np.zeros(0, np.int64)})
    start_ns = int(truth['stamp'][0]) if truth['stamp'].size else 0
    stamps = np.sort(delta['stamp'])
    steps_seen = np.diff(stamps)
    exact = (stamps.size == steps and bool(np.all(
        stamps == start_ns + dt_ns * np.arange(1, steps + 1, dtype=np.int64))))
    received = delta['received']
    order = np.argsort(delta['stamp'], kind='stable')
    received = received[order]
    # Receive time minus schedule, offset so that the fastest delivery of the run is 0.
    lag = received - dt_ns * np.arange(received.size, dtype=np.int64)
    lag = lag - lag.min() if lag.size else lag
    # The rate follows from the robust trend of the receive times against the schedule: the
    # endpoints alone would count the recorder's backlog at the start (tens of ms) as a rate
    # error, and a least-squares fit a one-off stall and its catch-up.
    rate = (1.0 / (dt * (1.0 + trend_us_per_s(lag, dt) * 1e-6))
            if received.size > 1 else float('nan'))
    late = np.fromfile(lateness_file, dtype=np.int64) if lateness_file.exists() \
        else np.zeros(0, np.int64)
    return {
        'steps': steps, 'counts': counts,
        'gaps': int(np.count_nonzero(steps_seen != dt_ns)),
        'stamps_exact': exact,
        'rate_hz': rate, 'rate_error_pct': 100.0 * (rate * dt - 1.0),
        'lateness': percentiles_us(late), 'lateness_count': int(late.size),
        'lateness_first_last_us': (float(late[:WINDOW].mean()) / 1e3 if late.size else 0.0,
                                   float(late[-WINDOW:].mean()) / 1e3 if late.size else 0.0),
        'lateness_trend_us_s': trend_us_per_s(late, dt),
        'late_over_1ms': int(np.count_nonzero(late >= 1_000_000)),
        'recorder_lag': percentiles_us(lag),
        'recorder_lag_first_last_us': (float(lag[:WINDOW].mean()) / 1e3 if lag.size else 0.0,
                                       float(lag[-WINDOW:].mean()) / 1e3 if lag.size else 0.0),
        'recorder_lag_trend_us_s': trend_us_per_s(lag, dt),
    }


FULL_MODEL = Path(__file__).resolve().parent / 'imu_full.yaml'
SPIN_BEFORE_S = next(s.default for s in REALTIME_SPECS if s.name == 'spin_before')


def run_rate(rate_hz: float, seconds: float, root: Path, priority: int, spin_before: float,
             domain: int, imu: Optional[str] = None, idle: bool = False) -> Dict[str, object]:
    """Run the pipeline at ``rate_hz`` for ``seconds`` (IMU errors ``imu``) and analyse it."""
    dt = round(1.0 / rate_hz, 9)
    name = f'rt_{rate_hz:g}hz' + ('_errors' if imu else '')
    bag = root / name
    lateness_file = root / f'{name}_lateness.bin'
    argv = ['run', '--config', str(Path(__file__).resolve().parents[1] / 'config'
                                   / 'paper_fig3.yaml'),
            '--dt', repr(dt), '--duration', repr(float(seconds)), '--clock', 'realtime',
            '--bag', str(bag), '--overwrite', '--quiet'] + (['--imu', imu] if imu else []) + (
                ['--recorder-idle'] if idle else [])
    settings, options = live.resolve(cli.build_parser().parse_args(argv), {
        'lateness_file': str(lateness_file), 'realtime_priority': priority,
        'spin_before': spin_before})
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    ages_file = root / f'{name}_outside.npy'
    outside = subprocess.Popen([sys.executable, '-c', OUTSIDE_SUBSCRIBER, str(ages_file)])
    sampler = CpuSampler()
    sampler.start()
    output = io.StringIO()
    with contextlib.redirect_stdout(output):
        code = pipeline.run_pipeline(settings, options)
    sampler.stop.set()
    sampler.join()
    outside.send_signal(signal.SIGINT)
    outside.wait(timeout=30)
    result = analyse(bag, lateness_file, dt, seconds)
    result['outside'] = outside_ages(ages_file)
    result.update({'rate': rate_hz, 'dt': dt, 'seconds': seconds, 'exit_code': code,
                   'imu': imu or 'ideal', 'idle': idle,
                   'cpu_s': dict(sampler.cpu_s), 'output': output.getvalue()})
    log = bag.parent / f'{bag.name}_logs' / 'gyro_emulator.log'
    result['emulator_line'] = next((line for line in log.read_text().splitlines()
                                    if 'lateness over' in line or 'refused' in line), '')
    return result


def print_result(r: Dict[str, object]) -> None:
    """Print the figures of one rate."""
    expected = {'/imu/data_raw': r['steps'], '/imu/delta_angle': r['steps'],
                '/imu/delta_velocity': r['steps'], '/truth/orientation': r['steps'] + 1,
                '/attitude/orientation': r['steps'],
                '/imu/data': r['steps'], '/drift/error': r['steps']}
    lost = {t: n - r['counts'].get(t, 0) for t, n in expected.items()
            if r['counts'].get(t, 0) != n}
    late, lag = r['lateness'], r['recorder_lag']
    print(f'--- {r["rate"]:g} Hz (dt {r["dt"]:g} s) for {r["seconds"]:g} s, sensor '
          f'{r["imu"]}{", --recorder-idle" if r["idle"] else ""}: {r["steps"]} tacts, '
          f'qref run exit {r["exit_code"]}')
    print(f'  counts            {"all topics complete" if not lost else f"short: {lost}"}')
    print(f'  stamps            {r["gaps"]} gaps, '
          f'{"every stamp = start + n*dt" if r["stamps_exact"] else "NOT exact"}')
    print(f'  rate at recorder  {r["rate_hz"]:.3f} Hz ({r["rate_error_pct"]:+.4f} % of nominal)')
    print(f'  lateness          p50 {late["p50"]:.0f} us, p99 {late["p99"]:.0f} us, '
          f'max {late["max"]:.0f} us; {r["late_over_1ms"]} of {r["lateness_count"]} >= 1 ms')
    first, last = r['lateness_first_last_us']
    print(f'  cumulative lag    lateness mean first/last {WINDOW}: {first:.1f}/{last:.1f} us, '
          f'trend {r["lateness_trend_us_s"]:+.3f} us/s')
    first, last = r['recorder_lag_first_last_us']
    print(f'  recorder lag      p50 {lag["p50"]:.0f} us, p99 {lag["p99"]:.0f} us, '
          f'max {lag["max"]:.0f} us; mean first/last {WINDOW}: {first:.0f}/{last:.0f} us, '
          f'trend {r["recorder_lag_trend_us_s"]:+.3f} us/s')
    print('  cpu               ' + ', '.join(f'{name} {r["cpu_s"].get(name, 0):.1f} s'
                                             for name in NODES if name in r['cpu_s']))
    out = r['outside']
    print(f'  outside subscriber {out["count"]} messages (best effort): age p50 '
          f'{out["p50"]:.3f} ms, p99 {out["p99"]:.3f} ms, max {out["max"]:.3f} ms; jitter '
          f'p99 - p50 {out["p99"] - out["p50"]:.3f} ms')
    print(f'  emulator          {r["emulator_line"]}')


def main(argv: Optional[List[str]] = None) -> int:
    """Run every rate and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rates', default='200,1000,2000', help='Hz, comma separated')
    parser.add_argument('--seconds', type=float, default=60.0, help='model time per rate')
    parser.add_argument('--priority', type=int, default=processes.REALTIME_PRIORITY,
                        help='SCHED_FIFO priority of the emulator thread (0 = normal)')
    parser.add_argument('--spin-before', type=float, default=SPIN_BEFORE_S,
                        help='busy-wait before each due time, s')
    parser.add_argument('--imu', default=str(FULL_MODEL),
                        help='IMU error model run beside the ideal sensor (none: ideal only)')
    parser.add_argument('--recorder-idle', action='store_true',
                        help="also run each rate and sensor with qref run's --recorder-idle "
                        '(the consumers at SCHED_IDLE), right after the default run')
    parser.add_argument('--floor-seconds', type=float, default=20.0,
                        help="the machine's floor (realtime_floor.py) before each rate, s "
                        '(0: none)')
    parser.add_argument('--keep', help='keep bags and lateness files in this directory')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    base_domain = int(os.environ.get('ROS_DOMAIN_ID', '60'))
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='qref_rt_'))
    root.mkdir(parents=True, exist_ok=True)
    print(f'load average before: {os.getloadavg()}, cpus {os.cpu_count()}, priority '
          f'{args.priority}, spin_before {args.spin_before:g} s')
    try:
        models = [None] + ([args.imu] if args.imu != 'none' else [])
        ways = [False] + ([True] if args.recorder_idle else [])
        for k, rate in enumerate(float(x) for x in args.rates.split(',')):
            if args.floor_seconds > 0:
                os.environ['ROS_DOMAIN_ID'] = str((base_domain + 4 * k + 3) % 100
                                                  + 100 * (base_domain >= 100))
                print(f'--- {rate:g} Hz ' + floor_line(
                    run_floor(rate, args.floor_seconds, args.priority, root)))
            for j, (imu, idle) in enumerate(itertools.product(models, ways)):
                result = run_rate(rate, args.seconds, root, args.priority, args.spin_before,
                                  (base_domain + 4 * k + j) % 100 + 100 * (base_domain >= 100),
                                  imu, idle)
                print_result(result)
                sys.stdout.flush()
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

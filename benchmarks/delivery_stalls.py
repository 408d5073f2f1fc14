"""
Delivery stalls an outside stack sees from ``qref run --clock realtime``, over many runs.

Each run starts an outside rclpy subscriber of ``imu/data_raw`` (best effort, as imu_tools
subscribes; benchmarks/realtime_floor.py's), waits until it is up, then runs
``qref run --clock realtime`` for ``--seconds`` of model time at ``--rate``. From what the
subscriber received: the count against the tacts published, the largest gap between two
consecutive arrivals less Δt (a stall: nothing arrived for that long), and the delivery
jitter, p99 − p50 of the age (arrival − header stamp). The run's discovery range is
``--range`` (LOCALHOST, SUBNET, …) for every process. Baseline, in the same run: the bare
rclpy publisher of realtime_floor.py past the same subscriber, ``--baseline-runs`` times
spread among the runs. Prints one line per run and the spread.

    .venv/bin/python benchmarks/delivery_stalls.py [--runs 20] [--seconds 20] [--rate 1000]
        [--range LOCALHOST] [--limit-ms 20] [--baseline-runs 3]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional

import numpy as np
from qref_ros.bag import iter_messages

sys.path.insert(0, str(Path(__file__).resolve().parent))
from realtime_floor import OUTSIDE_SUBSCRIBER, run_floor  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PRIORITY = 20
"""The baseline publisher's SCHED_FIFO priority: qref run's realtime_priority."""
SUBSCRIBER_UP_S = 3.0
"""Time the subscriber gets to start and be discovered before the run starts."""


def run_once(rate_hz: float, seconds: float, root: Path, index: int) -> Dict[str, float]:
    """Run the pipeline once past an outside subscriber; return what it saw."""
    received = root / f'outside_{index}.npy'
    subscriber = subprocess.Popen([sys.executable, '-c', OUTSIDE_SUBSCRIBER, str(received)])
    time.sleep(SUBSCRIBER_UP_S)  # rclpy import and init; the run waits for its own nodes
    try:
        run = subprocess.run(
            [sys.executable, '-m', 'qref_ros', 'run', '--clock', 'realtime', '--dt',
             repr(1.0 / rate_hz), '--duration', repr(seconds), '--bag', str(root / f'bag_{index}'),
             '--quiet'], cwd=ROOT, capture_output=True, text=True, timeout=seconds + 180)
    finally:
        subscriber.send_signal(signal.SIGINT)
        subscriber.wait(timeout=30)
    if run.returncode != 0:
        raise RuntimeError(f'qref run failed: {run.stderr.strip()[-500:]}')
    data = np.load(received) if received.exists() else np.zeros((0, 2), dtype=np.int64)
    sent = np.array([t for _, _, t, _ in iter_messages(root / f'bag_{index}', ['/imu/data_raw'])])
    first = int(np.searchsorted(np.sort(sent), data[:, 0].min())) if len(data) else -1
    return {**received_figures(data, rate_hz), 'tacts': round(seconds * rate_hz),
            'first': first}


def received_figures(data: np.ndarray, rate_hz: float) -> Dict[str, float]:
    """Count, largest arrival gap less Δt, jitter and median age of (stamp, arrival) rows."""
    if len(data) < 2:
        return {'count': float(len(data)), 'stall_ms': float('nan'),
                'jitter_ms': float('nan'), 'age_p50_ms': float('nan')}
    age_ms = (data[:, 1] - data[:, 0]) * 1e-6
    return {'count': float(len(data)),
            'stall_ms': float((np.diff(np.sort(data[:, 1])).max() - 1e9 / rate_hz) * 1e-6),
            'jitter_ms': float(np.percentile(age_ms, 99) - np.median(age_ms)),
            'age_p50_ms': float(np.median(age_ms))}


def floor_once(rate_hz: float, seconds: float, root: Path) -> Dict[str, float]:
    """Run the baseline: a bare rclpy publisher (realtime_floor.py) past the subscriber."""
    run_floor(rate_hz, seconds, PRIORITY, root)
    data = np.load(root / f'floor_{rate_hz:g}hz_outside.npy')
    return received_figures(data, rate_hz)


def main(argv: Optional[List[str]] = None) -> int:
    """Run the pipeline ``--runs`` times and print the stalls."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--seconds', type=float, default=20.0, help='model time per run')
    parser.add_argument('--rate', type=float, default=1000.0, help='Hz')
    parser.add_argument('--range', default='LOCALHOST', help='ROS_AUTOMATIC_DISCOVERY_RANGE')
    parser.add_argument('--limit-ms', type=float, default=20.0,
                        help='a stall above this is counted')
    parser.add_argument('--baseline-runs', type=int, default=3,
                        help='runs of the bare publisher, spread among the pipeline runs')
    args = parser.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = args.range
    results, floors = [], []
    spread = {round(k * (args.runs - 1) / max(args.baseline_runs - 1, 1))
              for k in range(args.baseline_runs)}
    with tempfile.TemporaryDirectory(prefix='qref_stalls_') as root:
        for index in range(args.runs):
            if index in spread:
                floors.append(floor_once(args.rate, args.seconds, Path(root)))
                print(f'baseline: {floors[-1]["count"]:.0f} received, stall '
                      f'{floors[-1]["stall_ms"]:.2f} ms, jitter p99 - p50 '
                      f'{floors[-1]["jitter_ms"]:.2f} ms', flush=True)
            r = run_once(args.rate, args.seconds, Path(root), index)
            results.append(r)
            print(f'run {index + 1:2d}: {r["count"]:.0f} of {r["tacts"]} received (from tact '
                  f'{r["first"] + 1}), stall '
                  f'{r["stall_ms"]:.2f} ms, jitter p99 - p50 {r["jitter_ms"]:.2f} ms, age p50 '
                  f'{r["age_p50_ms"]:.3f} ms', flush=True)
    stalls = [r['stall_ms'] for r in results]
    over = sum(stall > args.limit_ms for stall in stalls)
    print(f'{args.range}, {args.runs} runs of {args.seconds:g} s at {args.rate:g} Hz: stall '
          f'median {statistics.median(stalls):.2f} ms, max {max(stalls):.2f} ms; '
          f'{over} runs above {args.limit_ms:g} ms; jitter median '
          f'{statistics.median(r["jitter_ms"] for r in results):.2f} ms; load '
          f'{os.getloadavg()[0]:.2f}')
    if floors:
        print(f'baseline, {len(floors)} runs of the bare publisher: stall median '
              f'{statistics.median(f["stall_ms"] for f in floors):.2f} ms, max '
              f'{max(f["stall_ms"] for f in floors):.2f} ms; jitter median '
              f'{statistics.median(f["jitter_ms"] for f in floors):.2f} ms')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

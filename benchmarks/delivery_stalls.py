"""
Delivery stalls an outside stack sees from ``qref run --clock realtime``, over many runs.

Each run starts an outside rclpy subscriber of ``imu/data_raw`` (best effort, as imu_tools
subscribes; benchmarks/realtime_floor.py's), waits until it is up, then runs
``qref run --clock realtime`` for ``--seconds`` of model time at ``--rate``. From what the
subscriber received: the count against the tacts published, the largest gap between two
consecutive arrivals less Δt (a stall: nothing arrived for that long), and the delivery
jitter, p99 − p50 of the age (arrival − header stamp). The run's discovery range is
``--range`` (LOCALHOST, SUBNET, …) for every process. Prints one line per run and the spread.

    .venv/bin/python benchmarks/delivery_stalls.py [--runs 20] [--seconds 20] [--rate 1000]
        [--range LOCALHOST] [--limit-ms 20]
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
from realtime_floor import OUTSIDE_SUBSCRIBER  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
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
    dt_ns = round(1e9 / rate_hz)
    sent = np.array([t for _, _, t, _ in iter_messages(root / f'bag_{index}', ['/imu/data_raw'])])
    first = int(np.searchsorted(np.sort(sent), data[:, 0].min())) if len(data) else -1
    arrivals = np.sort(data[:, 1])
    age_ms = (data[:, 1] - data[:, 0]) * 1e-6
    return {'count': float(len(data)), 'tacts': round(seconds * rate_hz), 'first': first,
            'stall_ms': float((np.diff(arrivals).max() - dt_ns) * 1e-6) if len(data) > 1
            else float('nan'),
            'jitter_ms': float(np.percentile(age_ms, 99) - np.median(age_ms)) if len(data)
            else float('nan'),
            'age_p50_ms': float(np.median(age_ms)) if len(data) else float('nan')}


def main(argv: Optional[List[str]] = None) -> int:
    """Run the pipeline ``--runs`` times and print the stalls."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--seconds', type=float, default=20.0, help='model time per run')
    parser.add_argument('--rate', type=float, default=1000.0, help='Hz')
    parser.add_argument('--range', default='LOCALHOST', help='ROS_AUTOMATIC_DISCOVERY_RANGE')
    parser.add_argument('--limit-ms', type=float, default=20.0,
                        help='a stall above this is counted')
    args = parser.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = args.range
    results = []
    with tempfile.TemporaryDirectory(prefix='qref_stalls_') as root:
        for index in range(args.runs):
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
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

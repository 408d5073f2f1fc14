"""
The latency figure ``qref hil`` gates on, over many runs of the same stack.

Each run starts the test stack (test/support/madgwick_node.py: the ahrs Madgwick filter as an rclpy
node, stamping its estimates with the input's stamps) and ``qref hil --clock realtime`` for
``--seconds`` of model time at ``--rate``; the report's latency p50/p99/max (arrival of the
estimate at the evaluator − its stamp, over the judged estimates) is collected. Prints one
line per run and the spread of p99: its median, its largest, and the runs whose p99 is more
than 10 times the median.

    .venv/bin/python benchmarks/hil_latency.py [--runs 20] [--seconds 10] [--rate 100]
        [--range LOCALHOST]
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
from typing import Dict, List, Optional

ROOT = Path(__file__).resolve().parents[1]
STACK = ROOT / 'test' / 'support' / 'madgwick_node.py'


def run_once(seconds: float, rate_hz: float, root: Path, index: int) -> Dict[str, float]:
    """One qref hil run of the test stack; return its report's figures."""
    stack = subprocess.Popen([sys.executable, str(STACK)], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    report = root / f'report_{index}.json'
    try:
        run = subprocess.run(
            [sys.executable, '-m', 'qref_ros', 'hil', '--config', 'paper_fig3', '--dt',
             repr(1.0 / rate_hz), '--duration', repr(seconds), '--bag', str(root / f'bag_{index}'),
             '--report', str(report), '--quiet'], cwd=ROOT, capture_output=True, text=True,
            timeout=seconds + 180)
    finally:
        stack.send_signal(signal.SIGINT)
        stack.wait(timeout=30)
    figures = json.loads(report.read_text())
    if run.returncode != 0:
        raise RuntimeError(f'qref hil failed: {run.stdout.strip()[-400:]}')
    keys = ('latency_ms_p50', 'latency_ms_p99', 'latency_ms_max', 'estimates_judged', 'tacts')
    return {k: figures[k] for k in keys}


def main(argv: Optional[List[str]] = None) -> int:
    """Run the stack under qref hil ``--runs`` times and print the latency spread."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--seconds', type=float, default=10.0, help='model time per run')
    parser.add_argument('--rate', type=float, default=100.0, help='Hz')
    parser.add_argument('--range', default='LOCALHOST', help='ROS_AUTOMATIC_DISCOVERY_RANGE')
    args = parser.parse_args(argv)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = args.range
    results = []
    with tempfile.TemporaryDirectory(prefix='qref_hil_latency_') as root:
        for index in range(args.runs):
            r = run_once(args.seconds, args.rate, Path(root), index)
            results.append(r)
            print(f'run {index + 1:2d}: {r["estimates_judged"]} of {r["tacts"]} judged, latency '
                  f'p50 {r["latency_ms_p50"]:.2f} ms, p99 {r["latency_ms_p99"]:.2f} ms, max '
                  f'{r["latency_ms_max"]:.2f} ms', flush=True)
    p99 = [r['latency_ms_p99'] for r in results]
    median = statistics.median(p99)
    outliers = [round(v, 2) for v in p99 if v > 10 * median]
    print(f'{args.range}, {args.runs} runs of {args.seconds:g} s at {args.rate:g} Hz: latency '
          f'p99 median {median:.2f} ms, min {min(p99):.2f} ms, max {max(p99):.2f} ms; '
          f'{len(outliers)} above 10x the median {outliers}; largest single latency '
          f'{max(r["latency_ms_max"] for r in results):.2f} ms; load {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

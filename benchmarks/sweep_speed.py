"""
Sweep speed: ``qref sweep`` of a 1,000-case grid on the local pool against a serial loop.

The sweep is the whole command run in this process (pool start and kernel warm-up, every
case, results.csv written and flushed, the heat map), timed from outside. The baseline is a
plain loop of ``run_experiment`` over the same cases in this process, kernels already loaded:
no peak rate, no file. Each is repeated; medians of cases per second and their ratio are
printed, beside the speed-up the machine itself offers at the time (the same loop in one and
in N processes at once; on a shared machine it is often well below N).

Usage: ``python benchmarks/sweep_speed.py [--workers N] [--repeats N] [--dt S] [--duration S]``
(default 2·10⁵ steps a case, Δt = 0.1 s over 20,000 s).
"""
from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import contextlib
import io
import json
import statistics
import tempfile
import time
from typing import List

from qref_ros.cli import main as cli
from qref_ros.core.experiment import run_experiment
from qref_ros.studies.engine import warm_kernels
from qref_ros.studies.sweep import Case, grid_cases

GRID = ['--k3', '-0.05:0.05:25', '--xi', '0:1:40']
"""25 × 40 = 1,000 cases of model (3), third_order."""


def cases(dt: float, duration: float) -> List[Case]:
    """Return the grid's cases, as the command builds them."""
    from qref_ros.studies.sweep import parse_grid

    axes = {'k3': parse_grid('--k3', GRID[1]), 'xi': parse_grid('--xi', GRID[3])}
    params = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
    return grid_cases('precession', params, axes, ['third_order'], dt, duration)


def serial_loop(grid: List[Case]) -> float:
    """Run every case with run_experiment in this process; return elapsed seconds."""
    begin = time.perf_counter()
    for case in grid:
        run_experiment(case.reference_model(), case.algorithm, case.dt, case.duration)
    return time.perf_counter() - begin


def _slice_rate(grid: List[Case]) -> float:
    warm_kernels()
    return len(grid) / serial_loop(grid)


def capacity(grid: List[Case], workers: int) -> float:
    """
    Return how many times one process's throughput ``workers`` processes give right now.

    The same serial loop over a slice of the grid, alone and then in ``workers`` processes at
    once: the most any pool can gain on this machine under its current load.
    """
    one = _slice_rate(grid)
    with ProcessPoolExecutor(workers) as pool:
        pool.submit(warm_kernels).result()
        together = sum(pool.map(_slice_rate, [grid] * workers))
    return together / one


def sweep(workers: int, dt: float, duration: float) -> float:
    """Run ``qref sweep`` of the grid on a fresh local pool; return elapsed seconds."""
    with tempfile.TemporaryDirectory() as out:
        stdout = io.StringIO()
        begin = time.perf_counter()
        with contextlib.redirect_stdout(stdout):
            code = cli.main(['sweep', *GRID, '--dt', repr(dt), '--duration', repr(duration),
                             '--out', out, '--workers', str(workers), '--quiet', '--json'])
        elapsed = time.perf_counter() - begin
    report = json.loads(stdout.getvalue())
    if code != 0 or report['ran'] != 1000:
        raise SystemExit(f'sweep failed: exit {code}, {report["ran"]} cases')
    return elapsed


def main() -> None:
    """Measure both and print medians and the ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--workers', type=int, default=2)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--dt', type=float, default=0.1, help='tact of every case, s')
    parser.add_argument('--duration', type=float, default=20000.0, help='span of every case, s')
    args = parser.parse_args()
    grid = cases(args.dt, args.duration)
    warm_kernels()
    serial, pooled, rooms = [], [], []
    for _ in range(args.repeats):  # interleaved, so all three see the same machine load
        serial.append(len(grid) / serial_loop(grid))
        pooled.append(len(grid) / sweep(args.workers, args.dt, args.duration))
        rooms.append(capacity(grid[:100], args.workers))
    s, p, room = (statistics.median(x) for x in (serial, pooled, rooms))
    print(f'cases                      {len(grid)} (k3 × xi, third_order, dt {args.dt:g} s, '
          f'{args.duration:g} s: {grid[0].duration / grid[0].dt:.0f} steps each)')
    print(f'serial run_experiment loop {s:8.1f} cases/s (median of {args.repeats}: '
          + ', '.join(f'{x:.1f}' for x in serial) + ')')
    print(f'qref sweep, {args.workers} workers       {p:8.1f} cases/s (median of '
          f'{args.repeats}: ' + ', '.join(f'{x:.1f}' for x in pooled) + ')')
    print(f'ratio                      {p / s:.2f}x')
    print(f'machine                    {args.workers} busy processes got {room:.2f}x the '
          'throughput of one (median; ' + ', '.join(f'{x:.2f}' for x in rooms) + ')')


if __name__ == '__main__':
    main()

"""
Memory and time of the end of a run: ``qref run``'s own peak RSS, and its end-of-run work.

Two parts, in one invocation:

1. Live: ``qref run --clock realtime`` at 1 kHz for ``--live-seconds``. The ``qref`` process
   itself (not its node children) is sampled with psutil every 0.1 s: its peak RSS, and the
   seconds from the emulator child's exit (it exits once its last tact is published) to
   ``qref run``'s own exit: the end-of-run drain, check, drift summary and plot.
2. Scaling: ``qref record`` bags of ``--live-seconds`` and ten times as long (same model and
   Δt). Each bag's end-of-run work (``read_bag_info`` and ``plot_bag``: the bag check, the
   streamed drift summary and the plot that ``qref run`` does after its last tact) runs in a
   fresh process, whose peak RSS (``ru_maxrss``) is reported beside the same process's RSS
   after its imports (the same-run baseline), with the seconds it took.

    .venv/bin/python benchmarks/run_end_memory.py [--live-seconds 360] [--dt 0.001]
        [--work DIR] [--skip-live] [--skip-scaling] [--keep]

The work folder (default: a new temporary one) holds the bags; it is deleted afterwards unless
``--keep``.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Dict, List

import psutil

MB = 1024.0 * 1024.0
SAMPLE_S = 0.1
QREF = [sys.executable, '-m', 'qref_ros']
MODEL = ['--config', 'paper_fig3']

END_WORK = """
import json, resource, sys, time
from pathlib import Path
from qref_ros.bag import read_bag_info
from qref_ros.runs.processes import plot_bag
import matplotlib.pyplot
baseline_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
start = time.monotonic()
info = read_bag_info(Path(sys.argv[1]))
plot_bag(Path(sys.argv[1]))
print(json.dumps({'messages': info.message_count, 'seconds': time.monotonic() - start,
                  'baseline_kb': baseline_kb,
                  'peak_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def live(seconds: float, dt: float, work: Path) -> Dict[str, float]:
    """Run ``qref run`` live; return its own peak RSS and its seconds after the emulator."""
    bag = work / 'live'
    command = [*QREF, 'run', *MODEL, '--dt', str(dt), '--duration', str(seconds),
               '--clock', 'realtime', '--quiet', '--bag', str(bag)]
    with open(work / 'live.out', 'w') as out:
        process = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
        watched = psutil.Process(process.pid)
        peak, emulator_gone, emulator_seen = 0, 0.0, False
        while process.poll() is None:
            try:
                peak = max(peak, watched.memory_info().rss)
                children = watched.children()
            except psutil.Error:  # qref run has just exited
                break
            running = any(_is_emulator(child) for child in children)
            emulator_seen = emulator_seen or running
            if emulator_seen and not running and not emulator_gone:
                emulator_gone = time.monotonic()
            time.sleep(SAMPLE_S)
        process.wait()
        ended = time.monotonic()
    if process.returncode != 0:
        raise SystemExit(f'qref run exited {process.returncode}: see {work / "live.out"}')
    return {'peak_rss_mb': peak / MB,
            'after_emulator_s': ended - emulator_gone if emulator_gone else float('nan')}


def _is_emulator(process: psutil.Process) -> bool:
    """Tell whether ``process`` is a running gyro_emulator (not a zombie, not gone)."""
    try:
        return (process.status() != psutil.STATUS_ZOMBIE
                and any('gyro_emulator' in part for part in process.cmdline()))
    except psutil.Error:
        return False


def record(seconds: float, dt: float, bag: Path) -> float:
    """Write a ``qref record`` bag of ``seconds``; return the seconds it took."""
    start = time.monotonic()
    subprocess.run([*QREF, 'record', *MODEL, '--dt', str(dt), '--duration', str(seconds),
                    '--bag', str(bag)], check=True, stdout=subprocess.DEVNULL)
    return time.monotonic() - start


def end_work(bag: Path) -> Dict[str, float]:
    """Run the end-of-run work on ``bag`` in a fresh process; return its figures."""
    done = subprocess.run([sys.executable, '-c', END_WORK, str(bag)], check=True,
                          capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: List[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0], allow_abbrev=False)
    parser.add_argument('--live-seconds', type=float, default=360.0)
    parser.add_argument('--dt', type=float, default=0.001)
    parser.add_argument('--work', type=Path, default=None)
    parser.add_argument('--skip-live', action='store_true')
    parser.add_argument('--skip-scaling', action='store_true')
    parser.add_argument('--keep', action='store_true')
    args = parser.parse_args(argv)
    work = args.work or Path(tempfile.mkdtemp(prefix='qref-run-end-'))
    work.mkdir(parents=True, exist_ok=True)
    try:
        if not args.skip_live:
            figures = live(args.live_seconds, args.dt, work)
            print(f'live qref run {args.live_seconds:g} s at {1 / args.dt:g} Hz: peak RSS of '
                  f'qref itself {figures["peak_rss_mb"]:.0f} MB; exit '
                  f'{figures["after_emulator_s"]:.1f} s after the emulator\'s')
        for factor in () if args.skip_scaling else (1, 10):
            seconds = args.live_seconds * factor
            bag = work / f'record_{factor}x'
            made_s = record(seconds, args.dt, bag)
            size = sum(p.stat().st_size for p in bag.iterdir()) / MB
            result = end_work(bag)
            print(f'end-of-run work, {seconds:g} s bag ({result["messages"]} messages, '
                  f'{size:.0f} MB, recorded in {made_s:.0f} s): peak RSS '
                  f'{result["peak_kb"] / 1024:.0f} MB against {result["baseline_kb"] / 1024:.0f}'
                  f' MB after imports, {result["seconds"]:.1f} s')
            if not args.keep:
                shutil.rmtree(bag)
    finally:
        if not args.keep and args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == '__main__':
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    sys.exit(main())

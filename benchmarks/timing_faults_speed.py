"""
Cost of the timing faults in the emulator: its events per batch, with every fault on and off.

``EmulatorCore.events`` over ``--tacts`` tacts of the paper's figure-3 precession at 1 kHz in
batches of ``--batch`` (the live emulator's 50), as the real-time thread computes them ahead:
with every timing fault on (jitter, drops in runs, duplicates, bursts, delay, the clock's
offset, drift and jump) against the same core without timing faults, interleaved repeat by
repeat in the same run. Prints the median per batch (wall and CPU) and their ratio. Usage:
``python benchmarks/timing_faults_speed.py [--tacts N] [--batch N] [--repeats N]``.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Optional, Tuple

from qref_ros.core.models import make_model
from qref_ros.imu.timing import TimingConfig
from qref_ros.stream.processors import EmulatorCore

MODEL = make_model('precession', k1=-0.015, k2=0.025, k3=0.005, xi=0.6, eta=0.8)
FAULTS = TimingConfig(seed=1, stamp_jitter=2e-4, drop_probability=0.01, drop_burst_length=3.0,
                      duplicate_probability=0.01, burst_size=4, delay=0.005, clock_offset=0.3,
                      clock_drift=50.0, clock_jump_at=1.0, clock_jump=-0.01)


def one_pass(timing: Optional[TimingConfig], tacts: int, batch: int) -> Tuple[float, float]:
    """Return the wall and CPU seconds of computing every event of ``tacts`` tacts."""
    core = EmulatorCore(MODEL, 0.001, tacts * 0.001, start_ns=1_700_000_000_000_000_000,
                        timing=timing)
    wall, cpu = time.perf_counter(), time.process_time()
    first = 1
    while not core.done(first):
        _, taken = core.events(first, batch)
        first += len(taken.imu)
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    """Time both, interleaved; print the medians per batch."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--tacts', type=int, default=100_000)
    parser.add_argument('--batch', type=int, default=50)
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args()
    print(f'load average {os.getloadavg()[0]:.2f}')
    runs = {'without timing faults': [], 'every timing fault on': []}
    for _ in range(args.repeats):
        runs['without timing faults'].append(one_pass(None, args.tacts, args.batch))
        runs['every timing fault on'].append(one_pass(FAULTS, args.tacts, args.batch))
    batches = -(-args.tacts // args.batch)
    medians = {}
    for name, times in runs.items():
        wall = statistics.median(t[0] for t in times) / batches * 1e3
        cpu = statistics.median(t[1] for t in times) / batches * 1e3
        medians[name] = cpu
        print(f'{name:22s} per batch of {args.batch}: {wall:.3f} ms wall, {cpu:.3f} ms CPU')
    ratio = medians['every timing fault on'] / medians['without timing faults']
    print(f'ratio (CPU): {ratio:.2f}; load average {os.getloadavg()[0]:.2f} at the end')


if __name__ == '__main__':
    main()

"""Speed of ``qref record`` (qref_ros.runs.record.record_bag): bag messages written per second."""

from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import tempfile

from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.models import make_model
from qref_ros.runs.record import record_bag


def main() -> None:
    """Print the median messages/s of a few records of a paper case (figure 3 parameters)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--dt', type=float, default=0.001, help='tact, s')
    parser.add_argument('--duration', type=float, default=50.0, help='model time, s')
    parser.add_argument('--runs', type=int, default=3)
    parser.add_argument('--algorithm', default='third_order')
    parser.add_argument('--compression', nargs='+', default=['none', 'zstd'])
    args = parser.parse_args()
    model = make_model('precession', k1=-0.015, k2=0.025, k3=0.005, xi=0.6, eta=0.8)
    algorithm = make_algorithm(args.algorithm)
    with tempfile.TemporaryDirectory() as tmp:
        for compression in args.compression:
            results = [record_bag(Path(tmp) / 'bag', model, algorithm, args.dt, args.duration,
                                  start_ns=1_700_000_000 * 10**9, overwrite=True,
                                  compression=compression) for _ in range(args.runs)]
            rates = [r.messages_per_s for r in results]
            size = sum(f.stat().st_size for f in (Path(tmp) / 'bag').iterdir())
            print(f'{compression:5s} dt={args.dt:g} s, {args.duration:g} s: '
                  f'{results[0].messages} messages, median {statistics.median(rates):,.0f} '
                  f'msg/s (min {min(rates):,.0f}, max {max(rates):,.0f}), {size / 1e6:.1f} MB')


if __name__ == '__main__':
    main()

"""
Cost of Δv per tact (core.ideal_imu.delta_velocity) beside the rest of the exact stream.

Baseline, in the same run and interleaved: the increments (8) and the truth Λ(t_n) of the
same tacts, what the stream computed per tact without Δv. Both over ``--tacts`` tacts of a
model in chunks of 4096 (qref record's), median of ``--runs``; the lever-arm case adds the
closed-form lever-arm integral.
"""
from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable, List

import numpy as np
from qref_ros.core.ideal_imu import delta_velocity, gravity_rule
from qref_ros.core.models import make_model

CHUNK = 4096
CASES = {
    'paper figure 3, dt 1 ms': (make_model('precession', k1=-0.015, k2=0.025, k3=0.005, xi=0.6,
                                           eta=0.8), 0.001),
    'coning 2π rad/s, dt 10 ms': (make_model('coning', half_angle=0.01,
                                             coning_rate=2 * np.pi), 0.01),
}


def timed(work: Callable[[int], object], tacts: int) -> float:
    """Seconds to run ``work(first)`` over every chunk of ``tacts``."""
    begin = time.perf_counter()
    for first in range(1, tacts + 1, CHUNK):
        work(first)
    return time.perf_counter() - begin


def main() -> None:
    """Print, per case, tacts/s of the baseline, of Δv, and of Δv at a lever arm."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--tacts', type=int, default=10 ** 6)
    parser.add_argument('--runs', type=int, default=5)
    args = parser.parse_args()
    for name, (model, dt) in CASES.items():
        rule = gravity_rule(model.harmonics, dt)

        def baseline(first: int) -> None:
            model.increments(dt, CHUNK, start=first - 1)
            model.quaternion(np.arange(first, first + CHUNK) * dt)

        def velocity(first: int) -> None:
            delta_velocity(model, first, CHUNK, dt, rule=rule)

        def lever(first: int) -> None:
            delta_velocity(model, first, CHUNK, dt, lever_arm=(0.3, -0.2, 0.1), rule=rule)

        times: List[List[float]] = [[], [], []]
        for _ in range(args.runs):
            for slot, work in enumerate((baseline, velocity, lever)):
                times[slot].append(timed(work, args.tacts))
        rates = [args.tacts / statistics.median(t) / 1e6 for t in times]
        print(f'{name} ({rule.nodes} nodes x {rule.panels} panel): increments + truth '
              f'{rates[0]:.2f} M tacts/s; Δv {rates[1]:.2f} M tacts/s '
              f'({rates[0] / rates[1]:.2f} times the time of the baseline); Δv at a lever arm '
              f'{rates[2]:.2f} M tacts/s')


if __name__ == '__main__':
    main()

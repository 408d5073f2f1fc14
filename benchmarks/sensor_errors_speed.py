"""
Speed of the IMU error model: every gyro term on, beside the ideal path, in the same run.

The input is 10⁶ exact tacts of the paper's figure-3 precession at Δt = 0.01 s, computed once
outside the timing. Timed, per configuration (median of ``--repeats``): ``apply_gyro`` over the
whole run in batches of ``--batch`` tacts, the ideal model (inputs returned) against every gyro
term on (turn-on bias, I + M, g-sensitivity, white noise, random walk, Gauss–Markov, ramp,
saturation, quantisation with carry); the numpy twin of the compiled loop on fewer tacts (why
the loop is compiled); the whole IMU (gyro, accelerometer, magnetometer, all terms) per tact;
and one call per tact as the 1 kHz emulator makes it. For scale it also times the ideal offline
chain (run_experiment, its model compiled into the engine and, as a chain with errors would
run it, sampled by numpy into arrays) and prints what each would do with the gyro errors added
in series, 1/(1/chain + 1/errors): an estimate, not a measurement of a wired chain. Usage:
``python benchmarks/sensor_errors_speed.py [--tacts N] [--batch N] [--repeats N]``.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Callable, Tuple

from qref_ros.core.experiment import run_experiment
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream
from qref_ros.imu.sensor_errors import ImuErrorConfig, SensorErrorModel, SensorTermConfig

PARAMS = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
DT = 0.01
GYRO = SensorTermConfig(
    noise_density=3.39e-4, random_walk=3.88e-5, bias_stability=1e-4,
    bias_correlation_time=1000.0, turn_on_bias_sigma=8.7e-3, bias=(1e-3, -1e-3, 5e-4),
    rate_ramp=1e-7, scale_misalignment=(4e-4, -3e-4, 2.5e-4, 0.0, -3e-4, -1.5e-4, 0.0, 0.0,
                                        -3.5e-4),
    g_sensitivity=(4e-7, -5e-7, -3e-7, -2e-7, 9e-7, -8e-7, 1e-7, 5e-7, -6e-7),
    measurement_range=6.98, resolution=8.32e-7)
OTHERS = {
    'accelerometer': SensorTermConfig(noise_density=4e-3, random_walk=6e-3,
                                      bias_stability=1e-3, bias_correlation_time=300.0,
                                      turn_on_bias_sigma=0.196, measurement_range=160.0,
                                      resolution=1e-3),
    'magnetometer': SensorTermConfig(noise_density=2e-8, bias=(1e-6, 0.0, 0.0),
                                     resolution=1e-8),
}


def timed(run: Callable[[], None]) -> Tuple[float, float]:
    """Return the wall-clock and CPU seconds of one call of ``run``."""
    wall, cpu = time.perf_counter(), time.process_time()
    run()
    return time.perf_counter() - wall, time.process_time() - cpu


def gyro_pass(config: ImuErrorConfig, batch, size: int, compiled: bool = True,
              tacts: int | None = None) -> Callable[[], None]:
    """Return a run of ``apply_gyro`` over the first ``tacts`` tacts in batches of ``size``."""
    count = len(batch.index) if tacts is None else tacts

    def run() -> None:
        model = SensorErrorModel(config, compiled=compiled)
        state = model.start()
        for lo in range(0, count, size):
            hi = min(lo + size, count)
            model.apply_gyro(state, lo + 1, DT, batch.increment[lo:hi],
                             batch.specific_force[lo:hi])
    return run


def imu_pass(config: ImuErrorConfig, batch, size: int, tacts: int) -> Callable[[], None]:
    """Return a run of ``apply`` (all three sensors) over ``tacts`` tacts."""
    def run() -> None:
        model = SensorErrorModel(config)
        state = model.start()
        for lo in range(0, tacts, size):
            hi = min(lo + size, tacts)
            model.apply(state, lo + 1, DT, batch.increment[lo:hi], batch.specific_force[lo:hi],
                        batch.truth[lo:hi])
    return run


def rate(tacts: int, run: Callable[[], None], repeats: int) -> Tuple[float, float]:
    """Return the median tacts per wall-clock second and per CPU second over ``repeats``."""
    times = [timed(run) for _ in range(repeats)]
    return (statistics.median(tacts / wall for wall, _ in times),
            statistics.median(tacts / max(cpu, 1e-9) for _, cpu in times))


def main() -> None:
    """Measure and print the medians."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--tacts', type=int, default=1_000_000)
    parser.add_argument('--batch', type=int, default=4096)
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args()
    batch = GyroStream(make_model('precession', **PARAMS), DT, 0).batch(1, args.tacts)
    ideal = ImuErrorConfig()
    gyro = ImuErrorConfig(seed=1, gyroscope=GYRO)
    everything = ImuErrorConfig(seed=1, gyroscope=GYRO, **OTHERS)
    for config in (ideal, gyro):  # compile or load the kernels outside the timing
        gyro_pass(config, batch, args.batch, tacts=10_000)()
    imu_pass(everything, batch, args.batch, 10_000)()
    n = args.tacts
    ideal_rate = rate(n, gyro_pass(ideal, batch, args.batch), args.repeats)
    gyro_rate = rate(n, gyro_pass(gyro, batch, args.batch), args.repeats)
    one_batch = rate(n, gyro_pass(gyro, batch, n), args.repeats)
    twin_tacts = max(1, n // 20)
    twin_rate = rate(twin_tacts, gyro_pass(gyro, batch, args.batch, False, twin_tacts),
                     max(1, args.repeats // 2))
    imu_rate = rate(n, imu_pass(everything, batch, args.batch, n), args.repeats)
    live_tacts = 20_000
    live_rate = rate(live_tacts, imu_pass(everything, batch, 1, live_tacts), args.repeats)
    model = make_model('precession', **PARAMS)
    chains = {}
    for compiled in (True, False):
        run_experiment(model, 'third_order', DT, 10_000 * DT, compiled=compiled)
        chains[compiled] = statistics.median(
            n / run_experiment(model, 'third_order', DT, n * DT, compiled=compiled).elapsed_s
            for _ in range(args.repeats))
    print(f'machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}')
    print(f'{n} tacts, batches of {args.batch}, median of {args.repeats} repeats '
          '(per wall-clock second; per CPU second):')

    def line(label: str, rates: Tuple[float, float], scale: float = 1e6,
             unit: str = 'M tacts/s') -> None:
        print(f'  {label:<40} {rates[0] / scale:8.2f} {unit}; {rates[1] / scale:8.2f} '
              f'({1e9 / rates[1]:.0f} ns/tact of CPU)')

    line('ideal path (inputs returned)', ideal_rate)
    line('every gyro term on (compiled loop)', gyro_rate)
    line('every gyro term on, one batch', one_batch)
    line(f'every gyro term on, numpy twin ({twin_tacts})', twin_rate)
    line('whole IMU, every term of 3 sensors', imu_rate)
    line('whole IMU, one call per tact (live)', live_rate, 1e3, 'k tacts/s')
    for compiled, label in ((True, 'model in the compiled engine'),
                            (False, 'model sampled by numpy: the array path errors would use')):
        chain = chains[compiled]
        estimate = 1.0 / (1.0 / chain + 1.0 / gyro_rate[0])
        print(f'ideal offline chain (run_experiment, third_order, {label}): '
              f'{chain / 1e6:.2f} M steps/s; with every gyro term in series (estimate): '
              f'{estimate / 1e6:.2f} M steps/s ({estimate / chain:.0%})')


if __name__ == '__main__':
    main()

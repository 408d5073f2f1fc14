"""
Offline speed of the third-order chain: compiled engine against a per-step Python loop.

Both run the whole chain (model increments (8) → algorithm (9), (10) → error against Λ(t) (3)
→ LS drift) on the precession model of the paper's figure 7. The baseline is the plain-Python
third-order update (9), (10) in plain Python floats, once per increment; everything else in it
is vectorised numpy per chunk (model sampling, error vectors, LS sums), so the ratio measures
the per-step loop only. A second,
fully per-step baseline also samples the model and the error one step at a time. Prints the
median of several repeats and the ratio. Beside the ideal chain, in the same run and on the
same grid (Δt = ``--errors-dt``, 1 ms by default: over 4·10⁶ steps at Δt = 1 s any real gyro
bias wraps φ past π), the chain with every gyro error term on (benchmarks/imu_full.yaml's
gyroscope: the compiled sampler's increments corrupted chunk by chunk, then the compiled
recursion). Usage: ``python benchmarks/offline_speed.py [--steps N] [--baseline-steps N]
[--repeats N] [--errors-dt S]``.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import statistics
import time

import numpy as np
from qref_ros.core.drift import DriftAccumulator, error_vector
from qref_ros.core.experiment import run_experiment, STORED_UPDATES_LIMIT
from qref_ros.core.models import make_model
from qref_ros.imu.chain import GyroErrorChain
from qref_ros.imu.files import load_imu_errors
from qref_ros.imu.sensor_errors import ImuErrorConfig

PARAMS = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
DT = 1.0
CHUNK = 4096


class ThirdOrderStep:
    """Eqs. (9), (10) and Λ_n = Λ_{n−1} ∘ ΔΛ_n in plain Python floats: the baseline's loop."""

    def __init__(self, q0: np.ndarray) -> None:
        self.q = [float(v) for v in q0]
        self.prev = (0.0, 0.0, 0.0)

    def push(self, increment: np.ndarray) -> np.ndarray:
        """Take θ_n; return Λ_n."""
        x, y, z = (float(v) for v in increment)
        px, py, pz = self.prev
        self.prev = (x, y, z)
        s2 = x * x + y * y + z * z
        f = 1.0 - s2 / 24.0
        d0 = 1.0 - s2 / 8.0
        d1 = 0.5 * (x * f + (py * z - pz * y) / 12.0)
        d2 = 0.5 * (y * f + (pz * x - px * z) / 12.0)
        d3 = 0.5 * (z * f + (px * y - py * x) / 12.0)
        q0, q1, q2, q3 = self.q
        self.q = [q0 * d0 - q1 * d1 - q2 * d2 - q3 * d3, q0 * d1 + q1 * d0 + q2 * d3 - q3 * d2,
                  q0 * d2 - q1 * d3 + q2 * d0 + q3 * d1, q0 * d3 + q1 * d2 - q2 * d1 + q3 * d0]
        return np.array(self.q)


def python_chain(steps: int) -> float:
    """Run the chain with the per-step Python update; return elapsed seconds."""
    model = make_model('precession', **PARAMS)
    stepper = ThirdOrderStep(model.quaternion(0.0))
    acc = DriftAccumulator(0.5 * (steps + 1) * DT)
    begin = time.perf_counter()
    for start in range(0, steps, CHUNK):
        n = min(CHUNK, steps - start)
        increments = model.increments(DT, n, start=start)
        t = np.arange(start + 1, start + n + 1) * DT
        q_est = np.array([stepper.push(x) for x in increments])
        acc.add(t, error_vector(q_est, model.quaternion(t)))
    acc.fit()
    return time.perf_counter() - begin


def per_step_chain(steps: int) -> float:
    """Run the chain one step at a time (model, stepper, error, sums); return elapsed s."""
    model = make_model('precession', **PARAMS)
    stepper = ThirdOrderStep(model.quaternion(0.0))
    acc = DriftAccumulator(0.5 * (steps + 1) * DT)
    begin = time.perf_counter()
    for j in range(steps):
        q = stepper.push(model.increments(DT, 1, start=j)[0])
        t = (j + 1) * DT
        acc.add([t], error_vector(q, model.quaternion(t))[None, :])
    acc.fit()
    return time.perf_counter() - begin


GYRO_ERRORS = ImuErrorConfig(
    seed=1, gyroscope=load_imu_errors(Path(__file__).with_name('imu_full.yaml')).gyroscope)
"""Every gyro term on: turn-on bias, I + M, g-sensitivity, white noise, random walk,
Gauss–Markov, ramp, saturation, quantisation with carry."""


def compiled_chain(steps: int, errors: ImuErrorConfig | None = None, dt: float = DT) -> float:
    """Run the chain with run_experiment (with gyro ``errors``); return elapsed seconds."""
    model = make_model('precession', **PARAMS)
    chain = GyroErrorChain(errors) if errors is not None else None
    return run_experiment(model, 'third_order', dt, steps * dt, gyro_errors=chain).elapsed_s


def main() -> None:
    """Measure both paths and print medians and the ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--steps', type=int, default=4_000_000)
    parser.add_argument('--baseline-steps', type=int, default=100_000)
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--errors-dt', type=float, default=0.001)
    args = parser.parse_args()
    compiled_chain(10_000)  # load or compile the kernels outside the timing
    compiled_chain(10_000, GYRO_ERRORS, args.errors_dt)
    fast = statistics.median(args.steps / compiled_chain(args.steps)
                             for _ in range(args.repeats))
    ideal_runs, error_runs = [], []
    for _ in range(args.repeats):  # interleaved: both see the same machine load
        ideal_runs.append(args.steps / compiled_chain(args.steps, None, args.errors_dt))
        error_runs.append(args.steps / compiled_chain(args.steps, GYRO_ERRORS, args.errors_dt))
    ideal, noisy = statistics.median(ideal_runs), statistics.median(error_runs)
    cpu_rates = []
    for errors in (None, GYRO_ERRORS):  # CPU time: what a shared machine's load leaves alone
        used = time.process_time()
        compiled_chain(args.steps, errors, args.errors_dt)
        cpu_rates.append(args.steps / (time.process_time() - used))
    slow = statistics.median(args.baseline_steps / python_chain(args.baseline_steps)
                             for _ in range(args.repeats))
    cpu = time.process_time()
    compiled_chain(args.steps)
    cpu = args.steps / (time.process_time() - cpu)
    few = args.baseline_steps // 10
    per_step = statistics.median(few / per_step_chain(few) for _ in range(3))
    passes = 1 if args.steps <= STORED_UPDATES_LIMIT else 2
    print(f'machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}')
    print(f'compiled chain, third_order, {args.steps} steps ({passes} pass(es)): '
          f'median {fast / 1e6:.2f} M steps/s over {args.repeats} repeats '
          f'(one more run: {cpu / 1e6:.2f} M steps per CPU-second)')
    print(f'at dt = {args.errors_dt:g} s, {args.steps} steps: ideal chain median '
          f'{ideal / 1e6:.2f} M steps/s, every gyro error term on median {noisy / 1e6:.2f} '
          f'M steps/s ({100 * (noisy / ideal - 1):+.0f} %; runs with errors '
          + ', '.join(f'{x / 1e6:.2f}' for x in error_runs) + '; ideal '
          + ', '.join(f'{x / 1e6:.2f}' for x in ideal_runs) + f'); one more run each: '
          f'{cpu_rates[0] / 1e6:.2f} and {cpu_rates[1] / 1e6:.2f} M steps per CPU-second')
    print(f'per-step Python update chain, {args.baseline_steps} steps: '
          f'median {slow / 1e3:.1f} k steps/s')
    print(f'ratio: {fast / slow:.0f}x')
    print(f'fully per-step Python chain (numpy model, error, sums per step), '
          f'{few} steps: median {per_step / 1e3:.1f} k steps/s, '
          f'ratio {fast / per_step:.0f}x')


if __name__ == '__main__':
    main()

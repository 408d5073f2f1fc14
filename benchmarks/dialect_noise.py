"""
Check that each IMU description's stated noise is the emulator's: the Allan checks' figures.

The figures behind test/imu/test_dialect_noise.py:

1. The statistics of the checks: over ``--seeds`` seeds, the error model of each test file
   (test/imu/files/) at its test's Δt and duration, at rest; per sensor and axis the mean and
   standard deviation of fitted N / stated N and fitted K / stated K, and the margin
   |mean − 1| + 3·std the tolerances (5 %, 15 %) must cover.
2. Recorded bags: ``qref record --imu FILE`` of each file (and of its ``qref imu show --as
   kalibr`` file where that differs from the source), read back by ``qref allan BAG``; the
   fitted N and K over the stated ones, one seed. A bag is deleted once read.

The stated values, Δt and durations are the test's (imported from it). Usage:
``python benchmarks/dialect_noise.py [--seeds N] [--no-bags] [--bag-duration S] [--out DIR]``.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import json
import os
from pathlib import Path
import shutil
import tempfile
import time

import numpy as np
from qref_ros.cli.main import main
from qref_ros.imu.allan import allan_deviation, fit_noise_terms
from qref_ros.imu.files import load_imu_errors
from qref_ros.imu.sensor_errors import SensorErrorModel

ROOT = Path(__file__).resolve().parents[1]
KALIBR_OF = ('gazebo_imu.sdf', 'rotors_imu.sdf', 'rwth_imu_simulator.yaml',
             'gnss_ins_sim_imu_err.py')


def checks_module():
    """Return the test module of the checks (its STATED, RUNS, fitted): one source of them."""
    path = ROOT / 'test' / 'imu' / 'test_dialect_noise.py'
    spec = importlib.util.spec_from_file_location('dialect_noise_checks', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def qref(*argv: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    if code:
        raise SystemExit(f'qref {" ".join(argv)}: exit {code}')
    return out.getvalue()


def statistics(checks, seeds: int) -> None:
    """Part 1: the fit's ratios over seeds, per file, sensor and axis."""
    print(f"1. fitted / stated over {seeds} seeds (at rest, the tests' Δt and durations)")
    for name, stated in sorted(checks.STATED.items()):
        dt, duration = checks.RUNS.get(name, (0.1, 50000.0))
        n = int(round(duration / dt))
        config = load_imu_errors(str(checks.FILES / name))
        ratios = {s: ([], []) for s in stated}
        zeros, still = np.zeros((n, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        for seed in range(seeds):
            model = SensorErrorModel(config.with_seed(seed))
            out = model.apply(model.start(), 1, dt, zeros, zeros, still)
            for sensor, series, kind in (('gyroscope', out.increment, 'increment'),
                                         ('accelerometer', out.specific_force, 'rate')):
                n_stated, k_stated, correlation = stated[sensor]
                result = allan_deviation(series, dt, sensor=sensor, kind=kind)
                keep = result.tau <= (correlation / 10.0 if correlation else np.inf)
                fit = fit_noise_terms(result.tau[keep], result.adev[keep], result.clusters[keep])
                ratios[sensor][0].append(fit.noise_density / n_stated)
                if k_stated is not None:
                    ratios[sensor][1].append(fit.random_walk / k_stated)
        for sensor, (n_ratio, k_ratio) in ratios.items():
            line = f'  {name:31} {sensor:13} Δt {dt:g} s, {duration:g} s: ' + _summary(
                'N', n_ratio)
            if k_ratio:
                line += '; ' + _summary('K', k_ratio)
            print(line, flush=True)


def _summary(symbol: str, ratios) -> str:
    values = np.array(ratios)
    mean, std = values.mean(axis=0), values.std(axis=0)
    margin = float(np.max(np.abs(mean - 1.0) + 3.0 * std))
    return (f'{symbol} mean {np.round(mean, 3).tolist()} std {np.round(std, 3).tolist()} '
            f'margin {margin:.3f}')


def bags(checks, out: Path, duration_cap: float) -> None:
    """Part 2: record a bag of each file, read it back with qref allan."""
    print(f'2. recorded bags (qref record → qref allan BAG), seed 3, at most {duration_cap:g} s')
    sources = [(name, checks.FILES / name, checks.STATED[name]) for name in sorted(checks.STATED)]
    for name in KALIBR_OF:
        text = qref('imu', 'show', str(checks.FILES / name), '--as', 'kalibr', '--rate', '200')
        path = out / f'{Path(name).stem}.kalibr.yaml'
        path.write_text(text, encoding='utf-8')
        written = load_imu_errors(str(path))
        stated = {s: (getattr(written, s).axes('noise_density'),
                      getattr(written, s).axes('random_walk'), None) for s in checks.STATED[name]}
        sources.append((f'{name} as kalibr', path, stated))
    for label, path, stated in sources:
        key = label.split()[0]
        dt, duration = checks.RUNS.get(key, (0.1, 50000.0))
        duration = min(duration, duration_cap)
        bag = out / 'bag'
        start = time.perf_counter()
        qref('record', '--imu', str(path), *checks.STATIC, '--dt', repr(dt), '--duration',
             repr(duration), '--seed', '3', '--algorithm', 'four_sample', '--compression',
             'zstd', '--quiet', '--bag', str(bag))
        report = json.loads(qref('allan', str(bag), '--json', '--no-plot'))
        shutil.rmtree(bag)
        parts = []
        for sensor, (n_stated, k_stated, correlation) in stated.items():
            n_fit, k_fit = checks.fitted(report['sensors'][sensor],
                                         None if correlation is None else correlation / 10.0)
            part = f'{sensor} N/N {np.round(n_fit / n_stated, 3).tolist()}'
            if k_stated is not None:
                part += f' K/K {np.round(k_fit / k_stated, 3).tolist()}'
            parts.append(part)
        print(f'  {label:38} Δt {dt:g} s, {duration:g} s ({time.perf_counter() - start:.0f} s):'
              f' ' + '; '.join(parts), flush=True)


def main_() -> None:
    """Print both parts."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seeds', type=int, default=30)
    parser.add_argument('--no-bags', action='store_true')
    parser.add_argument('--bag-duration', type=float, default=20000.0,
                        help='longest bag, s of model time (default 20000)')
    parser.add_argument('--out', help='working directory (default: a temporary one)')
    args = parser.parse_args()
    checks = checks_module()
    print(f'machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}')
    statistics(checks, args.seeds)
    if not args.no_bags:
        with tempfile.TemporaryDirectory(dir=args.out) as work:
            bags(checks, Path(work), args.bag_duration)
    print(f'load average at the end {os.getloadavg()[0]:.2f}')


if __name__ == '__main__':
    main_()

"""
Real time: exact stamps and counts at 1 kHz, no cumulative lag, and a short soak with no loss.

The pipeline runs as ``qref run --clock realtime`` does (benchmarks/realtime_accuracy.py and
benchmarks/soak.py, short). Assertions are on stamps and counts; timing only relative to the
run itself (the last tacts against the first) and with loose bounds for a shared machine;
the tight figures come from the benchmarks.
"""
from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from qref_ros.stream.lateness import LatenessStats
from support import ROOT

pytestmark = pytest.mark.ros

BENCHMARKS = ROOT / 'benchmarks'


def _benchmark(name: str):
    spec = importlib.util.spec_from_file_location(f'qref_bench_{name}', BENCHMARKS / f'{name}.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_lateness_statistics_in_constant_memory_match_numpy(tmp_path):
    rng = np.random.default_rng(5)
    values = np.concatenate([rng.exponential(30_000, 20_000), rng.uniform(1e6, 5e7, 50),
                             [3e9]]).astype(np.int64)
    stats = LatenessStats(str(tmp_path / 'late.bin'))
    for value in values:
        stats.add(int(value))
    stats.close()
    np.testing.assert_array_equal(np.fromfile(tmp_path / 'late.bin', dtype=np.int64), values)
    for q in (50, 99, 99.9):
        exact = np.percentile(values, q, method='inverted_cdf')
        bin_ns = 1000 if exact < 20e6 else 100_000
        assert exact <= stats.percentile_ns(q) <= exact + bin_ns, q
    assert stats.max_ns == values.max() and stats.count == values.size
    first, last = stats.windows_ns()
    assert first == pytest.approx(values[:1000].mean())
    assert last == pytest.approx(values[-1000:].mean())
    assert stats.over_1ms == np.count_nonzero(values >= 1_000_000)
    assert stats.bins.nbytes < 400_000  # a day at 1 kHz costs no more than a second


def test_1khz_realtime_exact_stamps_counts_and_no_cumulative_lag(tmp_path, monkeypatch, domain):
    bench = _benchmark('realtime_accuracy')
    monkeypatch.setenv('ROS_DOMAIN_ID', '0')  # restored after the test; run_rate sets its own
    seconds = 4.0
    r = bench.run_rate(1000.0, seconds, tmp_path, priority=20, spin_before=bench.SPIN_BEFORE_S,
                       domain=domain)
    bench.print_result(r)
    steps = 4000
    assert r['exit_code'] == 0, r['output']
    assert r['steps'] == steps
    assert r['counts'] == {'/truth/orientation': steps + 1, '/imu/data_raw': steps,
                           '/imu/delta_angle': steps, '/attitude/orientation': steps,
                           '/imu/data': steps, '/drift/error': steps,
                           '/drift/status': r['counts']['/drift/status']}
    assert r['gaps'] == 0 and r['stamps_exact']
    assert r['lateness_count'] == steps  # every tact was timed
    # No cumulative lag: the last second's tacts leave about as late as the first second's.
    first, last = r['lateness_first_last_us']
    assert last < first + 1000.0
    assert r['lateness_trend_us_s'] < 500.0  # growing by 0.5 ms per second would be lag
    # The recorder keeps up too: its backlog at the end is not larger than at the start.
    first, last = r['recorder_lag_first_last_us']
    assert last < first + 50_000.0
    assert abs(r['rate_error_pct']) < 1.0
    assert r['lateness']['p50'] < 1000.0
    # An outside best-effort subscriber got the stream, each message after its stamp.
    assert r['outside']['count'] > steps // 2 and 0.0 < r['outside']['p50'] < 1000.0


def test_short_soak_loses_nothing(tmp_path, monkeypatch, domain):
    soak = _benchmark('soak')
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    r = soak.soak(0.1, 0.001, tmp_path / 'soak', warmup_s=1.0, quiet=True)
    soak.print_report(r, 0.1, 0.001)
    assert r['exit_code'] == 0
    assert r['loss'] == 0
    assert all(n == 0 for n in r['missing'].values())
    assert r['counts']['/drift/error'] == 6000
    # qref run composes the integrator and the evaluator: two node processes were sampled.
    assert set(r['start_rss']) == {'gyro_emulator', 'consumers'}
    assert all(v > 0 for v in r['end_rss'].values())

"""
Allan deviation and noise-term fit on synthetic series built here with numpy (not the model).

Each series is one term with a known coefficient: white rate noise N/√Δt·w (N), a rate random
walk of steps K√Δt·w (K, with the small within-tact part ignored: at τ ≥ 10Δt it changes
σ by under 1 %), white phase noise of variance Q² (quantisation-like), a ramp R·t (R). Seeds
are fixed; tolerances come from the cluster counts, stated per test.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from qref_ros.imu.allan import (allan_deviation, ConfiguredNoise, default_taus, FLAT_FACTOR,
                                gauss_markov_adev, NoiseTerms, plot_allan, table_rows)
from qref_ros.imu.sensor_errors import SensorTermConfig

DT = 0.01


def rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_white_rate_noise_reads_n_at_one_second_and_fits_n():
    n, density = 300_000, 2.9e-4
    rates = density / math.sqrt(DT) * rng(1).standard_normal((n, 3))
    result = allan_deviation(rates, DT)
    one = result.adev[int(np.argmin(np.abs(result.tau - 1.0)))]
    # 3000 clusters at τ = 1 s: relative standard error about 1/√(2·3000·0.75) ≈ 1.5 %.
    assert np.all(np.abs(one / density - 1.0) < 0.05)
    assert np.all(np.abs(result.fit.noise_density / density - 1.0) < 0.05)
    # The other terms stay near zero: each would show as its own slope.
    assert np.all(result.fit.random_walk * math.sqrt(result.tau[-1] / 3)
                  < 0.2 * density / math.sqrt(result.tau[-1]))


def test_increments_and_rates_give_the_same_curve():
    n = 50_000
    rates = 1e-3 * rng(2).standard_normal((n, 2))
    a = allan_deviation(rates, DT, kind='rate')
    b = allan_deviation(rates * DT, DT, kind='increment')
    assert np.array_equal(a.tau, b.tau)
    assert np.allclose(a.adev, b.adev, rtol=1e-9)


def test_fit_separates_quantisation_from_white_noise():
    n = 300_000
    noise = rng(3)
    density, quantization = 1e-3, 3e-4  # σ curves cross at τ = 3Q²/N² = 0.27 s
    phase = quantization * noise.standard_normal(n + 1)  # white phase noise: σ = √3·Q/τ
    rates = density / math.sqrt(DT) * noise.standard_normal(n) + np.diff(phase) / DT
    result = allan_deviation(rates, DT)
    # Q dominates τ < 0.27 s with ≥ 10⁵ clusters, N the decades above with ≥ 300.
    assert abs(result.fit.quantization[0] / quantization - 1.0) < 0.05
    assert abs(result.fit.noise_density[0] / density - 1.0) < 0.05
    curve = result.fit.adev(result.tau)[:, 0]
    well_sampled = result.clusters > 100
    assert np.all(np.abs(result.adev[well_sampled, 0] / curve[well_sampled] - 1.0) < 0.10)


def test_fit_separates_random_walk_from_rate_ramp():
    n, dt = 200_000, 0.1
    walk, ramp = 2e-5, 3e-6  # σ curves cross at τ = 2K²/3R² = 30 s
    t = np.arange(1, n + 1) * dt
    rates = np.cumsum(walk * math.sqrt(dt) * rng(5).standard_normal(n)) + ramp * t
    result = allan_deviation(rates, dt)
    # K dominates 0.1–30 s (≥ 670 clusters), R 30–2000 s, where the walk still scatters the
    # curve: over 12 other seeds the fit scattered by 0.8 % (K) and 5.4 % (R), 1 σ.
    assert abs(result.fit.random_walk[0] / walk - 1.0) < 0.05
    assert abs(result.fit.rate_ramp[0] / ramp - 1.0) < 0.20


def test_flat_bias_instability_floor():
    terms = NoiseTerms(quantization=np.zeros(1), noise_density=np.zeros(1),
                       bias_instability=np.array([1e-5]), random_walk=np.zeros(1),
                       rate_ramp=np.zeros(1))
    assert np.allclose(terms.adev([0.1, 10.0, 1e3])[:, 0], FLAT_FACTOR * 1e-5, rtol=1e-15)
    assert abs(FLAT_FACTOR - 0.664) < 5e-4


def test_gauss_markov_curve_limits_and_hump():
    sigma, correlation_time = 1.0, 10.0
    small = np.array([1e-4, 1e-3]) * correlation_time
    large = np.array([1e4, 1e5]) * correlation_time
    walk = sigma * math.sqrt(2.0 / correlation_time)
    white = sigma * math.sqrt(2.0 * correlation_time)
    assert np.allclose(gauss_markov_adev(small, sigma, correlation_time),
                       walk * np.sqrt(small / 3.0), rtol=1e-3)
    assert np.allclose(gauss_markov_adev(large, sigma, correlation_time),
                       white / np.sqrt(large), rtol=1e-3)
    tau = np.logspace(-2, 2, 40001) * correlation_time
    curve = gauss_markov_adev(tau, sigma, correlation_time)
    peak = int(np.argmax(curve))
    # The reference sheet's reading: a hump of about 0.62 σ near τ = 1.9 T_c.
    assert abs(curve[peak] - 0.62) < 0.005
    assert abs(tau[peak] / correlation_time - 1.9) < 0.05
    # Continuous across the series switch at x = 1e-3.
    edge = np.array([0.999e-3, 1.001e-3]) * correlation_time
    values = gauss_markov_adev(edge, sigma, correlation_time) / np.sqrt(edge)
    assert abs(values[1] / values[0] - 1.0) < 1e-6


def test_configured_curve_of_a_sensor():
    term = SensorTermConfig(noise_density=3e-4, random_walk=4e-5, resolution=1e-3,
                            rate_ramp=-1e-6, bias_stability=1e-4, bias_correlation_time=100.0)
    configured = ConfiguredNoise.of(term, DT)
    assert configured.quantization == 1e-3 * DT / math.sqrt(12.0)
    assert configured.rate_ramp == 1e-6
    tau = np.array([1.0])
    expected = math.sqrt(3 * configured.quantization ** 2 + 9e-8 + (4e-5) ** 2 / 3 + 1e-12 / 2
                         + gauss_markov_adev(tau, 1e-4, 100.0)[0] ** 2)
    assert math.isclose(configured.adev(tau)[0], expected, rel_tol=1e-12)


def test_table_json_and_plot(tmp_path):
    n = 100_000
    rates = 3e-4 / math.sqrt(DT) * rng(4).standard_normal((n, 3))
    result = allan_deviation(rates, DT, sensor='gyroscope')
    configured = ConfiguredNoise.of(SensorTermConfig(noise_density=3e-4), DT)
    rows = table_rows(result, configured)
    assert [row['symbol'] for row in rows] == ['Q', 'N', 'B', 'K', 'R']
    assert rows[1]['unit'] == 'rad/s/√Hz' and rows[1]['configured'] == 3e-4
    assert rows[2]['configured'] is None  # a Gauss–Markov σ is not a flicker B
    text = json.dumps({'rows': rows, 'result': result.to_dict()})
    assert json.loads(text)['result']['fit']['noise_density']['slope'] == -0.5
    path = plot_allan(result, tmp_path / 'allan' / 'gyro.png', configured=configured)
    data = path.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 20_000


def test_default_taus_are_log_spaced_multiples_of_dt():
    tau = default_taus(100_000, DT)
    m = tau / DT
    assert np.allclose(m, np.round(m)) and m[0] == 1 and m[-1] == 10_000
    assert np.all(np.diff(m) > 0) and len(m) >= 30


@pytest.mark.parametrize('kwargs, message', [
    ({'errors': np.zeros(4), 'dt': DT}, 'must be .* with n >= 8'),
    ({'errors': np.zeros(100), 'dt': 0.0}, 'dt = 0.0 is not allowed'),
    ({'errors': np.zeros(100), 'dt': DT, 'kind': 'phase'}, "kind = 'phase' is not allowed"),
])
def test_bad_input_is_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        allan_deviation(**kwargs)

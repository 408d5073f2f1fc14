"""
IMU error model: one term at a time against its Allan reading or exact formula; streaming.

Statistical tolerances come from the estimator's confidence at the τ and sample count used
(allantools.edf_greenhall gives the equivalent degrees of freedom of an overlapping Allan
deviation; a σ estimate with edf ν has a relative standard error of about 1/√(2ν)); each test
states it and asserts the tolerance is at least three of those standard errors. Seeds are
fixed, so every test is deterministic.
"""
from __future__ import annotations

import math

import allantools
import numpy as np
import pytest
from qref_ros.core import quaternion as quat
from qref_ros.core.ideal_imu import specific_force
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream
from qref_ros.imu import _kernels as kernels
from qref_ros.imu.allan import allan_deviation, gauss_markov_adev
from qref_ros.imu.sensor_errors import (body_magnetic_field, gauss_markov_integral_coefficients,
                                        ImuErrorConfig, SensorErrorModel, SensorTermConfig)
from scipy.linalg import expm
from support.rotations import rotation_matrix

EPS = np.finfo(float).eps
DT = 0.01
FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
FAST = {'k1': 0.7, 'k2': -1.3, 'k3': 0.4, 'xi': -0.28, 'eta': 0.96}
"""A fast precession, so the truth sweeps every attitude within a short run."""

EVERY_TERM = {
    'gyroscope': SensorTermConfig(
        noise_density=3.4e-4, random_walk=3.9e-5, bias_stability=2e-4, bias_correlation_time=50.0,
        turn_on_bias_sigma=8.7e-3, bias=(1e-3, -2e-3, 3e-3), rate_ramp=1e-6,
        scale_misalignment=(4e-4, -3e-4, 2.5e-4, 0.0, -3e-4, -1.5e-4, 1e-5, 0.0, -3.5e-4),
        g_sensitivity=(4e-7, -5e-7, -3e-7, -2e-7, 9e-7, -8e-7, 1e-7, 5e-7, -6e-7),
        measurement_range=5.0, resolution=1e-4),
    'accelerometer': SensorTermConfig(
        noise_density=4e-3, random_walk=6e-3, bias_stability=1e-3, bias_correlation_time=30.0,
        turn_on_bias_sigma=0.196, bias=(0.01, 0.0, -0.01), rate_ramp=-1e-5,
        scale_misalignment=(5e-4, -3e-4, 2e-4, -1.5e-4, -6e-4, 2.5e-4, -2.5e-4, 1e-4, 4.5e-4),
        measurement_range=160.0, resolution=1e-3),
    'magnetometer': SensorTermConfig(
        noise_density=2e-8, random_walk=1e-10, bias_stability=1e-8, bias_correlation_time=10.0,
        turn_on_bias_sigma=5e-7, bias=(1e-6, 2e-6, -1e-6), rate_ramp=1e-11,
        scale_misalignment=(0.02, 0.001, 0.0, 0.001, -0.01, 0.002, 0.0, 0.002, 0.015),
        measurement_range=1e-3, resolution=1e-8),
}


def stream_batch(n: int, params=FIG3, dt: float = DT, first: int = 1):
    """Exact increments, specific force and truth of tacts first … first + n − 1."""
    return GyroStream(make_model('precession', **params), dt, 0).batch(first, n)


def run(config: ImuErrorConfig, batch, cuts=None, compiled: bool = True, dt: float = DT):
    """Apply ``config`` over ``batch`` in pieces ending at ``cuts``; concatenate outputs."""
    model = SensorErrorModel(config, compiled=compiled)
    state = model.start()
    bounds = [0, *(cuts or []), len(batch.index)]
    parts = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        parts.append(model.apply(state, int(batch.index[lo]), dt, batch.increment[lo:hi],
                                 batch.specific_force[lo:hi], batch.truth[lo:hi]))
    return {name: np.concatenate([getattr(p, name) for p in parts])
            for name in ('increment', 'rate', 'specific_force', 'magnetic_field')}, state


def zeros_batch(n: int):
    """Return a body at rest in zero field and gravity: published values are pure errors."""
    class Batch:
        index = np.arange(1, n + 1)
        increment = np.zeros((n, 3))
        specific_force = np.zeros((n, 3))
        truth = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return Batch()


def only(sensor: str, **terms) -> ImuErrorConfig:
    """Return a model with one sensor's terms set, field zero (magnetometer: pure error)."""
    return ImuErrorConfig(seed=11, magnetic_field=(0.0, 0.0, 0.0),
                          **{sensor: SensorTermConfig(**terms)})


def pure_errors(sensor: str, n: int, dt: float = DT, seed: int = 11, **terms) -> np.ndarray:
    """Return published minus exact of one sensor at rest: rates (gyro) or samples."""
    config = ImuErrorConfig(seed=seed, magnetic_field=(0.0, 0.0, 0.0),
                            **{sensor: SensorTermConfig(**terms)})
    out, _ = run(config, zeros_batch(n), dt=dt)
    key = {'gyroscope': 'rate', 'accelerometer': 'specific_force',
           'magnetometer': 'magnetic_field'}[sensor]
    return out[key]


def relative_sigma(alpha: int, tau: float, dt: float, n: int) -> float:
    """Relative standard error of an overlapping ADEV point (noise type α: 0 white FM)."""
    edf = allantools.edf_greenhall(alpha=alpha, d=2, m=int(round(tau / dt)), N=n,
                                   overlapping=True)
    return 1.0 / math.sqrt(2.0 * edf)


def at_tau(result, tau: float) -> np.ndarray:
    """ADEV per axis at the computed τ nearest ``tau``."""
    return result.adev[int(np.argmin(np.abs(result.tau - tau)))]


# --- ideal, exact terms ----------------------------------------------------------------------

def test_ideal_model_returns_the_exact_inputs_bit_for_bit():
    batch = stream_batch(2000, FAST)
    model = SensorErrorModel(ImuErrorConfig())
    assert model.is_ideal
    out = model.apply(model.start(), 1, DT, batch.increment, batch.specific_force, batch.truth)
    assert out.increment.tobytes() == batch.increment.tobytes()
    assert out.rate.tobytes() == batch.rate.tobytes()
    assert out.specific_force.tobytes() == batch.specific_force.tobytes()
    assert np.count_nonzero(model.rate_covariance(DT)) == 0
    assert np.count_nonzero(model.force_covariance(DT)) == 0
    assert np.count_nonzero(model.magnetic_covariance(DT)) == 0


def test_magnetometer_reads_the_reference_field_rotated_into_the_body():
    batch = stream_batch(3000, FAST)
    config = ImuErrorConfig()
    out, _ = run(config, batch)
    field = np.array(config.magnetic_field)
    expected = np.einsum('nji,j->ni', rotation_matrix(batch.truth), field)  # Cᵀ B
    assert np.max(np.abs(out['magnetic_field'] - expected)) <= 8 * EPS * np.linalg.norm(field)
    assert np.allclose(np.linalg.norm(out['magnetic_field'], axis=1), np.linalg.norm(field),
                       rtol=8 * EPS, atol=0)
    # Same rule as the accelerometer's gravity: at rest the body reads the reference vector.
    assert np.array_equal(body_magnetic_field(np.array([[1.0, 0, 0, 0]]), field)[0], field)
    assert np.array_equal(out['magnetic_field'], body_magnetic_field(batch.truth, field))


@pytest.mark.parametrize('sensor, key', [('gyroscope', 'increment'),
                                         ('accelerometer', 'specific_force'),
                                         ('magnetometer', 'magnetic_field')])
def test_scale_factor_and_misalignment_are_exact_to_rounding(sensor, key):
    batch = stream_batch(2000, FAST)
    m = np.array([[0.02, -0.003, 0.001], [0.004, -0.01, 0.002], [-0.001, 0.005, 0.015]])
    exact, _ = run(ImuErrorConfig(), batch)
    out, _ = run(ImuErrorConfig(**{sensor: SensorTermConfig(
        scale_misalignment=tuple(m.ravel()))}), batch)
    expected = exact[key] @ (np.eye(3) + m).T
    scale = np.max(np.abs(exact[key]))
    assert np.max(np.abs(out[key] - expected)) <= 4 * EPS * scale


def test_g_sensitivity_adds_g_times_specific_force_exactly():
    batch = stream_batch(2000, FAST)
    g = np.arange(1, 10, dtype=float).reshape(3, 3) * 1e-5
    out, _ = run(ImuErrorConfig(gyroscope=SensorTermConfig(g_sensitivity=tuple(g.ravel()))),
                 batch)
    expected = batch.increment + (batch.specific_force @ g.T) * DT
    assert np.max(np.abs(out['increment'] - expected)) <= 4 * EPS * np.max(np.abs(expected))


def test_set_bias_and_rate_ramp_add_their_exact_integrals():
    batch = stream_batch(5000)
    bias = (1e-3, -2e-3, 5e-4)
    ramp = 2e-6
    out, _ = run(ImuErrorConfig(gyroscope=SensorTermConfig(bias=bias, rate_ramp=ramp),
                                accelerometer=SensorTermConfig(bias=bias)), batch)
    t_end = batch.index * DT
    expected = batch.increment + np.array(bias) * DT + (ramp * (t_end - DT / 2) * DT)[:, None]
    assert np.max(np.abs(out['increment'] - expected)) <= 8 * EPS * np.max(np.abs(expected))
    assert np.max(np.abs(out['specific_force'] - batch.specific_force - bias)) <= 32 * EPS


def test_rate_ramp_has_allan_slope_plus_one():
    ramp = 3e-6
    errors = pure_errors('gyroscope', 20_000, rate_ramp=ramp)
    result = allan_deviation(errors, DT)
    # A pure ramp is deterministic: σ(τ) = Rτ/√2 exactly, up to rounding of the phase sums.
    assert np.allclose(result.adev, (ramp * result.tau / math.sqrt(2.0))[:, None], rtol=1e-6)
    assert np.allclose(result.fit.rate_ramp, ramp, rtol=1e-3)


def test_saturation_clips_the_rate_to_the_range():
    batch = stream_batch(2000, FAST)
    limit = 0.5
    out, _ = run(ImuErrorConfig(gyroscope=SensorTermConfig(measurement_range=limit),
                                accelerometer=SensorTermConfig(measurement_range=5.0)), batch)
    assert np.max(np.abs(batch.rate)) > limit
    assert np.array_equal(out['increment'], np.clip(batch.increment, -limit * DT, limit * DT))
    assert np.array_equal(out['specific_force'], np.clip(batch.specific_force, -5.0, 5.0))


# --- turn-on bias ----------------------------------------------------------------------------

def test_turn_on_bias_is_constant_in_a_run_and_distributed_with_its_sigma():
    sigma = 8.7e-3
    errors = pure_errors('gyroscope', 1000, turn_on_bias_sigma=sigma)
    assert np.all(errors == errors[0])  # drawn once: the same every tact
    assert np.all(errors[0] != 0.0)
    seeds = 300
    draws = np.array([SensorErrorModel(ImuErrorConfig(
        seed=seed, gyroscope=SensorTermConfig(turn_on_bias_sigma=sigma))).start()
        .gyroscope.turn_on_bias for seed in range(seeds)]).ravel()
    # 900 draws: the sample σ has a relative standard error 1/√(2·900) = 2.4 %, the mean a
    # standard error σ/30; tolerances are about four of those.
    assert abs(draws.std() / sigma - 1.0) < 0.10
    assert abs(draws.mean()) < 4 * sigma / math.sqrt(draws.size)


def test_gauss_markov_start_is_stationary():
    sigma = 2e-4
    draws = np.array([SensorErrorModel(ImuErrorConfig(seed=seed, gyroscope=SensorTermConfig(
        bias_stability=sigma, bias_correlation_time=10.0))).start().gyroscope.markov_bias
        for seed in range(300)]).ravel()
    assert abs(draws.std() / sigma - 1.0) < 0.10  # as above: 2.4 % standard error


# --- stochastic terms by Allan deviation ----------------------------------------------------

@pytest.mark.parametrize('sensor, density', [('gyroscope', 3.39e-4),
                                             ('accelerometer', 4e-3),
                                             ('magnetometer', 2e-8)])
def test_white_noise_density_is_sigma_at_one_second(sensor, density):
    n = 200_000
    errors = pure_errors(sensor, n, noise_density=density)
    result = allan_deviation(errors, DT)
    tolerance = 0.05
    assert tolerance >= 3 * relative_sigma(0, 1.0, DT, n)  # 1.0 % at τ = 1 s, 2000 s of data
    assert np.all(np.abs(at_tau(result, 1.0) / density - 1.0) < tolerance)
    assert np.all(np.abs(result.fit.noise_density / density - 1.0) < tolerance)


@pytest.mark.parametrize('sensor, walk', [('gyroscope', 3.88e-5), ('accelerometer', 6e-3)])
def test_random_walk_density_from_the_plus_half_slope(sensor, walk):
    n, dt = 200_000, 0.1
    errors = pure_errors(sensor, n, dt=dt, random_walk=walk)
    result = allan_deviation(errors, dt)
    top = n * dt / 400  # 400 clusters
    region = (result.tau >= 1.0) & (result.tau <= top)
    # Line of slope +½ through the region: log K = mean(log σ − ½ log(τ/3)).
    offsets = np.log(result.adev[region]) - 0.5 * np.log(result.tau[region] / 3)[:, None]
    k = np.exp(np.mean(offsets, axis=0))
    tolerance = 0.15
    # Every point of the region is at least as good as its top one (3.7 % at 400 clusters).
    assert tolerance >= 3 * relative_sigma(-2, top, dt, n)
    assert np.all(np.abs(k / walk - 1.0) < tolerance)
    assert np.all(np.abs(result.fit.random_walk / walk - 1.0) < tolerance)
    # The within-tact integral is exact: σ(Δt) = K√(Δt/3) already at τ = Δt (dropping its
    # z₂ term would read 13 % low); 0.2 % standard error there.
    assert 0.03 >= 3 * relative_sigma(-2, dt, dt, n)
    assert np.all(np.abs(at_tau(result, dt) / (walk * math.sqrt(dt / 3)) - 1.0) < 0.03)


def test_gauss_markov_steady_state_sigma():
    sigma, correlation_time, n = 1e-4, 0.5, 200_000
    errors = pure_errors('gyroscope', n, bias_stability=sigma,
                         bias_correlation_time=correlation_time)
    # Sample σ over L = 2000 s = 4000 T_c: relative standard error √(T_c/2L) = 1.1 % (the tact
    # average lowers the variance by Δt/3T_c = 0.7 %); tolerance 10 %.
    assert np.all(np.abs(errors.std(axis=0) / sigma - 1.0) < 0.10)
    result = allan_deviation(errors, DT)
    # Allan hump: its peak is max σ_GM(τ)/σ (0.6174 near τ = 1.9 T_c), read at 1000 clusters.
    tau = np.logspace(-2, 2, 20001) * correlation_time
    peak = np.max(gauss_markov_adev(tau, 1.0, correlation_time))
    assert abs(peak - 0.62) < 0.005
    assert np.all(np.abs(result.adev.max(axis=0) / (peak * sigma) - 1.0) < 0.10)
    theory = gauss_markov_adev(result.tau, sigma, correlation_time)
    well_sampled = result.clusters > 100
    assert np.all(np.abs(result.adev[well_sampled] / theory[well_sampled, None] - 1.0) < 0.15)


def test_gauss_markov_discretisation_matches_van_loan():
    sigma = 2.0
    for dt, correlation_time in ((1e-3, 1.0), (0.02, 1.0), (0.7, 1.0), (5.0, 1.0),
                                 (0.01, 300.0)):
        phi, mean, a, b, c = gauss_markov_integral_coefficients(dt, correlation_time, sigma)
        drift = np.array([[-1.0 / correlation_time, 0.0], [1.0, 0.0]])  # state (β, ∫β)
        noise = np.array([[sigma ** 2 * 2.0 / correlation_time, 0.0], [0.0, 0.0]])
        block = np.zeros((4, 4))
        block[:2, :2] = -drift
        block[:2, 2:] = noise
        block[2:, 2:] = drift.T
        e = expm(block * dt)
        transition = e[2:, 2:].T
        covariance = transition @ e[:2, 2:]
        assert np.allclose([phi, mean], transition[:, 0], rtol=1e-12)
        assert np.allclose([a * a, a * b, b * b + c * c],
                           [covariance[0, 0], covariance[0, 1], covariance[1, 1]], rtol=1e-7)


def test_gauss_markov_tends_to_the_random_walk_for_long_correlation_times():
    walk, dt, correlation_time = 3.9e-5, 0.01, 1e9
    sigma = walk * math.sqrt(correlation_time / 2.0)
    phi, mean, a, b, c = gauss_markov_integral_coefficients(dt, correlation_time, sigma)
    assert np.allclose([mean, a, b, c], [dt, walk * math.sqrt(dt), walk * dt ** 1.5 / 2,
                                         walk * dt ** 1.5 / math.sqrt(12.0)], rtol=1e-6)


# --- quantisation ----------------------------------------------------------------------------

@pytest.fixture(scope='module')
def million_tacts():
    """10⁶ tacts of the figure-3 precession at Δt = 0.01 s."""
    return stream_batch(1_000_000)


def test_quantisation_carry_keeps_the_summed_angle_within_half_a_quantum(million_tacts):
    batch = million_tacts
    resolution = 1e-3
    q = resolution * DT
    out, state = run(ImuErrorConfig(gyroscope=SensorTermConfig(resolution=resolution)), batch,
                     cuts=[1, 123_457, 500_000])
    published = out['increment']
    assert np.array_equal(np.floor(published / q + 0.5) * q, published)  # whole quanta
    # Prefix sums in 80-bit long double: rounding n·ε·max|Θ| ≈ 1e-12 rad, far below q/2.
    total = (np.cumsum(published.astype(np.longdouble), axis=0)
             - np.cumsum(batch.increment.astype(np.longdouble), axis=0))
    angle = np.max(np.abs(np.cumsum(batch.increment, axis=0)))
    rounding = len(published) * (np.finfo(np.longdouble).eps * angle + 4 * EPS * q)
    assert np.max(np.abs(total)) <= q / 2 + rounding
    assert np.max(np.abs(total)) > 0.49 * q  # the bound is reached, not vacuous
    assert np.allclose(state.gyroscope.remainder, -total[-1].astype(float), rtol=0, atol=1e-12)
    # Rounding each tact instead, the summed error grows far beyond q/2.
    plain = np.floor(batch.increment / q + 0.5) * q
    drift = np.cumsum(plain.astype(np.longdouble), axis=0) - np.cumsum(
        batch.increment.astype(np.longdouble), axis=0)
    assert np.max(np.abs(drift)) > 100 * q


def test_quantisation_has_allan_slope_minus_one(million_tacts):
    batch = million_tacts
    resolution = 1e-3
    out, _ = run(ImuErrorConfig(gyroscope=SensorTermConfig(resolution=resolution)), batch)
    result = allan_deviation(out['increment'] - batch.increment, DT, kind='increment')
    quantization = resolution * DT / math.sqrt(12.0)
    expected = math.sqrt(3.0) * quantization / result.tau
    # White phase noise: σ(τ) = √3·Q/τ; 1e6 samples put each point within a few percent
    # (relative standard error ≤ 1.1 % for τ ≤ 100 s by the cluster count).
    ratio = result.adev / expected[:, None]
    assert np.all(np.abs(ratio - 1.0) < 0.05)
    slope = np.polyfit(np.log(result.tau), np.log(result.adev), 1)[0]
    assert np.all(np.abs(slope + 1.0) < 0.02)
    assert np.all(np.abs(result.fit.quantization / quantization - 1.0) < 0.05)


def test_accelerometer_quantisation_carries_its_remainder(million_tacts):
    batch = million_tacts
    resolution = 1e-2
    out, _ = run(ImuErrorConfig(accelerometer=SensorTermConfig(resolution=resolution)), batch,
                 cuts=[77, 600_001])
    published = out['specific_force']
    assert np.array_equal(np.floor(published / resolution + 0.5) * resolution, published)
    total = (np.cumsum(published.astype(np.longdouble), axis=0)
             - np.cumsum(batch.specific_force.astype(np.longdouble), axis=0))
    rounding = len(published) * 16 * EPS * 10.0
    assert np.max(np.abs(total)) <= resolution / 2 + rounding  # ≤ q/2 in velocity·Δt
    assert np.max(np.abs(total)) > 0.49 * resolution


def test_magnetometer_quantisation_rounds_each_sample():
    batch = stream_batch(100_000, FAST)
    resolution = 1e-7
    exact, _ = run(ImuErrorConfig(), batch)
    out, _ = run(ImuErrorConfig(magnetometer=SensorTermConfig(resolution=resolution)), batch)
    error = out['magnetic_field'] - exact['magnetic_field']
    assert np.max(np.abs(error)) <= resolution / 2 * (1 + 1e-9)
    # Uniform rounding error: variance q²/12, sample σ within 3·1/√(2n) = 0.7 %.
    assert np.all(np.abs(error.std(axis=0) / (resolution / math.sqrt(12.0)) - 1.0) < 0.02)


# --- covariance -----------------------------------------------------------------------------

@pytest.mark.parametrize('sensor, method, density', [
    ('gyroscope', 'rate_covariance', 3.39e-4), ('accelerometer', 'force_covariance', 4e-3),
    ('magnetometer', 'magnetic_covariance', 2e-8)])
def test_covariance_is_the_per_sample_variance(sensor, method, density):
    n = 100_000
    model = SensorErrorModel(only(sensor, noise_density=density))
    covariance = getattr(model, method)(DT)
    assert covariance.shape == (9,)
    assert np.all(covariance[[0, 4, 8]] == density ** 2 / DT)
    assert np.count_nonzero(covariance[[1, 2, 3, 5, 6, 7]]) == 0
    errors = pure_errors(sensor, n, noise_density=density)
    # Sample variance of 1e5 normals: relative standard error √(2/n) = 0.45 %; tolerance 2 %.
    assert np.all(np.abs(errors.var(axis=0) / covariance[0] - 1.0) < 0.02)


def test_covariance_includes_quantisation():
    batch = stream_batch(200_000)
    resolution = 1e-3
    config = ImuErrorConfig(gyroscope=SensorTermConfig(resolution=resolution))
    covariance = SensorErrorModel(config).rate_covariance(DT)
    assert covariance[0] == resolution ** 2 / 6.0  # a difference of two remainders
    out, _ = run(config, batch)
    errors = out['rate'] - batch.rate
    assert np.all(np.abs(errors.var(axis=0) / covariance[0] - 1.0) < 0.03)


# --- seeding, streams, batches, state --------------------------------------------------------

def every_term(seed: int = 5) -> ImuErrorConfig:
    return ImuErrorConfig(seed=seed, **EVERY_TERM)


def test_same_seed_same_bytes_and_another_seed_differs():
    batch = stream_batch(3000, FAST)
    first, _ = run(every_term(5), batch)
    again, _ = run(every_term(5), batch)
    other, _ = run(every_term(6), batch)
    for key in first:
        assert first[key].tobytes() == again[key].tobytes(), key
        assert np.all(np.any(first[key] != other[key], axis=0)), key


def test_one_term_turned_on_leaves_the_other_draws_unchanged():
    batch = stream_batch(5000)
    white = {'noise_density': 3.4e-4}
    walk = {'random_walk': 3.9e-5}
    markov = {'bias_stability': 2e-4, 'bias_correlation_time': 5.0}
    exact, _ = run(ImuErrorConfig(), batch)

    def error(**terms):
        out, _ = run(ImuErrorConfig(seed=3, gyroscope=SensorTermConfig(**terms)), batch)
        return out['increment'] - exact['increment']

    together = error(**white, **walk, **markov)
    apart = error(**white) + error(**walk) + error(**markov)
    assert np.max(np.abs(together - apart)) <= 16 * EPS * np.max(np.abs(exact['increment']))
    # Other sensors' terms never touch the gyroscope's streams: the same bytes.
    alone, _ = run(ImuErrorConfig(seed=3, gyroscope=SensorTermConfig(**white)), batch)
    mixed, _ = run(ImuErrorConfig(seed=3, gyroscope=SensorTermConfig(**white),
                                  accelerometer=EVERY_TERM['accelerometer'],
                                  magnetometer=EVERY_TERM['magnetometer']), batch)
    assert alone['increment'].tobytes() == mixed['increment'].tobytes()


def test_batch_cuts_do_not_change_a_byte():
    batch = stream_batch(4000, FAST)
    whole, _ = run(every_term(), batch)
    rng = np.random.default_rng(0)
    cuts = sorted(set(rng.integers(1, 4000, size=40).tolist()) | {1, 2, 3, 3999})
    pieces, _ = run(every_term(), batch, cuts=cuts)
    for key in whole:
        assert whole[key].tobytes() == pieces[key].tobytes(), key


def test_state_is_resumable():
    batch = stream_batch(4000, FAST)
    model = SensorErrorModel(every_term())
    state = model.start()
    half = 1700

    def apply(s, lo, hi):
        return model.apply(s, int(batch.index[lo]), DT, batch.increment[lo:hi],
                           batch.specific_force[lo:hi], batch.truth[lo:hi])

    first = apply(state, 0, half)
    fork = state.copy()
    rest = apply(state, half, 4000)
    rest_again = apply(fork, half, 4000)
    whole, _ = run(every_term(), batch)
    for key in whole:
        joined = np.concatenate([getattr(first, key), getattr(rest, key)])
        assert joined.tobytes() == whole[key].tobytes(), key
        assert getattr(rest_again, key).tobytes() == getattr(rest, key).tobytes(), key
    assert state.last_index == fork.last_index == 4000


def test_draws_follow_the_documented_streams_and_formulas():
    n, seed, dt = 500, 8, 0.05
    white, walk, sigma, correlation_time = 3.4e-4, 3.9e-5, 2e-4, 2.0
    errors = pure_errors('gyroscope', n, dt=dt, seed=seed, noise_density=white,
                         random_walk=walk, bias_stability=sigma,
                         bias_correlation_time=correlation_time) * dt

    def stream(term: int) -> np.random.Generator:  # gyroscope = sensor 0 (docs/imu-errors.md)
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed,
                                                                          spawn_key=(0, term))))

    w = stream(1).standard_normal((n, 3))
    z_walk = stream(2).standard_normal((n, 2, 3))
    markov = stream(3)
    beta = sigma * markov.standard_normal(3)  # stationary start, then two normals per tact
    z_markov = markov.standard_normal((n, 2, 3))
    x = dt / correlation_time
    phi = math.exp(-x)
    var_beta = sigma ** 2 * (1 - phi ** 2)
    var_integral = sigma ** 2 * correlation_time ** 2 * (2 * x - 3 + 4 * phi - phi ** 2)
    covariance = sigma ** 2 * correlation_time * (1 - phi) ** 2
    a = math.sqrt(var_beta)
    b = covariance / a
    c = math.sqrt(var_integral - b * b)
    bias_walk = np.zeros(3)
    expected = np.empty((n, 3))
    for k in range(n):
        z1, z2 = z_walk[k]
        m1, m2 = z_markov[k]
        expected[k] = (white * math.sqrt(dt) * w[k]
                       + bias_walk * dt + walk * dt ** 1.5 * (z1 / 2 + z2 / math.sqrt(12))
                       + correlation_time * (1 - phi) * beta + b * m1 + c * m2)
        bias_walk = bias_walk + walk * math.sqrt(dt) * z1
        beta = phi * beta + a * m1
    assert np.allclose(errors, expected, rtol=1e-9, atol=1e-9 * np.max(np.abs(expected)))


def test_numpy_twin_gives_the_same_bytes_as_the_compiled_loop():
    batch = stream_batch(3000, FAST)
    compiled, state_compiled = run(every_term(), batch, cuts=[1, 1000])
    twin, state_twin = run(every_term(), batch, cuts=[1, 1000], compiled=False)
    for key in compiled:
        assert compiled[key].tobytes() == twin[key].tobytes(), key
    for sensor in ('gyroscope', 'accelerometer', 'magnetometer'):
        a, b = getattr(state_compiled, sensor), getattr(state_twin, sensor)
        for name in ('walk_bias', 'markov_bias', 'remainder'):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (sensor, name)
        for name in ('white', 'walk', 'markov'):
            assert (getattr(a, name).bit_generator.state
                    == getattr(b, name).bit_generator.state), (sensor, name)


def test_compiled_draws_and_rotation_equal_their_numpy_twins():
    a = np.random.Generator(np.random.PCG64(np.random.SeedSequence(3, spawn_key=(0, 1))))
    b = np.random.Generator(np.random.PCG64(np.random.SeedSequence(3, spawn_key=(0, 1))))
    compiled = kernels.draw_compiled(a, np.empty(100_001))
    assert compiled.tobytes() == kernels.draw_numpy(b, np.empty(100_001)).tobytes()
    assert a.bit_generator.state == b.bit_generator.state
    batch = stream_batch(5000, FAST)
    field = np.array(ImuErrorConfig().magnetic_field)
    assert (body_magnetic_field(batch.truth, field).tobytes()
            == quat.rotate(quat.conjugate(batch.truth), field).tobytes())


def test_gyro_alone_gives_the_same_bytes_as_the_whole_imu():
    batch = stream_batch(3000, FAST)
    whole, _ = run(every_term(), batch)
    model = SensorErrorModel(every_term())
    state = model.start()
    gyro = model.apply_gyro(state, 1, DT, batch.increment, batch.specific_force)
    assert gyro.increment.tobytes() == whole['increment'].tobytes()
    assert gyro.rate.tobytes() == whole['rate'].tobytes()
    with pytest.raises(ValueError, match='accelerometer stream is at tact 0'):
        model.apply(state, 3001, DT, batch.increment[:1], batch.specific_force[:1],
                    batch.truth[:1])
    with pytest.raises(ValueError, match='specific_force is required'):
        model.apply_gyro(model.start(), 1, DT, batch.increment)


def test_apply_refuses_gaps_another_dt_and_bad_shapes():
    model = SensorErrorModel(every_term())
    state = model.start()
    batch = zeros_batch(10)
    args = (batch.increment, batch.specific_force, batch.truth)
    with pytest.raises(ValueError, match='must start at tact 1'):
        model.apply(state, 2, DT, *args)
    model.apply(state, 1, DT, *args)
    with pytest.raises(ValueError, match='this run started with dt = 0.01'):
        model.apply(state, 11, 0.02, *args)
    with pytest.raises(ValueError, match=r'truth of shape \(10, 3\)'):
        model.apply(state, 11, DT, batch.increment, batch.specific_force, batch.increment)
    with pytest.raises(ValueError, match='dt = 0.0 is not allowed'):
        model.apply(state, 11, 0.0, *args)
    empty = model.apply(state, 11, DT, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)))
    assert empty.increment.shape == (0, 3) and state.last_index == 10


# --- validation ------------------------------------------------------------------------------

@pytest.mark.parametrize('sensor, terms, message', [
    ('gyroscope', {'noise_density': -1.0}, 'gyroscope.noise_density = -1.0 is not allowed: '
     'must be a finite number >= 0 (rad/s/√Hz)'),
    ('accelerometer', {'random_walk': 'abc'}, "accelerometer.random_walk = 'abc' is not "
     'allowed: must be a finite number >= 0 (m/s³/√Hz)'),
    ('gyroscope', {'noise_density': True}, 'gyroscope.noise_density = True is not allowed'),
    ('gyroscope', {'noise_density': math.nan}, 'gyroscope.noise_density = nan is not allowed'),
    ('gyroscope', {'scale_misalignment': (0.0,) * 8}, 'gyroscope.scale_misalignment = '
     '[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0] is not allowed: must be a list of 9 finite '
     'numbers (dimensionless, row-major 3×3)'),
    ('magnetometer', {'bias': (1.0, 2.0)}, 'magnetometer.bias = [1.0, 2.0] is not allowed: '
     'must be a list of 3 finite numbers (T)'),
    ('gyroscope', {'resolution': 0.1, 'measurement_range': 0.01}, 'gyroscope.resolution = 0.1 '
     'is not allowed: must be <= gyroscope.measurement_range = 0.01 (rad/s)'),
    ('gyroscope', {'bias_stability': 1e-4}, 'gyroscope.bias_correlation_time = 0.0 is not '
     'allowed: must be > 0 s on every axis where gyroscope.bias_stability > 0'),
    ('accelerometer', {'g_sensitivity': (1.0,) * 9}, 'accelerometer.g_sensitivity = [1.0,'),
    ('gyroscope', {'rate_ramp': 'fast'}, "gyroscope.rate_ramp = 'fast' is not allowed: must be "
     'a finite number (rad/s²)'),
])
def test_bad_values_are_refused_with_one_line_naming_the_key(sensor, terms, message):
    with pytest.raises(ValueError) as error:
        ImuErrorConfig(**{sensor: SensorTermConfig(**terms)})
    assert str(error.value).startswith(message)
    assert '\n' not in str(error.value)


def test_bad_seed_and_field_and_unknown_keys_are_refused():
    with pytest.raises(ValueError, match='seed = -1 is not allowed: must be an integer >= 0'):
        ImuErrorConfig(seed=-1)
    with pytest.raises(ValueError, match='seed = 1.5 is not allowed'):
        ImuErrorConfig(seed=1.5)
    with pytest.raises(ValueError, match='magnetic_field = .* must be a list of 3 finite'):
        ImuErrorConfig(magnetic_field=(1.0, 2.0))
    with pytest.raises(ValueError, match='gyroscope.noise_densty is not a gyroscope key'):
        ImuErrorConfig.from_mapping({'gyroscope': {'noise_densty': 1e-3}})
    with pytest.raises(ValueError, match='magnetometer.g_sensitivity is not a magnetometer key'):
        ImuErrorConfig.from_mapping({'magnetometer': {'g_sensitivity': [0.0] * 9}})
    with pytest.raises(ValueError, match='gyroscop is not a key of an IMU error model'):
        ImuErrorConfig.from_mapping({'gyroscop': {}})


def test_mapping_round_trip_and_negative_ramp_allowed():
    config = every_term(9)
    assert ImuErrorConfig.from_mapping(config.to_mapping()) == config
    assert not config.is_ideal and ImuErrorConfig().is_ideal
    assert ImuErrorConfig(accelerometer=SensorTermConfig(rate_ramp=-1e-5)).accelerometer \
        .rate_ramp == -1e-5


def test_stream_seeds_are_one_child_per_sensor_and_term():
    model = SensorErrorModel(every_term(42))
    keys = {(s, t): model.streams(s)[t].spawn_key
            for s in ('gyroscope', 'accelerometer', 'magnetometer')
            for t in ('turn_on_bias', 'white_noise', 'random_walk', 'gauss_markov')}
    assert len(set(keys.values())) == 12
    assert keys[('accelerometer', 'random_walk')] == (1, 2)
    assert model.streams('gyroscope')['white_noise'].entropy == 42


def test_specific_force_sign_convention_is_shared_with_the_magnetometer():
    # Both are reference vectors seen from the body: f_b = Λ̃ ∘ (0, 0, g) ∘ Λ.
    batch = stream_batch(100, FAST)
    up = body_magnetic_field(batch.truth, (0.0, 0.0, 9.80665))
    assert np.array_equal(up, specific_force(batch.truth))
    assert np.allclose(quat.rotate(batch.truth, up), [0.0, 0.0, 9.80665], atol=1e-14)

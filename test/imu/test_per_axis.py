"""
The error model per axis, its rounding rule, per-run tolerances and Gauss–Markov start.

A term given per axis acts on each axis exactly as that one value would on all three; a
model given one value keeps the bytes it always had (digests recorded from the model before
it took per-axis values), so bags reproduce from their run descriptions.
"""
from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream
from qref_ros.imu.error_config import ImuErrorConfig, SensorTermConfig
from qref_ros.imu.files import config_from_parameters, load_imu_errors, parameters_from_config
from qref_ros.imu.sensor_errors import SensorErrorModel, tolerance_matrix
from qref_ros.ros.nodes.emulator_support import imu_specs
from scipy.spatial.transform import Rotation

DT = 0.01
FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
SENSOR_OUT = {'gyroscope': 'increment', 'accelerometer': 'specific_force',
              'magnetometer': 'magnetic_field'}


def batch(n: int):
    return GyroStream(make_model('precession', **FIG3), DT, 0).batch(1, n)


def run(config: ImuErrorConfig, data, compiled: bool = True, size: int = 0):
    model = SensorErrorModel(config, compiled=compiled)
    state = model.start()
    n = len(data.index)
    size = size or n
    parts = [model.apply(state, lo + 1, DT, data.increment[lo:lo + size],
                         data.specific_force[lo:lo + size], data.truth[lo:lo + size])
             for lo in range(0, n, size)]
    return {key: np.concatenate([getattr(p, key) for p in parts])
            for key in SENSOR_OUT.values()}, state


PER_AXIS = {'noise_density': (3e-4, 5e-4, 2e-4), 'random_walk': (4e-5, 1e-5, 6e-5),
            'bias_stability': (2e-4, 0.0, 1e-4), 'bias_correlation_time': (50.0, 0.0, 20.0),
            'turn_on_bias_sigma': (8e-3, 1e-3, 0.0), 'rate_ramp': (1e-6, -2e-6, 0.0),
            'measurement_range': (5.0, 0.0, 4.0), 'resolution': (1e-4, 0.0, 3e-4)}


def test_a_term_per_axis_acts_on_each_axis_as_that_value_on_all_three():
    data = batch(3000)
    for sensor in ('gyroscope', 'accelerometer', 'magnetometer'):
        values = dict(PER_AXIS)
        if sensor != 'gyroscope':  # a force or field of the accelerometer's, magnetometer's size
            values['measurement_range'] = (160.0, 0.0, 150.0)
        config = ImuErrorConfig(seed=4, **{sensor: SensorTermConfig(**values)})
        out, _ = run(config, data)
        for axis in range(3):
            alone = {key: value[axis] for key, value in values.items()}
            if alone['bias_stability'] == 0.0:
                alone['bias_correlation_time'] = 0.0
            scalar, _ = run(ImuErrorConfig(seed=4, **{sensor: SensorTermConfig(**alone)}), data)
            key = SENSOR_OUT[sensor]
            assert np.array_equal(out[key][:, axis], scalar[key][:, axis]), (sensor, axis)


def test_per_axis_terms_give_the_same_bytes_compiled_numpy_and_cut():
    config = ImuErrorConfig(seed=9, gyroscope=SensorTermConfig(**PER_AXIS),
                            accelerometer=SensorTermConfig(noise_density=(4e-3, 5e-3, 6e-3),
                                                           resolution=(0.0, 1e-3, 2e-3),
                                                           round_each_sample=True))
    data = batch(700)
    compiled, _ = run(config, data)
    twin, _ = run(config, data, compiled=False)
    cut, _ = run(config, data, size=33)
    for key in compiled:
        assert np.array_equal(compiled[key], twin[key])
        assert np.array_equal(compiled[key], cut[key])


def test_three_equal_values_are_the_one_value():
    config = ImuErrorConfig(gyroscope=SensorTermConfig(noise_density=[2e-4, 2e-4, 2e-4],
                                                       non_orthogonality_sigma=[1e-4] * 6))
    assert config.gyroscope.noise_density == 2e-4
    assert config.gyroscope.non_orthogonality_sigma == 1e-4
    mapping = config.to_mapping()['gyroscope']
    assert mapping['noise_density'] == 2e-4 and mapping['random_walk'] == 0.0
    per = ImuErrorConfig(gyroscope=SensorTermConfig(noise_density=[2e-4, 3e-4, 2e-4]))
    assert per.to_mapping()['gyroscope']['noise_density'] == [2e-4, 3e-4, 2e-4]
    assert ImuErrorConfig.from_mapping(per.to_mapping()) == per
    with pytest.raises(ValueError, match=r'or a list of 3 of them \(per axis\)'):
        ImuErrorConfig(gyroscope=SensorTermConfig(noise_density=(1e-4, 2e-4)))
    with pytest.raises(ValueError, match='on every axis where gyroscope.bias_stability > 0'):
        ImuErrorConfig(gyroscope=SensorTermConfig(bias_stability=(1e-4, 1e-4, 0.0),
                                                  bias_correlation_time=(10.0, 0.0, 10.0)))


# The digests of the model's outputs for configurations of one value per term, recorded with
# the model before it took per-axis values (every term of every sensor, and three presets;
# compiled, numpy, and in batches of 300 and 1): the same bytes still.
EVERY_TERM = ImuErrorConfig(
    seed=3,
    gyroscope=SensorTermConfig(
        noise_density=3.39e-4, random_walk=3.88e-5, bias_stability=1e-4,
        bias_correlation_time=1000.0, turn_on_bias_sigma=8.7e-3, bias=(1e-3, -1e-3, 5e-4),
        rate_ramp=1e-7, scale_misalignment=(4e-4, -3e-4, 2.5e-4, 0.0, -3e-4, -1.5e-4, 0.0,
                                            0.0, -3.5e-4),
        g_sensitivity=(4e-7, -5e-7, -3e-7, -2e-7, 9e-7, -8e-7, 1e-7, 5e-7, -6e-7),
        measurement_range=6.98, resolution=8.32e-7),
    accelerometer=SensorTermConfig(noise_density=4e-3, random_walk=6e-3, bias_stability=1e-3,
                                   bias_correlation_time=0.3, turn_on_bias_sigma=0.196,
                                   measurement_range=160.0, resolution=1e-3, rate_ramp=-1e-6),
    magnetometer=SensorTermConfig(noise_density=2e-8, bias=(1e-6, 0.0, 0.0), resolution=1e-8,
                                  bias_stability=1e-9, bias_correlation_time=50.0))
DIGESTS = {
    ('all', True, 20000): '020e9f67517933a5dac8eb838e387d98af7e9263abe3a4a79100e506943faa95',
    ('all', True, 300): '30d25adba26f74fdb0bb57cbf5200c6b17c91e4288b42590a2f95cb4176b9e07',
    ('all', True, 1): '8980f144ea9f0ae21ab5964ba6b03777624fb3b61907f3bfd5f70463107676b3',
    ('all', False, 20000): '020e9f67517933a5dac8eb838e387d98af7e9263abe3a4a79100e506943faa95',
    ('adis16448', True, 20000):
        '4c6fa8f57848a3fb3669e708e313639ce452c6a0bbae0c6f6ace5693742ebfb2',
    ('tactical', True, 20000): 'aa4590eb4a47491e689fa84dffd60e97bc579e5ec959efe97678a9da17e0f3c0',
    ('consumer', True, 20000): '3a27680d549f423e4a8ff2a18e5d6f340a6e2095085c74d5841fc9d600437acc',
}


def digest(config: ImuErrorConfig, compiled: bool, size: int) -> str:
    n = 20000 if size > 1 else 600
    data = batch(n)
    model = SensorErrorModel(config, compiled=compiled)
    state = model.start()
    h = hashlib.sha256()
    for lo in range(0, n, size):
        hi = min(lo + size, n)
        out = model.apply(state, lo + 1, DT, data.increment[lo:hi], data.specific_force[lo:hi],
                          data.truth[lo:hi])
        for values in (out.increment, out.specific_force, out.magnetic_field):
            h.update(np.ascontiguousarray(values).tobytes())
    for sensor in ('gyroscope', 'accelerometer', 'magnetometer'):
        channel = getattr(state, sensor)
        for values in (channel.turn_on_bias, channel.walk_bias, channel.markov_bias,
                       channel.remainder):
            h.update(values.tobytes())
    h.update(model.rate_covariance(DT).tobytes())
    h.update(model.force_covariance(DT).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize('case', sorted(DIGESTS))
def test_one_value_per_term_keeps_its_bytes(case):
    name, compiled, size = case
    config = EVERY_TERM if name == 'all' else load_imu_errors(name, seed=7)
    assert digest(config, compiled, size) == DIGESTS[case]


def test_rounding_each_sample_loses_the_remainder_and_carrying_keeps_it():
    data = batch(4000)
    term = {'noise_density': 3e-4, 'resolution': 1e-3}
    carried, _ = run(ImuErrorConfig(seed=2, gyroscope=SensorTermConfig(**term)), data)
    rounded, state = run(ImuErrorConfig(seed=2, gyroscope=SensorTermConfig(
        round_each_sample=True, **term)), data)
    quantum = 1e-3 * DT
    assert np.allclose(rounded['increment'] / quantum, np.round(rounded['increment'] / quantum),
                       rtol=0, atol=1e-9)
    assert np.all(state.gyroscope.remainder == 0.0)
    exact = np.cumsum(data.increment, axis=0)
    lost = np.abs(np.cumsum(rounded['increment'], axis=0) - exact).max()
    kept = np.abs(np.cumsum(carried['increment'], axis=0) - exact).max()
    # Carried, the summed error is the white noise's walk plus at most q/2; rounded, each
    # sample's rounding error adds up too (here to far more than q/2).
    assert kept < lost
    covariance = SensorErrorModel(ImuErrorConfig(gyroscope=SensorTermConfig(
        round_each_sample=True, **term))).rate_covariance(DT)[0]
    assert covariance == pytest.approx(3e-4 ** 2 / DT + 1e-3 ** 2 / 12.0, rel=1e-15)


def test_tolerances_are_drawn_once_and_composed_as_imu_simulator_does():
    term = SensorTermConfig(scale_misalignment=(1e-3, 0, 0, 0, 0, 0, 0, 0, 0),
                            scale_factor_sigma=(1e-3, 2e-3, 3e-3),
                            misalignment_sigma=(1e-3, 5e-4, 2e-3), non_orthogonality_sigma=4e-4)
    config = ImuErrorConfig(seed=21, gyroscope=term)
    model = SensorErrorModel(config)
    z = np.random.Generator(np.random.PCG64(model.streams('gyroscope')['turn_on_matrix'])
                            ).standard_normal(12)
    s, a, n = np.array([1e-3, 2e-3, 3e-3]) * z[:3], np.array([1e-3, 5e-4, 2e-3]) * z[3:6], \
        4e-4 * z[6:]
    rotation = Rotation.from_euler('XYZ', a).as_matrix()  # intrinsic x, then y, then z
    skew = np.array([[1.0, -n[0], n[1]], [n[2], 1.0, -n[3]], [-n[4], n[5], 1.0]])
    expected = np.diag([1.001, 1.0, 1.0]) @ rotation @ skew @ np.diag(1.0 + s)
    assert np.allclose(tolerance_matrix(s, a, n), rotation @ skew @ np.diag(1.0 + s),
                       rtol=0, atol=2e-16)
    data = batch(50)
    out, _ = run(config, data)
    assert np.allclose(out['increment'], data.increment @ expected.T, rtol=0, atol=1e-18)
    again, _ = run(config, data)
    assert np.array_equal(out['increment'], again['increment'])  # drawn from the seed


def test_drawn_tolerances_have_their_sigma():
    seeds, theta = 1000, np.full((1, 3), 1e-3)
    scale = []
    for seed in range(seeds):
        model = SensorErrorModel(ImuErrorConfig(seed=seed, gyroscope=SensorTermConfig(
            scale_factor_sigma=2e-3)))
        out = model.apply_gyro(model.start(), 1, DT, theta)
        scale.append(out.increment[0] / theta[0] - 1.0)
    # A σ estimated from 1000 × 3 draws: relative standard error 1/√(2·3000) = 1.3 %.
    assert np.std(scale) == pytest.approx(2e-3, rel=4 * 0.013)
    assert abs(np.mean(scale)) < 4 * 2e-3 / math.sqrt(3000)


@pytest.mark.parametrize('start', ['stationary', 'zero', 'turn_on'])
def test_the_gauss_markov_bias_starts_where_it_is_told(start):
    term = SensorTermConfig(bias_stability=1e-3, bias_correlation_time=5.0,
                            turn_on_bias_sigma=(2e-3, 2e-3, 2e-3), gauss_markov_start=start)
    model = SensorErrorModel(ImuErrorConfig(seed=8, gyroscope=term))
    state = model.start()
    drawn = 2e-3 * np.random.Generator(np.random.PCG64(
        model.streams('gyroscope')['turn_on_bias'])).standard_normal(3)
    stationary = 1e-3 * np.random.Generator(np.random.PCG64(
        model.streams('gyroscope')['gauss_markov'])).standard_normal(3)
    gyro = state.gyroscope
    if start == 'stationary':
        assert np.array_equal(gyro.markov_bias, stationary)
        assert np.array_equal(gyro.turn_on_bias, drawn)
    elif start == 'zero':
        assert np.all(gyro.markov_bias == 0.0) and np.array_equal(gyro.turn_on_bias, drawn)
    else:  # the drawn bias is the Gauss–Markov bias' start (which then decays), not a constant
        assert np.array_equal(gyro.markov_bias, drawn) and np.all(gyro.turn_on_bias == 0.0)


def test_turn_on_start_without_a_turn_on_draw_is_the_zero_start():
    term = SensorTermConfig(bias_stability=1e-3, bias_correlation_time=5.0,
                            gauss_markov_start='turn_on')
    assert term.gauss_markov_start == 'turn_on'
    assert ImuErrorConfig(gyroscope=term).gyroscope.gauss_markov_start == 'zero'


def test_per_axis_values_are_node_parameters():
    config = load_imu_errors('stim300')
    specs = {spec.name: spec for spec in imu_specs()}
    for name, value in parameters_from_config(config).items():
        assert specs[name].check(value) is None, (name, value)
    assert config_from_parameters(parameters_from_config(config)) == config
    noise = specs['gyroscope.noise_density']
    assert 'or a list of 3 such values' in str(noise.check([1e-4, 2e-4]))
    assert noise.check([1e-4, -2e-4, 1e-4]) is not None
    assert specs['gyroscope.non_orthogonality_sigma'].check([1e-4] * 6) is None
    assert specs['gyroscope.gauss_markov_start'].check('zero') is None
    assert specs['gyroscope.gauss_markov_start'].check('now') is not None
    assert specs['imu_format'].check('gazebo-sdf') is None
    assert specs['imu_format'].check('matlab') is not None
    assert not math.isnan(config.gyroscope.axes('noise_density')[0])

"""IMU descriptions in every dialect: read in their own meaning, told apart, written, refused."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, List

import numpy as np
import pytest
from qref_ros.config import parse_yaml, SOURCE_CONFIG_DIR
from qref_ros.imu.dialects import comment, DIALECTS, read_description, write_description
from qref_ros.imu.error_config import ImuErrorConfig, sensor_keys, SENSORS, SensorTermConfig
from qref_ros.imu.files import load_imu_errors, PRESETS
from qref_ros.imu.sensor_errors import SensorErrorModel

FILES = Path(__file__).resolve().parent / 'files'
DEG = math.pi / 180.0
DIALECT_OF = {
    'kalibr_imu.yaml': 'kalibr', 'kalibr_imucam_results.yaml': 'kalibr',
    'openvins_kalibr_imu_chain.yaml': 'openvins', 'euroc_sensor.yaml': 'euroc',
    'gazebo_imu.sdf': 'gazebo-sdf', 'gazebo_imu.urdf': 'gazebo-sdf',
    'rotors_imu.sdf': 'rotors', 'rotors_imu.yaml': 'rotors',
    'rwth_imu_simulator.yaml': 'rwth', 'gnss_ins_sim_imu_err.py': 'gnss-ins-sim',
}
RATE_OF = {'kalibr_imu.yaml': 200.0, 'kalibr_imucam_results.yaml': 200.0,
           'openvins_kalibr_imu_chain.yaml': 200.0, 'euroc_sensor.yaml': 200.0,
           'gazebo_imu.sdf': 250.0, 'gazebo_imu.urdf': 100.0, 'rotors_imu.sdf': None,
           'rotors_imu.yaml': None, 'rwth_imu_simulator.yaml': 200.0,
           'gnss_ins_sim_imu_err.py': 100.0}
ROUNDING = 4 * np.finfo(float).eps
"""A few units in the last place: the tolerance of a value computed in another order."""


def read(name: str, dialect=None):
    return read_description(FILES / name, dialect)


def term(**values) -> SensorTermConfig:
    return SensorTermConfig(**values)


def near(a, b) -> bool:
    """Equal to a few ulps, per axis (one value or a tuple)."""
    return bool(np.allclose(np.atleast_1d(a), np.atleast_1d(b), rtol=ROUNDING, atol=0.0))


def measured(config: ImuErrorConfig, rate, force) -> Dict[str, np.ndarray]:
    """Return what the model publishes, without its random terms, for one true rate and force."""
    def deterministic(t: SensorTermConfig) -> SensorTermConfig:
        return SensorTermConfig(scale_misalignment=t.scale_misalignment,
                                g_sensitivity=t.g_sensitivity, bias=t.bias)
    model = SensorErrorModel(ImuErrorConfig(
        **{s: deterministic(getattr(config, s)) for s in SENSORS}))
    dt = 0.01
    out = model.apply(model.start(), 1, dt, np.array([rate]) * dt, np.array([force]),
                      np.array([[1.0, 0.0, 0.0, 0.0]]))
    return {'gyroscope': out.rate[0], 'accelerometer': out.specific_force[0]}


# --- every dialect, read in its own meaning ------------------------------------------------

def test_every_file_is_told_by_its_content_with_its_rate():
    assert sorted(DIALECT_OF) == sorted(p.name for p in FILES.iterdir())
    for name, dialect in DIALECT_OF.items():
        reading = read(name)
        assert reading.dialect == dialect, name
        assert reading.rate_hz == RATE_OF[name], name
        assert read(name, dialect).config == reading.config, name


@pytest.mark.parametrize('name', ['kalibr_imu.yaml', 'euroc_sensor.yaml'])
def test_kalibr_and_euroc_are_continuous_densities(name):
    config = read(name).config
    values = {'kalibr_imu.yaml': (1.9e-4, 2.8e-5, 2.2e-3, 3.5e-3),
              'euroc_sensor.yaml': (1.7e-4, 2.0e-5, 2.0e-3, 3.0e-3)}[name]
    assert config.gyroscope == term(noise_density=values[0], random_walk=values[1])
    assert config.accelerometer == term(noise_density=values[2], random_walk=values[3])
    assert config.magnetometer.is_ideal and config.seed == 0


def test_kalibr_results_measure_what_kalibrs_scale_misalignment_model_measures():
    config = read('kalibr_imucam_results.yaml').config
    assert config.gyroscope.noise_density == 1.8e-4 and config.gyroscope.random_walk == 2.6e-5
    m = np.array([[0.9991, 0.0, 0.0], [0.0013, 1.0008, 0.0], [-0.0006, 0.0009, 0.9996]])
    a = np.array([[1.2e-5, -3.0e-6, 4.0e-6], [2.0e-6, 9.0e-6, -5.0e-6], [-1.0e-6, 6.0e-6, 1.1e-5]])
    c = np.array([[0.999999515, -0.000899879801, 0.000400269911],
                  [0.0009001198, 0.999999415, -0.000599819867],
                  [-0.000399729911, 0.000600179867, 0.99999974]])
    m_accel = np.array([[1.0012, 0.0, 0.0], [0.0007, 0.9985, 0.0], [-0.0011, 0.0004, 1.0021]])
    rate, force = np.array([0.3, -0.2, 0.5]), np.array([0.4, -0.7, 9.8])
    out = measured(config, rate, force)
    # Kalibr (IccSensors.py): ω_m = M·C·ω + A·C·a, a_m = M_a·a.
    assert np.allclose(out['gyroscope'], m @ c @ rate + a @ c @ force, rtol=0, atol=1e-15)
    assert np.allclose(out['accelerometer'], m_accel @ force, rtol=0, atol=1e-14)


def test_openvins_measures_what_its_simulator_measures():
    reading = read('openvins_kalibr_imu_chain.yaml')
    config = reading.config
    assert config.gyroscope.noise_density == 1.8e-4 and config.accelerometer.random_walk == 3.1e-3
    tw = np.array([[1.0004, 0.0, 0.0], [0.0006, 0.9993, 0.0], [-0.0002, 0.0005, 1.0011]])
    ta = np.array([[0.9989, 0.0, 0.0], [0.0004, 1.0007, 0.0], [0.0009, -0.0003, 0.9995]])
    tg = 1e-5 * np.eye(3)
    rate, force = np.array([0.3, -0.2, 0.5]), np.array([0.4, -0.7, 9.8])
    out = measured(config, rate, force)
    # OpenVINS Simulator.cpp: ω_m = Tw·R_IMUtoGYRO·ω + Tg·a, a_m = Ta·R_IMUtoACC·a (R = I).
    assert np.allclose(out['gyroscope'], tw @ rate + tg @ force, rtol=0, atol=1e-15)
    assert np.allclose(out['accelerometer'], ta @ force, rtol=0, atol=1e-14)


def test_gazebo_stddev_is_per_sample_at_the_sensor_rate_per_axis():
    config = read('gazebo_imu.sdf').config
    gyro, accel = config.gyroscope, config.accelerometer
    assert near(gyro.noise_density, (0.0031 / math.sqrt(250), 0.0031 / math.sqrt(250),
                                     0.0046 / math.sqrt(250)))
    # Gauss–Markov of driving density q: steady state q·√(T/2), starting at the turn-on draw,
    # which is 0 here (bias_stddev 0).
    assert near(gyro.bias_stability, (4e-4 * math.sqrt(1800), 4e-4 * math.sqrt(1800),
                                      6e-4 * math.sqrt(1800)))
    assert gyro.bias_correlation_time == 3600.0 and gyro.gauss_markov_start == 'zero'
    assert gyro.turn_on_bias_sigma == 0.0 and gyro.random_walk == 0.0
    assert near(accel.noise_density, (0.032 / math.sqrt(250), 0.032 / math.sqrt(250),
                                      0.041 / math.sqrt(250)))
    assert near(accel.bias_stability, (0.004 * math.sqrt(1800), 0.004 * math.sqrt(1800),
                                       0.005 * math.sqrt(1800)))


def test_gazebo_urdf_in_the_sdf_14_noise_form():
    config = read('gazebo_imu.urdf').config
    assert near(config.gyroscope.noise_density, 2e-4 / 10.0)
    # Gazebo's bias ±(bias_mean + bias_stddev·z): a normal of the same σ here.
    assert near(config.gyroscope.turn_on_bias_sigma, math.sqrt(7.5e-6 ** 2 + 8e-7 ** 2))
    assert near(config.accelerometer.noise_density, 1.7e-2 / 10.0)
    assert near(config.accelerometer.turn_on_bias_sigma, math.sqrt(0.1 ** 2 + 0.001 ** 2))
    assert config.gyroscope.bias == (0.0, 0.0, 0.0) and config.gyroscope.bias_stability == 0.0


@pytest.mark.parametrize('name', ['rotors_imu.sdf', 'rotors_imu.yaml'])
def test_rotors_random_walk_drives_a_gauss_markov_bias_from_zero(name):
    config = read(name).config
    gyro, accel = config.gyroscope, config.accelerometer
    assert gyro.noise_density == 0.0003394 and gyro.random_walk == 0.0
    assert near(gyro.bias_stability, 3.8785e-05 * math.sqrt(1000.0 / 2.0))
    assert gyro.bias_correlation_time == 1000.0 and gyro.gauss_markov_start == 'zero'
    assert gyro.turn_on_bias_sigma == 0.0087
    assert near(accel.bias_stability, 0.006 * math.sqrt(300.0 / 2.0))
    assert accel.turn_on_bias_sigma == 0.196


def test_px4_plugin_starts_its_bias_at_the_turn_on_draw(tmp_path):
    text = (FILES / 'rotors_imu.sdf').read_text(encoding='utf-8').replace(
        'librotors_gazebo_imu_plugin.so', 'libgazebo_imu_plugin.so')
    path = tmp_path / 'px4.sdf'
    path.write_text(text, encoding='utf-8')
    gyro = read_description(path).config.gyroscope
    assert gyro.gauss_markov_start == 'turn_on' and gyro.turn_on_bias_sigma == 0.0087


def test_rwth_imu_simulator_per_axis_with_its_own_formulas():
    reading = read('rwth_imu_simulator.yaml')
    gyro, accel = reading.config.gyroscope, reading.config.accelerometer
    assert reading.config.seed == 7 and reading.rate_hz == 1.0 / 0.005
    assert gyro.noise_density == (0.00021, 0.00023, 0.00019)
    assert gyro.random_walk == (3.2e-05, 3.6e-05, 2.9e-05)
    # IMU-Simulator's S_B = 2B²ln2/(π·0.4365²·T), steady state S_B·T/2.
    sigma = [math.sqrt(2 * b * b * math.log(2) / (math.pi * 0.4365 ** 2 * t) * t / 2)
             for b, t in ((2.1e-05, 300.0), (2.4e-05, 350.0), (1.9e-05, 250.0))]
    assert near(gyro.bias_stability, sigma)
    assert gyro.bias_correlation_time == (300.0, 350.0, 250.0)
    assert gyro.gauss_markov_start == 'zero'
    assert near(gyro.turn_on_bias_sigma, 8.72664625997165e-03 / math.sqrt(3))
    assert near(gyro.scale_factor_sigma, 0.5 / 100 / math.sqrt(3))
    assert near(gyro.misalignment_sigma, 1e-3 / math.sqrt(3))
    assert near(gyro.non_orthogonality_sigma, 5e-4 / math.sqrt(3))
    assert gyro.measurement_range == 34.9 and gyro.resolution == 1.0653e-06
    assert gyro.round_each_sample and accel.round_each_sample
    assert near(accel.turn_on_bias_sigma, (0.05 / math.sqrt(3), 0.05 / math.sqrt(3),
                                           0.08 / math.sqrt(3)))


def test_rwth_switches_turn_terms_off(tmp_path):
    text = (FILES / 'rwth_imu_simulator.yaml').read_text(encoding='utf-8')
    off = text.replace('enable_stochastic_error: true', 'enable_stochastic_error: false', 1)
    off = off.replace('enable_quantization: true', 'enable_quantization: false', 1)
    path = tmp_path / 'off.yaml'
    path.write_text(off, encoding='utf-8')
    accel = read_description(path).config.accelerometer  # the first section is the accel's
    assert accel.noise_density == 0.0 and accel.bias_stability == 0.0
    assert accel.resolution == 0.0 and not accel.round_each_sample
    assert accel.measurement_range == 156.9


def test_gnss_ins_sim_units_and_gauss_markov_from_zero():
    reading = read('gnss_ins_sim_imu_err.py')
    gyro, accel, mag = (reading.config.gyroscope, reading.config.accelerometer,
                        reading.config.magnetometer)
    assert near(gyro.noise_density, (0.25 * DEG / 60, 0.25 * DEG / 60, 0.30 * DEG / 60))
    assert near(gyro.bias_stability, (30 * DEG / 3600, 30 * DEG / 3600, 36 * DEG / 3600))
    assert gyro.bias_correlation_time == 3000.0 and gyro.gauss_markov_start == 'zero'
    assert near(accel.noise_density, (0.03119 / 60, 0.03009 / 60, 0.04779 / 60))
    assert accel.bias_stability == (4.29e-3, 5.72e-3, 8.02e-3)
    assert near(mag.noise_density, 0.2e-6 / math.sqrt(100.0))  # µT per sample at fs


def test_gnss_ins_sim_as_yaml_and_its_infinite_correlation(tmp_path):
    path = tmp_path / 'imu_err.yaml'
    path.write_text('gyro_b: [36.0, 0.0, 0.0]\ngyro_arw: [0.25, 0.25, 0.25]\n'
                    'gyro_b_stability: [3.5, 3.5, 3.5]\ngyro_b_corr: [.inf, .inf, .inf]\n'
                    'accel_b: [0.0, 0.0, 0.0]\naccel_vrw: [0.03, 0.03, 0.03]\n'
                    'accel_b_stability: [0.0, 0.0, 0.0]\nfs: 50.0\n', encoding='utf-8')
    gyro = read_description(path).config.gyroscope
    assert near(gyro.bias, (36 * DEG / 3600, 0.0, 0.0))
    # pathgen.bias_drift: an infinite correlation adds b_stability as white noise per sample.
    assert near(gyro.noise_density, math.hypot(0.25 * DEG / 60, 3.5 * DEG / 3600 / math.sqrt(50)))
    assert gyro.bias_stability == 0.0


def test_error_file_keeps_its_source_text(tmp_path):
    path = tmp_path / 'e.yaml'
    path.write_text("source: 'datasheet of the unit'\ngyroscope: {noise_density: 1e-4}\n",
                    encoding='utf-8')
    assert read_description(path).config.gyroscope.noise_density == 1e-4


# --- read → write → read -------------------------------------------------------------------

def _rewritten(tmp_path: Path, config: ImuErrorConfig, dialect: str, rate, stem: str):
    written = write_description(config, dialect, rate)
    path = tmp_path / f'{stem}.{dialect}'
    path.write_text(written.with_comments(comment(dialect, ['written -- by the test', ''])),
                    encoding='utf-8')
    return written, read_description(path)


@pytest.mark.parametrize('name', sorted(DIALECT_OF))
def test_read_write_read_is_exact_in_the_same_dialect(tmp_path, name):
    reading = read(name)
    written, again = _rewritten(tmp_path, reading.config, reading.dialect,
                                reading.rate_hz or 200.0, 'again')
    assert again.dialect == reading.dialect and again.rate_hz == reading.rate_hz
    assert not written.not_held
    first, second = reading.config.to_mapping(), again.config.to_mapping()
    for sensor in SENSORS:
        for key in sensor_keys(sensor):
            a, b = first[sensor][key], second[sensor][key]
            if key in ('scale_misalignment', 'g_sensitivity') and a != b:
                # Kalibr's M·C rebuilt from an LQ factorisation: one rounding of 1.
                assert np.max(np.abs(np.subtract(a, b))) <= np.finfo(float).eps, (sensor, key)
            else:
                assert a == b, (name, sensor, key, a, b)
    assert first['seed'] == second['seed']


SYNONYMS = {'bias_stability': 'Gauss–Markov', 'bias_correlation_time': 'Gauss–Markov',
            'gauss_markov_start': 'Gauss–Markov', 'round_each_sample': 'resolution',
            'non_orthogonality_sigma': 'non_orthogonality', 'random_walk': 'random',
            'bias': 'bias'}


def _named(sensor: str, key: str, notes: List[str]) -> bool:
    words = (key, SYNONYMS.get(key, key))
    return any(sensor in note and any(w in note for w in words) for note in notes)


def _same(a, b) -> bool:
    """
    Tell whether two values are equal: numbers to a few ulps, matrices to one rounding of 1.

    A dialect's units are another rounding; an LQ factorisation rebuilds M·C.
    """
    if isinstance(a, (str, bool)) or isinstance(b, (str, bool)):
        return a == b
    a, b = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
    if a.size == 9:
        return bool(np.max(np.abs(a - b)) <= 2 * np.finfo(float).eps)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=ROUNDING, atol=0.0)) or (
        a.size != b.size and bool(np.allclose(a, b, rtol=ROUNDING, atol=0.0)))


@pytest.mark.parametrize('source', sorted(DIALECT_OF) + list(PRESETS))
def test_what_a_dialect_cannot_hold_is_named_never_dropped(tmp_path, source):
    config = (read(source).config if source in DIALECT_OF else load_imu_errors(source))
    for dialect in DIALECTS:
        written, back = _rewritten(tmp_path, config, dialect, 200.0, 'x')
        notes = written.conversions + written.not_held
        first, second = config.to_mapping(), back.config.to_mapping()
        for sensor in SENSORS:
            for key in sensor_keys(sensor):
                if not _same(first[sensor][key], second[sensor][key]):
                    assert _named(sensor, key, notes), (source, dialect, sensor, key, notes)
        if first['seed'] != second['seed']:
            assert any('seed' in n for n in notes)


# --- refusals: one line, the file, the dialect, the key, the rule --------------------------

def _refusal(tmp_path: Path, name: str, text: str, dialect=None) -> str:
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    with pytest.raises(ValueError) as error:
        read_description(path, dialect)
    message = str(error.value)
    assert '\n' not in message and str(path) in message
    return message


KALIBR = (FILES / 'kalibr_imu.yaml').read_text(encoding='utf-8')
NESTED = (FILES / 'kalibr_imucam_results.yaml').read_text(encoding='utf-8')
OPENVINS = (FILES / 'openvins_kalibr_imu_chain.yaml').read_text(encoding='utf-8')
EUROC = (FILES / 'euroc_sensor.yaml').read_text(encoding='utf-8')
SDF = (FILES / 'gazebo_imu.sdf').read_text(encoding='utf-8')
ROTORS = (FILES / 'rotors_imu.sdf').read_text(encoding='utf-8')
RWTH = (FILES / 'rwth_imu_simulator.yaml').read_text(encoding='utf-8')
GNSS = (FILES / 'gnss_ins_sim_imu_err.py').read_text(encoding='utf-8')


@pytest.mark.parametrize('name, text, expected', [
    ('k.yaml', KALIBR.replace('1.9e-04', '-1.9e-04'),
     '(Kalibr imu.yaml): gyroscope_noise_density = -0.00019 is not allowed: must be a finite '
     'number >= 0 (rad/s/√Hz)'),
    ('k.yaml', KALIBR + 'imu_name: adis\n',
     '(Kalibr imu.yaml): imu_name is not allowed: not a Kalibr imu.yaml key'),
    ('n.yaml', NESTED.replace('model: scale-misalignment', 'model: scale-misalignment-size-'
                              'effect'),
     "imu0.model = 'scale-misalignment-size-effect' is not allowed: the size effect"),
    ('n.yaml', NESTED.replace('0.999999740000', '0.99'),
     'imu0.gyroscopes.C_gyro_i = [[0.999999515, '),
    ('n.yaml', NESTED + 'imu1:\n  gyroscope_noise_density: 1e-4\n',
     'imu1 is not allowed: one IMU per file: this one has imu0, imu1'),
    ('o.yaml', OPENVINS.replace('"kalibr"', '"rpng"'),
     'imu0.Tw = [[1.0004, 0.0, 0.0], [0.0006, 0.9993, 0.0], [-0.0002, 0.0005, 1.0011]] is not '
     'allowed: must be upper triangular: model rpng keeps only the upper triangle'),
    ('o.yaml', OPENVINS.replace('"kalibr"', '"cal"'),
     "imu0.model = 'cal' is not allowed: must be kalibr, calibrated or rpng"),
    ('e.yaml', EUROC.replace('sensor_type: imu', 'sensor_type: camera'),
     "(EuRoC sensor.yaml): sensor_type = 'camera' is not allowed: must be imu"),
    ('e.yaml', EUROC.replace('rate_hz: 200', 'rate_hz: 0'),
     'rate_hz = 0 is not allowed: must be a finite number > 0 (Hz)'),
    ('e.yaml', EUROC.replace('  rows: 4\n', '  rows: 3\n'),
     'T_BS = {'),
    ('g.sdf', SDF.replace('<stddev>0.0031</stddev>', '<stddev>0.0031</stddev><precision>'
                          '0.001</precision>', 1),
     '(Gazebo SDF <sensor type="imu">): angular_velocity.x.noise.precision = 0.001 is not '
     'allowed: quantises only with noise type="gaussian_quantized"'),
    ('g.sdf', SDF.replace('<update_rate>250</update_rate>', ''),
     'angular_velocity.x.noise.stddev = 0.0031 is not allowed: is a σ per sample at the '
     "sensor's update_rate"),
    ('g.sdf', SDF.replace('<dynamic_bias_correlation_time>3600.0', '<dynamic_bias_correlation'
                          '_time>0.0', 1),
     'dynamic_bias_correlation_time = 0.0 is not allowed: must be > 0 s when '
     'dynamic_bias_stddev > 0'),
    ('g.sdf', SDF.replace('<stddev>0.0031</stddev>', '<stddev>${gyro_noise}</stddev>', 1),
     "stddev = '${gyro_noise}' is not allowed: must be a number: xacro expressions are not "
     'evaluated'),
    ('g.sdf', SDF.replace('<stddev>0.0031</stddev>', '<sigma>0.0031</sigma>', 1),
     'angular_velocity.x.noise.sigma is not allowed: not a key of an SDF noise'),
    ('g.sdf', SDF.replace('type="gaussian"', 'type="uniform"', 1),
     "angular_velocity.x.noise.type = 'uniform' is not allowed: must be one of none, gaussian"),
    ('r.sdf', ROTORS.replace('      <gyroscopeTurnOnBiasSigma>0.0087</gyroscopeTurnOnBiasSigma>'
                             '\n', ''),
     'gyroscopeTurnOnBiasSigma is not allowed: must be given: the plugin would take its '
     'ADIS16448 default'),
    ('r.sdf', ROTORS.replace('<imuTopic>', '<gyroscopeBiasRandomWalk>1e-4</gyroscopeBias'
                             'RandomWalk><imuTopic>'),
     'gyroscopeBiasRandomWalk = 0.0001 is not allowed: must equal gyroscopeRandomWalk'),
    ('w.yaml', RWTH.replace('N: [0.00021, 0.00023, 0.00019]', 'N: [0.00021, 0.00023]'),
     '(rwth-irt IMU-Simulator YAML): imu_simulator.model_parameter_settings.gyroscope.N = '
     '[0.00021, 0.00023] is not allowed: must be 1 or 3 finite numbers'),
    ('w.yaml', RWTH.replace('[5e-04, 5e-04, 5e-04, 5e-04, 5e-04, 5e-04]', '[2e-04, 2e-04, '
                            '2e-04]', 1),
     'accelerometer.interval_non_orthogonality = [0.0002, 0.0002, 0.0002] is not allowed: '
     'must be 1 or 6 finite numbers >= 0 (rad): IMU-Simulator takes six angles'),
    ('w.yaml', RWTH.replace('enable_scaling: true', 'enable_scaling: 1', 1),
     'imu_simulator.model_enable_settings.accelerometer.enable_scaling = 1 is not allowed: '
     'must be true or false'),
    ('w.yaml', RWTH.replace('correlation_time: [300.0, 350.0, 250.0]',
                            'correlation_time: [300.0, 0.0, 250.0]'),
     'imu_simulator.model_parameter_settings.gyroscope.correlation_time = [300.0, 0.0, 250.0] '
     'is not allowed: must be > 0 s on every axis where'),
    ('s.py', GNSS.replace('fs = [100.0, 10.0, 100.0]', 'rate = 100.0'),
     '(gnss-ins-sim IMU error dictionary): mag_std = [0.2, 0.2, 0.2] is not allowed: is a σ '
     'per sample at the magnetometer rate'),
    ('s.py', GNSS.replace("'gyro_b_corr': np.array([3000.0, 3000.0, 3000.0]),", '').replace(
        'fs = [100.0, 10.0, 100.0]', ''),
     'with gyro_b_corr infinite (its default) gnss-ins-sim adds gyro_b_stability as white '
     'noise per sample: give its sample rate as fs'),
    ('s.py', GNSS.replace("'gyro_arw'", "'gyro_awr'"),
     'gyro_awr is not allowed: not a gnss-ins-sim IMU error dictionary key'),
    ('s.py', GNSS.replace('np.array([0.25, 0.25, 0.30])', 'arw_of(unit)'),
     "imu_err['gyro_arw'] = 'arw_of(unit)' is not allowed: must be a literal value"),
])
def test_bad_files_are_one_line_naming_file_dialect_key_and_rule(tmp_path, name, text,
                                                                 expected):
    message = _refusal(tmp_path, name, text)
    assert expected in message, message


def test_files_that_are_not_sensor_descriptions_say_what_they_are(tmp_path):
    vins = ('%YAML:1.0\nimu_topic: "/imu0"\nacc_n: 0.08\ngyr_n: 0.004\nacc_w: 0.00004\n'
            'gyr_w: 2.0e-6\ng_norm: 9.81007\n')
    assert 'it is a VINS-Fusion configuration: an estimator configuration' in _refusal(
        tmp_path, 'vins.yaml', vins)
    imu_utils = '%YAML:1.0\nGyr:\n  avg-axis:\n    gyr_n: 2.1e-3\n    gyr_w: 2.4e-5\n'
    assert 'gyr_w, acc_w are bias-instability figures' in _refusal(tmp_path, 'u.yaml',
                                                                   imu_utils)
    assert 'not an XML file' not in _refusal(tmp_path, 'x.sdf', '<sdf><model/></sdf>')
    assert 'an XML file without a <sensor type="imu">' in _refusal(
        tmp_path, 'x.sdf', '<sdf><model/></sdf>')
    assert 'is not valid XML' in _refusal(tmp_path, 'y.sdf', '<sdf><model></sdf>')
    both = SDF.replace('</link>', '</link>' + ROTORS.split('<model name="hex">')[1].split(
        '</model>')[0].split('</link>')[1])
    assert 'give --imu-format gazebo-sdf or rotors' in _refusal(tmp_path, 'both.sdf', both)
    assert read_description(_write(tmp_path, 'both.sdf', both), 'rotors').dialect == 'rotors'


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


def test_a_forced_format_reads_the_file_as_that_dialect():
    euroc = FILES / 'euroc_sensor.yaml'
    assert read_description(euroc, 'euroc').config == read_description(euroc).config
    message = str(pytest.raises(ValueError, read_description, euroc, 'kalibr').value)
    assert '(Kalibr imu.yaml): sensor_type is not allowed: not a Kalibr imu.yaml key' in message
    message = str(pytest.raises(ValueError, read_description, FILES / 'kalibr_imu.yaml',
                                'rwth').value)
    assert '(rwth-irt IMU-Simulator YAML)' in message and 'accelerometer_noise_density' in message
    assert 'must be one of' in str(pytest.raises(ValueError, read_description, euroc,
                                                 'matlab').value)


def test_the_kalibr_header_of_opencv_is_read_and_extras_are_accepted():
    assert read('openvins_kalibr_imu_chain.yaml').config.gyroscope.random_walk == 2.4e-05
    # rostopic (Kalibr), comment and T_BS (EuRoC), plugin and topic (Gazebo) are accepted.
    assert read('euroc_sensor.yaml').dialect == 'euroc'


# --- presets -------------------------------------------------------------------------------

STIM300 = """imu_simulator:
  general_settings: {sample_time: 0.008, seed: 42, use_constant_seed: false}
  model_parameter_settings:
    accelerometer:
      N: [0.00144813183998857, 0.00144218525538188, 0.00145192879193856]
      B: [0.000259469978374161, 0.000284359672626612, 0.000266572030700551]
      K: [9.72968195066955e-06, 1.50448806164571e-05, 5.61621872457085e-06]
      correlation_time: [44.2425330327468, 29.931356998205, 175.918924554171]
      interval_turn_on_bias: [0.04903325, 0.04903325, 0.04903325]
      measurement_range: [49.03325, 49.03325, 49.03325]
      interval_scale_factor: [0.2, 0.2, 0.2]
      interval_misalignment: [1e-3, 1e-3, 1e-3]
      interval_non_orthogonality: [2e-04, 2e-04, 2e-04, 2e-04, 2e-04, 2e-04]
      resolution: [5.8447634e-06, 5.8447634e-06, 5.8447634e-06]
    gyroscope:
      N: [0.000207479860047933, 0.000243411420514079, 0.000187943045943727]
      B: [8.601448819572e-07, 9.49331921834923e-07, 9.20618084887883e-07]
      K: [1.85470342042531e-07, 1.1738725498127e-07, 2.26095960190654e-07]
      correlation_time: [1315.9775377824, 5263.99037881102, 124.14459722317]
      interval_turn_on_bias: [4.84813681109536e-04, 4.84813681109536e-04, 4.84813681109536e-04]
      measurement_range: [6.98131700797732, 6.98131700797732, 6.98131700797732]
      interval_scale_factor: [0.5, 0.5, 0.5]
      interval_misalignment: [1e-3, 1e-3, 1e-3]
      interval_non_orthogonality: [2e-04, 2e-04, 2e-04, 2e-04, 2e-04, 2e-04]
      resolution: [8.32e-07, 8.32e-07, 8.32e-07]
"""
"""The model parameters of rwth-irt IMU-Simulator's config/stim300.yaml (its numbers)."""


def test_the_stim300_preset_is_imu_simulators_stim300_in_its_own_meaning(tmp_path):
    path = tmp_path / 'stim300.yaml'
    path.write_text(STIM300, encoding='utf-8')
    assert read_description(path).config == load_imu_errors('stim300')


def test_every_preset_says_where_its_numbers_come_from():
    for name in PRESETS:
        document = parse_yaml((SOURCE_CONFIG_DIR / 'imu' / f'{name}.yaml').read_text(
            encoding='utf-8'), name)
        kind = document['source'].split(':')[0]
        assert kind in ('measured fit', 'simulator defaults', 'typical values of a grade, '
                        'neither a datasheet nor a fit', 'none'), (name, kind)


def test_a_gauss_markov_bias_reads_as_a_bias_instability_of_its_hump():
    from qref_ros.imu.dialects.base import FLAT_FACTOR, gauss_markov_peak, instability_of
    from scipy.optimize import minimize_scalar

    # An independent maximum of σ_GM(τ)/σ = √(2x − 3 + 4e^{−x} − e^{−2x})/x, x = τ/T_c.
    best = minimize_scalar(lambda x: -math.sqrt(2 * x - 3 + 4 * math.exp(-x)
                                                - math.exp(-2 * x)) / x,
                           bounds=(1.0, 3.0), method='bounded', options={'xatol': 1e-10})
    peak, at = gauss_markov_peak()
    assert peak == pytest.approx(-best.fun, rel=1e-9) and at == pytest.approx(best.x, abs=2e-5)
    assert FLAT_FACTOR == math.sqrt(2 * math.log(2) / math.pi)
    assert instability_of(1.0) == pytest.approx(-best.fun / FLAT_FACTOR, rel=1e-9)
    assert 0.929 < instability_of(1.0) < 0.930  # the B = 0.9294·σ docs/imu-errors.md states


def test_the_emulator_node_reads_a_file_in_the_dialect_it_is_told(tmp_path):
    from qref_ros.ros.nodes.emulator_support import imu_error_config

    euroc = str(FILES / 'euroc_sensor.yaml')
    config = imu_error_config({'imu_errors': euroc, 'imu_format': 'euroc'}, given=())
    assert config == read(euroc.split('/')[-1]).config
    with pytest.raises(ValueError) as error:
        imu_error_config({'imu_errors': euroc, 'imu_format': 'kalibr'}, given=())
    assert str(error.value).startswith(f"imu_errors = '{euroc}' (Kalibr imu.yaml): sensor_type")

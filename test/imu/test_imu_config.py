"""IMU error configuration: presets, error files, Kalibr files, the YAML rule, flat parameters."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from qref_ros.config import parse_yaml, ros_scalar
from qref_ros.config import SOURCE_CONFIG_DIR
from qref_ros.imu.files import (config_from_parameters, imu_parameters, load_error_file,
                                load_imu_errors, parameters_from_config, PRESETS)
from qref_ros.imu.sensor_errors import ImuErrorConfig, SensorTermConfig
import yaml

KALIBR_FILE = """\
#Accelerometers
accelerometer_noise_density: 1.86e-03   #Noise density (continuous-time)
accelerometer_random_walk:   4.33e-04   #Bias random walk

#Gyroscopes
gyroscope_noise_density:     1.87e-04   #Noise density (continuous-time)
gyroscope_random_walk:       2.66e-05   #Bias random walk

rostopic:                    /imu0      #the IMU ROS topic
update_rate:                 200.0      #Hz (for discretization of the values above)
"""


def write(tmp_path: Path, text: str, name: str = 'imu.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text, encoding='utf-8')
    return path


def one_line_error(call, *args, **kwargs) -> str:
    with pytest.raises(ValueError) as error:
        call(*args, **kwargs)
    message = str(error.value)
    assert '\n' not in message
    return message


# --- presets ---------------------------------------------------------------------------------

def test_every_preset_loads_and_names_its_source():
    assert {p.stem for p in (SOURCE_CONFIG_DIR / 'imu').glob('*.yaml')} == set(PRESETS)
    for name in PRESETS:
        config = load_imu_errors(name)
        assert config.is_ideal == (name == 'ideal'), name
        text = (SOURCE_CONFIG_DIR / 'imu' / f'{name}.yaml').read_text(encoding='utf-8')
        assert any(line.startswith('# Source:') for line in text.splitlines()), name


def test_preset_values():
    tactical = load_imu_errors('tactical')
    assert tactical.gyroscope.scale_misalignment[0] == 400.0e-6
    assert tactical.gyroscope.noise_density == pytest.approx(0.01 * math.pi / 180 / 60,
                                                             rel=1e-15)
    assert tactical.gyroscope.g_sensitivity[4] == pytest.approx(
        1.9 * math.pi / 180 / 3600 / 9.80665, rel=1e-15)
    stim = load_imu_errors('stim300')
    assert stim.gyroscope.resolution == 8.32e-07
    assert stim.gyroscope.measurement_range == pytest.approx(400 * math.pi / 180, rel=1e-14)
    adis = load_imu_errors('adis16448')
    assert adis.gyroscope.noise_density == pytest.approx(2 * 35 / 3600 / 180 * math.pi,
                                                         rel=1e-15)


def test_seed_option_replaces_the_file_seed():
    assert load_imu_errors('adis16448').seed == 0
    assert load_imu_errors('adis16448', seed=7).seed == 7
    with pytest.raises(ValueError, match='seed = -3 is not allowed'):
        load_imu_errors('adis16448', seed=-3)


def test_unknown_preset_and_unreadable_files_are_one_line(tmp_path):
    message = one_line_error(load_imu_errors, 'adis1644')
    assert message == ("imu = 'adis1644' is not allowed: no such file, and not a preset (one "
                       'of ideal, adis16448, stim300, tactical, consumer)')
    missing = str(tmp_path / 'nope.yaml')
    assert 'no such file' in one_line_error(load_imu_errors, missing)
    assert 'cannot be read: Is a directory' in one_line_error(load_imu_errors, str(tmp_path))
    binary = tmp_path / 'binary.yaml'
    binary.write_bytes(b'\xff\xfe\x00gyroscope')
    assert 'cannot be read' in one_line_error(load_imu_errors, str(binary))
    broken = write(tmp_path, 'gyroscope: {noise_density: [1, 2\n', 'broken.yaml')
    assert 'is not valid YAML' in one_line_error(load_imu_errors, str(broken))


# --- error files ---------------------------------------------------------------------------

def test_error_file_round_trips_through_yaml(tmp_path):
    config = ImuErrorConfig(seed=12, magnetic_field=(2e-5, 0.0, -4e-5), gyroscope=SensorTermConfig(
        noise_density=1e-3, bias=(1e-4, 0.0, -1e-4), scale_misalignment=(1e-3,) + (0.0,) * 8,
        resolution=1e-5, measurement_range=8.0, bias_stability=1e-5, bias_correlation_time=9.0),
        magnetometer=SensorTermConfig(noise_density=1e-8))
    path = write(tmp_path, yaml.safe_dump(config.to_mapping()))
    assert load_imu_errors(str(path)) == config


def test_error_file_in_plain_notation(tmp_path):
    path = write(tmp_path, """\
seed: 4
gyroscope:
  noise_density: 1e-3        # ROS reads this as a double; so do we
  random_walk: 2E-5
  bias: [1e-4, 0, -.5e-4]
accelerometer:
magnetometer: {resolution: 1e-8}
""")
    config = load_imu_errors(str(path))
    # The trap: YAML 1.1 (PyYAML safe_load) wants a dot and a signed exponent.
    plain = yaml.safe_load(path.read_text(encoding='utf-8'))['gyroscope']
    assert plain['noise_density'] == '1e-3' and plain['random_walk'] == '2E-5'
    assert config.seed == 4
    assert config.gyroscope.noise_density == 1e-3 and config.gyroscope.random_walk == 2e-5
    assert config.gyroscope.bias == (1e-4, 0.0, -0.5e-4)
    assert config.accelerometer.is_ideal and config.magnetometer.resolution == 1e-8


@pytest.mark.parametrize('text, expected', [
    ('gyroscope:\n  noise_densty: 1e-3\n', 'gyroscope.noise_densty is not a gyroscope key'),
    ('gyroscop:\n  noise_density: 1e-3\n',
     'gyroscop is not allowed: not a key of an error file'),
    ('seed: 2\ngyroscop:\n  noise_density: 1e-3\n', 'gyroscop is not a key of an IMU error'),
    ('seed: 1\nmagnetometer:\n  g_sensitivity: [0, 0, 0, 0, 0, 0, 0, 0, 0]\n',
     'magnetometer.g_sensitivity is not a magnetometer key'),
    ('gyroscope:\n  noise_density: -1.0\n', 'gyroscope.noise_density = -1.0 is not allowed: '
     'must be a finite number >= 0 (rad/s/√Hz)'),
    ('gyroscope:\n  scale_misalignment: [0, 0, 0, 0, 0, 0, 0, 0]\n',
     'gyroscope.scale_misalignment = [0, 0, 0, 0, 0, 0, 0, 0] is not allowed: must be a list '
     'of 9 finite numbers'),
    ('accelerometer:\n  resolution: 1.0\n  measurement_range: 0.5\n',
     'accelerometer.resolution = 1.0 is not allowed: must be <= accelerometer.measurement_range'),
    ('gyroscope:\n  noise_density: "1e-3"\n', "gyroscope.noise_density = '1e-3' is not allowed"),
    ('gyroscope:\n  noise_density: .inf\n', 'gyroscope.noise_density = inf is not allowed'),
    ('gyroscope:\n  noise_density: 1e-3\n  noise_density: 2e-3\n',
     "duplicate key 'noise_density'"),
    ('seed: yes\n', 'seed = True is not allowed'),
    ('gyroscope: 3\n', 'gyroscope = 3 is not allowed: must be a mapping'),
    ('- 1\n- 2\n', 'not an IMU description: not a mapping of keys'),
    ('whatever: 1\n', 'whatever is not allowed: not a key of an error file'),
])
def test_bad_error_files_name_the_file_and_the_key(tmp_path, text, expected):
    path = write(tmp_path, text)
    message = one_line_error(load_imu_errors, str(path))
    assert message.startswith(f"imu = '{path}'")
    assert expected in message


# --- Kalibr --------------------------------------------------------------------------------

def test_kalibr_file_is_accepted_as_it_is(tmp_path):
    config = load_imu_errors(str(write(tmp_path, KALIBR_FILE)))
    assert config.gyroscope == SensorTermConfig(noise_density=1.87e-4, random_walk=2.66e-5)
    assert config.accelerometer == SensorTermConfig(noise_density=1.86e-3, random_walk=4.33e-4)
    assert config.magnetometer.is_ideal and config.seed == 0


def test_kalibr_random_walk_is_a_pure_random_walk_and_rotors_keys_are_rotors(tmp_path):
    kalibr = load_imu_errors(str(write(tmp_path, KALIBR_FILE)))
    assert kalibr.gyroscope.random_walk == 2.66e-5  # K, not a Gauss–Markov driving density
    assert kalibr.gyroscope.bias_stability == 0.0
    # rotors' xacro spelling of the same keys plus its correlation time and turn-on bias: the
    # random walk is then the driving density q of rotors' Gauss–Markov bias from zero.
    rotors = load_imu_errors(str(write(tmp_path, """\
gyroscope_noise_density: 3.39e-4
gyroscope_random_walk: 3.88e-5
gyroscope_bias_correlation_time: 1000.0
gyroscope_turn_on_bias_sigma: 8.7e-3
accelerometer_noise_density: 4.0e-3
accelerometer_random_walk: 6.0e-3
accelerometer_bias_correlation_time: 300.0
accelerometer_turn_on_bias_sigma: 0.196
""", 'rotors.yaml')))
    assert rotors.gyroscope.random_walk == 0.0
    assert rotors.gyroscope.bias_stability == 3.88e-5 * math.sqrt(1000.0 / 2.0)
    assert rotors.gyroscope.bias_correlation_time == 1000.0
    assert rotors.gyroscope.gauss_markov_start == 'zero'
    assert rotors.gyroscope.turn_on_bias_sigma == 8.7e-3
    assert rotors.accelerometer.turn_on_bias_sigma == 0.196


@pytest.mark.parametrize('text, expected', [
    (KALIBR_FILE.replace('1.86e-03', '"1.86e-03"'),
     "accelerometer_noise_density = '1.86e-03' is not allowed: must be a finite number >= 0 "
     '(m/s²/√Hz)'),
    (KALIBR_FILE.replace('2.66e-05', 'fast'), "gyroscope_random_walk = 'fast' is not allowed"),
    (KALIBR_FILE.replace('1.87e-04', '-1.87e-04'), 'gyroscope_noise_density = -0.000187 is not '
     'allowed'),
    (KALIBR_FILE.replace('update_rate:                 200.0', 'update_rate: 0'),
     'update_rate = 0 is not allowed: must be a finite number > 0 (Hz)'),
    (KALIBR_FILE + 'gyroscope_noise_densty: 1e-4\n',
     'gyroscope_noise_densty is not allowed: not a Kalibr imu.yaml key'),
])
def test_bad_kalibr_files_name_the_flat_key(tmp_path, text, expected):
    message = one_line_error(load_imu_errors, str(write(tmp_path, text)))
    assert expected in message, message


# --- the YAML rule, against ROS itself -----------------------------------------------------

LITERALS = ['1e-3', '1E3', '.5', '5.', '-1.5e+3', '3.88e-05', '1', '+1', '-0', '010', '0x1F',
            '08', '1_000', 'yes', 'No', 'on', 'OFF', 'y', 'n', 'True', 'false', '.inf',
            '-.Inf', '.nan', 'inf', 'nan', 'Infinity', '1:30', '0o17', '1e400', '1e-400',
            '1e-310', '2.2250738585072014e-308', '-0.0', '0x1p3', '99999999999999999999',
            '9223372036854775808', '-9223372036854775808', '~', 'null', 'abc', '"1e-3"', "'2'",
            '.e3', 'e3']


def same(a, b) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a)
                                                     == math.copysign(1, b))
    return a == b


@pytest.fixture(scope='module')
def ros_values(tmp_path_factory):
    """Read the same literals with ROS 2 (rcl_yaml_param_parser through rclpy)."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.node import Node

    path = tmp_path_factory.mktemp('ros_yaml') / 'params.yaml'
    path.write_text('/**:\n  ros__parameters:\n' + ''.join(
        f'    p{i}: {literal}\n' for i, literal in enumerate(LITERALS)), encoding='utf-8')
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    try:
        node = Node('yaml_probe', context=context,
                    automatically_declare_parameters_from_overrides=True)
        values = [node.get_parameter(f'p{i}').value for i in range(len(LITERALS))]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return values


def test_scalars_are_typed_as_ros_types_them(ros_values):
    disagree = [(literal, parse_yaml(f'p: {literal}\n', 'test')['p'], ros)
                for literal, ros in zip(LITERALS, ros_values)
                if not same(parse_yaml(f'p: {literal}\n', 'test')['p'], ros)]
    assert not disagree
    assert yaml.safe_load('p: 1e-3')['p'] == '1e-3'  # what a plain safe_load would give


def test_keys_stay_names_and_empty_values_are_null():
    document = parse_yaml('y: 1\nn: {}\nempty:\n', 'test')
    assert document == {'y': 1, 'n': {}, 'empty': None}
    assert ros_scalar('0x10') == 16 and ros_scalar('1e-3') == 1e-3


# --- flat parameters ------------------------------------------------------------------------

def test_flat_parameter_list():
    entries = imu_parameters()
    names = [entry.name for entry in entries]
    assert len(names) == len(set(names)) == 2 + 16 + 15 + 14
    table = {entry.name: entry for entry in entries}
    assert tuple(table['gyroscope.noise_density']) == (
        'gyroscope.noise_density', 0.0, 'gyroscope: white noise density N, rad/s/√Hz; one '
        'value or 3 (per axis)', 0.0, None, (3,), ())
    assert table['gyroscope.non_orthogonality_sigma'].lengths == (6,)
    assert table['accelerometer.gauss_markov_start'].choices == ('stationary', 'zero',
                                                                 'turn_on')
    assert 'magnetometer.round_each_sample' not in table  # it always rounds
    assert table['gyroscope.scale_misalignment'].default == [0.0] * 9
    assert table['accelerometer.rate_ramp'].low is None  # a ramp may be negative
    assert 'accelerometer.g_sensitivity' not in table
    assert table['seed'].default == 0 and table['magnetic_field'].default == list(
        ImuErrorConfig().magnetic_field)
    defaults = {entry.name: entry.default for entry in entries}
    assert config_from_parameters(defaults) == ImuErrorConfig()


def test_flat_parameters_build_the_config_and_round_trip():
    config = config_from_parameters({'seed': 5, 'gyroscope.noise_density': 1e-3,
                                     'gyroscope.bias': np.array([1e-4, 0.0, 0.0]).tolist(),
                                     'magnetometer.resolution': 1e-8})
    assert config.seed == 5 and config.gyroscope.noise_density == 1e-3
    assert config.gyroscope.bias == (1e-4, 0.0, 0.0) and config.magnetometer.resolution == 1e-8
    for name in PRESETS:
        preset = load_imu_errors(name)
        assert config_from_parameters(parameters_from_config(preset)) == preset, name
    base = load_imu_errors('stim300')
    override = config_from_parameters({'gyroscope.noise_density': 0.0}, base=base)
    assert override.gyroscope.noise_density == 0.0
    assert override.gyroscope.random_walk == base.gyroscope.random_walk


def test_bad_flat_parameters_are_named():
    assert 'gyroscope.noise_densty is not an IMU error parameter' in one_line_error(
        config_from_parameters, {'gyroscope.noise_densty': 1.0})
    assert 'accelerometer.resolution = -1.0 is not allowed' in one_line_error(
        config_from_parameters, {'accelerometer.resolution': -1.0})
    assert 'gyroscope.bias = [1.0, 2.0] is not allowed' in one_line_error(
        config_from_parameters, {'gyroscope.bias': [1.0, 2.0]})


def test_error_file_reader_is_the_loader_of_the_presets():
    preset = SOURCE_CONFIG_DIR / 'imu' / 'consumer.yaml'
    assert load_error_file(preset) == load_imu_errors('consumer')

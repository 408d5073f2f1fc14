"""
The IMU error model wired through the emulator, the offline chain, bags and the commands.

Same seed, same bags from ``qref record`` and from the live nodes;
another seed, other bags; every term zero equals the ideal sensor byte for byte; ``--reproduce``
gives identical messages; the message covariance equals N²/Δt; bad input is one line naming
the key, exit 2, before any work. Comparisons are of bytes (the same computation in every
path); the only tolerances are statistical (``qref allan``'s fit, said where used).
"""
from __future__ import annotations

import json
from pathlib import Path
import signal
from typing import Dict, List

import numpy as np
import pytest
from qref_ros.bag import iter_messages
from qref_ros.bag.description import bag_description, description_text
from qref_ros.cli import main as cli
from qref_ros.core import experiment
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.models import make_model
from qref_ros.imu import chain as chain_module
from qref_ros.imu.chain import GyroErrorChain
from qref_ros.imu.files import load_imu_errors, parameters_from_config
from qref_ros.imu.sensor_errors import ImuErrorConfig, SensorTermConfig
from qref_ros.runs.record import record_bag
from qref_ros.stream import cdr
from qref_ros.stream.processors import EmulatorCore
from support import FIG3
from support.bags import bag_stamps
from support.nodes import run_qref

PARAMS = {k: v for k, v in FIG3.items() if k != 'model'}
START = 1_700_000_000_000_000_000
EVERY_GYRO_TERM = SensorTermConfig(
    noise_density=3e-4, random_walk=4e-5, bias_stability=1e-4, bias_correlation_time=50.0,
    turn_on_bias_sigma=1e-3, bias=(1e-4, 0.0, -1e-4), rate_ramp=1e-6,
    scale_misalignment=(1e-3, 2e-4, 0.0, 0.0, -1e-3, 1e-4, 0.0, 0.0, 5e-4),
    g_sensitivity=(1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e-6), measurement_range=5.0,
    resolution=1e-6)
FULL = ImuErrorConfig(
    seed=11, gyroscope=EVERY_GYRO_TERM,
    accelerometer=SensorTermConfig(noise_density=4e-3, random_walk=6e-3, bias_stability=1e-3,
                                   bias_correlation_time=30.0, resolution=1e-3),
    magnetometer=SensorTermConfig(noise_density=2e-8, bias=(1e-7, 0.0, 0.0), resolution=1e-9))
SENSOR_TOPICS = ('/imu/data_raw', '/imu/delta_angle', '/truth/orientation')
PER_TACT = SENSOR_TOPICS + ('/attitude/orientation', '/imu/data', '/drift/error')


def _model():
    return make_model('precession', **PARAMS)


def _messages(bag: Path, topics=None) -> Dict[str, List[bytes]]:
    out: Dict[str, List[bytes]] = {}
    for topic, _, _, data in iter_messages(bag, topics):
        out.setdefault(topic, []).append(data)
    return out


def _batches(config, sizes, steps=600):
    core = EmulatorCore(_model(), 0.01, steps * 0.01, start_ns=START, imu_errors=config)
    out = {'imu': [], 'delta': [], 'truth': [], 'mag': []}
    first = 1
    for size in sizes:
        batch = core.batch(first, size)
        for key in out:
            out[key] += getattr(batch, key)
        first += len(batch.imu)
    return out


def test_same_seed_same_bytes_whatever_the_batches_another_seed_other_bytes():
    live_like = _batches(FULL, [50] * 12)  # the live emulator's 50-tact batches
    record_like = _batches(FULL, [137, 1, 4096])  # record's pieces, clipped at the end
    assert live_like == record_like
    other = _batches(ImuErrorConfig(**{**FULL.__dict__, 'seed': 12}), [600])
    for key in ('imu', 'delta', 'mag'):
        assert all(a != b for a, b in zip(other[key], live_like[key])), key
    assert other['truth'] == live_like['truth']  # the truth stays exact


def test_every_term_zero_is_the_ideal_sensor_byte_for_byte():
    ideal = _batches(None, [600])
    for config in (load_imu_errors('ideal'), ImuErrorConfig(seed=5)):
        assert _batches(config, [250, 350]) == ideal


def test_batches_must_follow_one_another_with_errors():
    core = EmulatorCore(_model(), 0.01, 10.0, start_ns=START, imu_errors=FULL)
    core.batch(1, 10)
    with pytest.raises(ValueError, match='first = 20 is not allowed.*tact 11'):
        core.batch(20, 10)


def test_message_covariances_are_the_per_sample_variances():
    """N²/Δt (+ r²/6 with carried quantisation, r²/12 rounded): the same expression."""
    dt = 0.01
    white = ImuErrorConfig(gyroscope=SensorTermConfig(noise_density=3e-4),
                           accelerometer=SensorTermConfig(noise_density=4e-3),
                           magnetometer=SensorTermConfig(noise_density=2e-8))
    batch = EmulatorCore(_model(), dt, 1.0, start_ns=START, imu_errors=white).batch(1, 5)
    imu = cdr.MESSAGES['sensor_msgs/msg/Imu']
    _, rows = cdr.decode(batch.imu, 'sensor_msgs/msg/Imu')
    diagonal = [0, 4, 8]
    for field, density in (('angular_velocity_covariance', 3e-4),
                           ('linear_acceleration_covariance', 4e-3)):
        cov = rows[:, imu[field]]
        assert np.all(cov[:, diagonal] == density ** 2 / dt), field
        assert np.all(np.delete(cov, diagonal, axis=1) == 0.0)
    _, mag = cdr.decode(batch.mag, 'sensor_msgs/msg/MagneticField')
    assert np.all(mag[:, 3:][:, diagonal] == (2e-8) ** 2 / dt)
    assert np.all(rows[:, imu['orientation_covariance']][:, 0] == -1.0)  # REP-145
    ideal = EmulatorCore(_model(), dt, 1.0, start_ns=START).batch(1, 5)
    _, rows = cdr.decode(ideal.imu, 'sensor_msgs/msg/Imu')
    assert np.all(rows[:, imu['angular_velocity_covariance']] == 0.0)
    quantised = ImuErrorConfig(gyroscope=SensorTermConfig(noise_density=3e-4, resolution=1e-3))
    core = EmulatorCore(_model(), dt, 1.0, start_ns=START, imu_errors=quantised)
    assert core.rate_covariance[0] == (3e-4) ** 2 / dt + (1e-3) ** 2 / 6.0


def test_the_magnetometer_reads_the_reference_field_in_the_body():
    core = EmulatorCore(_model(), 0.01, 1.0, start_ns=START)
    batch = core.batch(1, 100)
    stamps, rows = cdr.decode(batch.mag, 'sensor_msgs/msg/MagneticField')
    assert np.array_equal(stamps, batch.tacts.stamp_ns)
    assert {cdr.frame_id(m) for m in batch.mag} == {'imu_link'}
    # Rotated back with the exact truth it is the reference field, to rounding (|B| ~ 5e-5 T,
    # a few ulps of two rotations).
    from qref_ros.core import quaternion as quat
    back = quat.rotate(batch.tacts.truth, rows[:, :3])
    np.testing.assert_allclose(back, np.tile(core.field, (100, 1)), rtol=0, atol=1e-18)


def test_offline_chain_with_errors_prunes_its_second_pass_to_the_same_bits(monkeypatch):
    model = _model()
    config = ImuErrorConfig(seed=3, gyroscope=EVERY_GYRO_TERM)
    one_pass = experiment.run_experiment(model, 'two_sample', 0.01, 600.0,
                                         gyro_errors=GyroErrorChain(config), chunk_steps=1000)
    assert one_pass.passes == 1
    monkeypatch.setattr(experiment, 'STORED_UPDATES_LIMIT', 2000)
    monkeypatch.setattr(chain_module, 'SEGMENTS_LIMIT', 7)  # segments of several chunks
    pruned = experiment.run_experiment(model, 'two_sample', 0.01, 600.0,
                                       gyro_errors=GyroErrorChain(config), chunk_steps=1000)
    assert pruned.passes == 2
    assert pruned.summary == one_pass.summary
    ideal = experiment.run_experiment(model, 'two_sample', 0.01, 600.0)
    zero = experiment.run_experiment(model, 'two_sample', 0.01, 600.0,
                                     gyro_errors=GyroErrorChain(load_imu_errors('ideal')))
    assert zero.summary == ideal.summary
    assert one_pass.summary.drift_rate_deg_h > 1e3 * ideal.summary.drift_rate_deg_h


def test_offline_chain_integrates_the_emulators_gyro_bytes():
    """Numpy sampling path (the emulator's increments) against integrating those bytes."""
    model, dt, steps = _model(), 0.01, 3000
    config = ImuErrorConfig(seed=3, gyroscope=EVERY_GYRO_TERM)
    chain = experiment.run_experiment(model, 'third_order', dt, steps * dt,
                                      gyro_errors=GyroErrorChain(config),
                                      compiled=False, series_points=steps)
    core = EmulatorCore(model, dt, steps * dt, start_ns=START, imu_errors=config)
    batch = core.batch(1, steps)
    alg = make_algorithm('third_order')
    estimate = alg.integrate(batch.increment, model.quaternion(0.0))
    from qref_ros.core import _kernels  # the chain's own error formula (its numpy twin
    errors = np.empty((steps, 3))  # agrees to rounding only: core/test_twins.py)
    _kernels.error_vectors(estimate, np.ascontiguousarray(batch.tacts.truth), 0, errors)
    assert np.array_equal(chain.error, errors)


def test_recorder_describes_the_bag_and_reproduce_gives_the_same_messages(tmp_path):
    source = tmp_path / 'noisy'
    code = cli.main(['record', '--bag', str(source), '--dt', '0.01', '--duration', '3',
                     '--imu', 'adis16448', '--seed', '7', '--mag', '--start-time',
                     '1700000000.5', '--quiet'])
    assert code == 0
    description = bag_description(source)
    assert description.start_ns == 1_700_000_000_500_000_000
    assert description.imu_errors == load_imu_errors('adis16448', seed=7).to_mapping()
    assert description.algorithm == 'third_order' and 'qref record' in description.command_line
    (source / 'metadata.yaml').rename(tmp_path / 'kept.yaml')  # the MCAP record alone
    assert description_text(source) == description.to_json()
    (tmp_path / 'kept.yaml').rename(source / 'metadata.yaml')
    copy = tmp_path / 'copy'
    assert cli.main(['record', '--reproduce', str(source), '--bag', str(copy), '--quiet']) == 0
    original, again = _messages(source), _messages(copy)
    assert set(original) == set(again) and '/imu/mag' in original
    assert original == again
    other = tmp_path / 'other_algorithm'  # the evaluation side may change, the streams not
    assert cli.main(['record', '--reproduce', str(source), '--bag', str(other),
                     '--algorithm', 'two_sample', '--quiet']) == 0
    evaluated = _messages(other)
    for topic in SENSOR_TOPICS + ('/imu/mag',):
        assert evaluated[topic] == original[topic], topic
    assert evaluated['/attitude/orientation'] != original['/attitude/orientation']
    assert cli.main(['record', '--reproduce', str(source), '--bag', str(tmp_path / 'x'),
                     '--dt', '0.1', '--quiet']) == 2
    ideal = tmp_path / 'ideal'
    assert cli.main(['record', '--bag', str(ideal), '--dt', '0.01', '--duration', '3',
                     '--start-time', '1700000000.5', '--quiet']) == 0
    plain = _messages(ideal)
    assert plain['/truth/orientation'] == original['/truth/orientation']
    assert plain['/imu/delta_angle'] != original['/imu/delta_angle']
    assert bag_description(ideal).imu_errors is None


def test_bag_info_shows_the_description(tmp_path, capsys):
    bag = tmp_path / 'bag'
    record_bag(bag, _model(), make_algorithm('third_order'), 0.01, 1.0, start_ns=START,
               imu_errors=FULL)
    capsys.readouterr()
    assert cli.main(['bag-info', str(bag), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['description']['imu_errors']['seed'] == 11
    assert cli.main(['bag-info', str(bag)]) == 0
    out = capsys.readouterr().out
    assert 'IMU errors        seed 11: gyroscope.bias = [0.0001, 0.0, -0.0001]' in out
    assert 'gyroscope.noise_density = 0.0003;' in out


def test_eval_shows_the_ideal_drift_beside_the_noisy_one(capsys):
    args = ['eval', '--dt', '0.01', '--duration', '100', '--quiet', '--json']
    assert cli.main(args) == 0
    ideal = json.loads(capsys.readouterr().out)
    assert cli.main(args + ['--imu', 'adis16448', '--seed', '2']) == 0
    noisy = json.loads(capsys.readouterr().out)
    assert noisy['ideal']['drift_rate_rad_s'] == ideal['drift_rate_rad_s']
    assert noisy['imu_errors']['seed'] == 2 and 'imu_errors' not in ideal
    sensor = np.subtract(noisy['drift_rate_rad_s'], ideal['drift_rate_rad_s'])
    assert noisy['sensor_drift_rate_rad_s'] == sensor.tolist()


def test_allan_of_a_bag_equals_allan_of_the_offline_run(tmp_path, capsys):
    """The same seed gives the same error series, from a bag or offline: equal curves."""
    bag = tmp_path / 'bag'
    assert cli.main(['record', '--bag', str(bag), '--dt', '0.01', '--duration', '200',
                     '--imu', 'stim300', '--seed', '4', '--quiet']) == 0
    capsys.readouterr()
    assert cli.main(['allan', str(bag), '--json', '--out', str(tmp_path / 'plots')]) == 0
    from_bag = json.loads(capsys.readouterr().out)
    assert cli.main(['allan', '--imu', 'stim300', '--seed', '4', '--dt', '0.01', '--duration',
                     '200', '--json', '--no-plot']) == 0
    offline = json.loads(capsys.readouterr().out)
    for sensor in ('gyroscope', 'accelerometer'):
        assert from_bag['sensors'][sensor]['adev'] == offline['sensors'][sensor]['adev']
        assert Path(from_bag['sensors'][sensor]['plot']).stat().st_size > 10_000
    # 2·10⁴ samples: σ(τ = 1 s) rests on ~2·10⁴ overlapping differences of 100 samples, about
    # 200 independent clusters, so the fitted N is within 3/√(2·200) ≈ 15 % (3σ) of the file's.
    row = next(r for r in offline['sensors']['gyroscope']['table']
               if r['term'] == 'noise_density')
    assert np.allclose(row['fitted'], row['configured'], rtol=0.15)
    assert cli.main(['allan', str(bag), '--imu', 'ideal']) == 2


BAD_GYRO = {
    'negative': 'gyroscope:\n  noise_density: -1.0e-4\n',
    'matrix8': 'gyroscope:\n  scale_misalignment: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n',
    'kalibr_text': 'gyroscope_noise_density: abc\ngyroscope_random_walk: 1.0e-5\n',
    'resolution': 'accelerometer:\n  measurement_range: 1.0\n  resolution: 2.0\n',
}
# (file or preset, words of the one error line: the key, the value, what is allowed)
IMU_CASES = [
    ('{negative}', ['gyroscope.noise_density', '-0.0001', '>= 0']),
    ('{matrix8}', ['gyroscope.scale_misalignment', 'list of 9']),
    ('{kalibr_text}', ['gyroscope_noise_density', "'abc'", 'finite number']),
    ('{resolution}', ['accelerometer.resolution', '2.0', 'accelerometer.measurement_range']),
    ('gyro9000', ["imu = 'gyro9000'", 'not a preset', 'adis16448']),
]


@pytest.fixture
def imu_files(tmp_path) -> Dict[str, str]:
    """Error files with one bad value each."""
    paths = {}
    for name, text in BAD_GYRO.items():
        path = tmp_path / f'{name}.yaml'
        path.write_text(text)
        paths[name] = str(path)
    return paths


@pytest.mark.parametrize('command', ['eval', 'record', 'run'])
@pytest.mark.parametrize('source, words', IMU_CASES, ids=[c[0] for c in IMU_CASES])
def test_bad_imu_input_is_one_line_exit_2_before_any_work(capsys, tmp_path, imu_files,
                                                          command, source, words):
    bag = tmp_path / 'bag'
    argv = [command, '--imu', source.format(**imu_files)]
    argv += ['--bag', str(bag)] if command != 'eval' else []
    assert cli.main(argv + ['--quiet']) == 2
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f'qref {command}: error: '), err
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert not bag.exists() and out == ''


def test_seed_without_imu_and_a_bad_seed_are_refused(capsys):
    assert cli.main(['eval', '--seed', '3', '--quiet']) == 2
    assert 'seed = 3 is not allowed: needs --imu' in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        cli.main(['record', '--bag', 'x', '--imu', 'ideal', '--seed', '-1'])
    assert stop.value.code == 2
    assert "argument --seed: '-1' is not allowed" in capsys.readouterr().err


@pytest.mark.ros
def test_live_run_with_errors_equals_record_and_its_nodes_take_the_nested_parameters(
        graph, tmp_path):
    """
    Fast-mode ``qref run --imu --seed`` against ``qref record`` from its start stamp.

    The run's preset, stim300, has values per axis (lists as node parameters). Then the nodes
    themselves with the nested parameters of a preset of one value per term (what ``qref run``
    passes) and imu/mag recorded: the same bytes as ``qref record --mag``; a bad nested value
    exits 2.
    """
    domain, probe, start = graph
    dt, duration = 0.01, 2.0
    live = tmp_path / 'live'
    run = run_qref(['run', '--dt', repr(dt), '--duration', repr(duration), '--clock', 'fast',
                    '--imu', 'stim300', '--seed', '9', '--bag', str(live), '--quiet'], domain)
    assert run.returncode == 0, run.stderr
    first = bag_stamps(live, '/truth/orientation')[0]
    stamp = f'{first // 10 ** 9}.{first % 10 ** 9:09d}'
    offline = tmp_path / 'offline'
    rec = run_qref(['record', '--dt', repr(dt), '--duration', repr(duration), '--imu',
                    'stim300', '--seed', '9', '--mag', '--bag', str(offline), '--start-time',
                    stamp, '--quiet'], domain)
    assert rec.returncode == 0, rec.stderr
    recorded = _messages(offline)
    live_messages = _messages(live)
    for topic in PER_TACT:
        ordered = sorted(zip(bag_stamps(live, topic), live_messages[topic]))
        assert [m for _, m in ordered] == recorded[topic], topic
    other = tmp_path / 'other_seed'
    assert run_qref(['record', '--dt', repr(dt), '--duration', repr(duration), '--imu',
                     'stim300', '--seed', '10', '--bag', str(other), '--start-time', stamp,
                     '--quiet'], domain).returncode == 0
    assert _messages(other)['/imu/data_raw'] != recorded['/imu/data_raw']

    nodes, fixed = tmp_path / 'nodes', '1700000000.5'  # exact as a double, unlike `stamp`
    offline = tmp_path / 'offline_fixed'
    assert run_qref(['record', '--dt', repr(dt), '--duration', repr(duration), '--imu',
                     'adis16448', '--seed', '9', '--mag', '--bag', str(offline), '--start-time',
                     fixed, '--quiet'], domain).returncode == 0
    recorded = _messages(offline)
    topics = ['imu/data_raw', 'imu/delta_angle', 'truth/orientation', 'attitude/orientation',
              'imu/data', 'drift/error', 'drift/status', 'imu/mag']
    ev = start('drift_evaluator', {'bag': str(nodes), 'bag_topics': topics})
    it = start('attitude_integrator', {})
    probe.wait_for(lambda: probe.number('drift_evaluator', 'publishers attitude/orientation')
                   >= 1, what='evaluator matched', nodes=[ev, it])
    params = parameters_from_config(load_imu_errors('adis16448', seed=9))
    emu = start('gyro_emulator', {**FIG3, 'clock': 'fast', 'dt': dt, 'duration': duration,
                                  'start_time': float(fixed), 'start_on': 'min_subscribers',
                                  'min_subscribers': [1, 2, 2],
                                  'flow_control_topic': 'drift/error', **params})
    assert emu.wait(timeout=60) == 0, emu.output()
    steps = round(duration / dt)
    probe.wait_for(lambda: all(probe.recorded(t) >= steps for t in PER_TACT
                               + ('/imu/mag',)), what='all recorded', nodes=[ev])
    ev.signal(signal.SIGINT)
    it.signal(signal.SIGINT)
    assert ev.wait() == 0 and it.wait() == 0
    from_nodes = _messages(nodes)
    for topic in PER_TACT + ('/imu/mag',):
        ordered = sorted(zip(bag_stamps(nodes, topic), from_nodes[topic]))
        assert [m for _, m in ordered] == recorded[topic], topic

    bad = start('gyro_emulator', {'gyroscope.scale_misalignment': [0.0] * 8})
    assert bad.wait() == 2
    lines = [line for line in bad.output().splitlines() if 'error' in line]
    assert len(lines) == 1 and 'gyroscope.scale_misalignment' in lines[0], bad.output()
    assert 'list of 9' in lines[0] and 'Traceback' not in bad.output()
    two = start('gyro_emulator', {'gyroscope.noise_density': [1e-4, 2e-4]})
    assert two.wait() == 2
    assert 'or a list of 3 such values' in two.output() and 'Traceback' not in two.output()
    preset = start('gyro_emulator', {'imu_errors': 'gyro9000'})
    assert preset.wait() == 2
    assert "imu_errors = 'gyro9000' is not allowed" in preset.output()

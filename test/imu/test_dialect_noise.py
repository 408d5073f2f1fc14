"""
The noise a file states, in its own meaning, is the noise the emulator makes: Allan checks.

For a file of each dialect (and the Kalibr file ``qref imu show --as kalibr`` makes of it),
``qref allan --imu FILE`` runs the error model offline on a near-static body (coning of
half-angle 1e-6 rad, so scale factors and g-sensitivity add nothing that varies) and fits
N and K per axis; N must be within 5 % and K within 15 % of the values the file states, read
by the test in the dialect's own units and meaning (Gazebo's stddev/√update_rate, rotors'
and Gazebo's driving density as K, ...). Where the file's bias is a Gauss–Markov process, K
is its random walk for τ ≪ T_c, so the fit takes τ ≤ T_c/10 only.

The durations are chosen so that each tolerance is at least the fit's mean bias plus three of
its standard deviations, both measured over 30 seeds with these durations and Δt
(benchmarks/dialect_noise.py; the largest, N: 3.4 %, K: 12.4 %; docs/performance.md). One
``qref record --imu FILE`` bag is read back through the bag reader.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Dict, Optional, Tuple

import numpy as np
import pytest
from qref_ros.cli.main import main
from qref_ros.config import parse_yaml
from qref_ros.imu.allan import fit_noise_terms
from qref_ros.imu.dialects import read_description

FILES = Path(__file__).resolve().parent / 'files'
DEG = math.pi / 180.0
N_TOLERANCE, K_TOLERANCE = 0.05, 0.15
STATIC = ['--model', 'coning', '--half-angle', '1e-6']
Stated = Tuple[np.ndarray, Optional[np.ndarray], Optional[float]]
"""N per axis, K per axis (None: the file states no K), the Gauss–Markov T_c to stay under."""


def axes(*values: float) -> np.ndarray:
    return np.array(values if len(values) == 3 else values * 3, dtype=float)


def gm_walk(sigma: np.ndarray, correlation: float) -> np.ndarray:
    """K of a Gauss–Markov bias for τ ≪ T_c: σ·√(2/T_c)."""
    return sigma * math.sqrt(2.0 / correlation)


STATED: Dict[str, Dict[str, Stated]] = {
    'kalibr_imu.yaml': {'gyroscope': (axes(1.9e-4), axes(2.8e-5), None),
                        'accelerometer': (axes(2.2e-3), axes(3.5e-3), None)},
    'kalibr_imucam_results.yaml': {'gyroscope': (axes(1.8e-4), axes(2.6e-5), None),
                                   'accelerometer': (axes(2.1e-3), axes(3.2e-3), None)},
    'openvins_kalibr_imu_chain.yaml': {'gyroscope': (axes(1.8e-4), axes(2.4e-5), None),
                                       'accelerometer': (axes(2.1e-3), axes(3.1e-3), None)},
    'euroc_sensor.yaml': {'gyroscope': (axes(1.7e-4), axes(2.0e-5), None),
                          'accelerometer': (axes(2.0e-3), axes(3.0e-3), None)},
    # Gazebo: stddev per sample at update_rate 250 Hz; the dynamic bias' driving density is K.
    'gazebo_imu.sdf': {
        'gyroscope': (axes(0.0031, 0.0031, 0.0046) / math.sqrt(250.0),
                      axes(4e-4, 4e-4, 6e-4), 3600.0),
        'accelerometer': (axes(0.032, 0.032, 0.041) / math.sqrt(250.0),
                          axes(0.004, 0.004, 0.005), 3600.0)},
    'gazebo_imu.urdf': {'gyroscope': (axes(2e-4) / 10.0, None, None),
                        'accelerometer': (axes(1.7e-2) / 10.0, None, None)},
    # rotors: *RandomWalk drives its Gauss–Markov bias.
    'rotors_imu.sdf': {'gyroscope': (axes(0.0003394), axes(3.8785e-05), 1000.0),
                       'accelerometer': (axes(0.004), axes(0.006), 300.0)},
    # IMU-Simulator: N, K as they are (its B adds σ_B·√(2/T) to K², under 0.2 % here).
    'rwth_imu_simulator.yaml': {
        'gyroscope': (axes(0.00021, 0.00023, 0.00019), axes(3.2e-05, 3.6e-05, 2.9e-05), None),
        'accelerometer': (axes(0.0021, 0.0022, 0.0026), axes(0.0031, 0.0029, 0.0035), None)},
    # gnss-ins-sim: °/√h and m/s/√h; its bias instability is a Gauss–Markov σ (T 3000 s).
    'gnss_ins_sim_imu_err.py': {
        'gyroscope': (axes(0.25, 0.25, 0.30) * DEG / 60.0,
                      gm_walk(axes(30.0, 30.0, 36.0) * DEG / 3600.0, 3000.0), 3000.0),
        'accelerometer': (axes(0.03119, 0.03009, 0.04779) / 60.0,
                          gm_walk(axes(4.29e-3, 5.72e-3, 8.02e-3), 3000.0), 3000.0)},
}
RUNS = {'gazebo_imu.sdf': (0.05, 20000.0), 'gazebo_imu.urdf': (0.1, 2000.0),
        'gnss_ins_sim_imu_err.py': (0.2, 80000.0)}
"""Δt and duration of each run (default 0.1 s, 50000 s)."""


def qref(*argv: str) -> Tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    return code, out.getvalue()


def allan(source: str, dt: float, duration: float) -> dict:
    code, text = qref('allan', *source.split(), *STATIC, '--dt', repr(dt), '--duration',
                      repr(duration), '--seed', '3', '--json', '--no-plot')
    assert code == 0
    return json.loads(text)


def fitted(entry: dict, below: Optional[float]) -> Tuple[np.ndarray, np.ndarray]:
    """N and K per axis of qref allan's curve, refitted on τ < ``below`` when given."""
    if below is None:
        fit = entry['fit']
        return np.array(fit['noise_density']['value']), np.array(fit['random_walk']['value'])
    tau, adev = np.array(entry['tau']), np.array(entry['adev']).T
    keep = tau <= below
    terms = fit_noise_terms(tau[keep], adev[keep], entry['samples'] * entry['dt'] / tau[keep])
    return terms.noise_density, terms.random_walk


def check(report: dict, stated: Dict[str, Stated]) -> None:
    for sensor, (n, k, correlation) in stated.items():
        entry = report['sensors'][sensor]
        n_fit, k_fit = fitted(entry, None if correlation is None else correlation / 10.0)
        assert np.all(np.abs(n_fit / n - 1.0) < N_TOLERANCE), (sensor, n_fit, n)
        if k is not None:
            assert np.all(np.abs(k_fit / k - 1.0) < K_TOLERANCE), (sensor, k_fit, k)


@pytest.mark.parametrize('name', sorted(STATED))
def test_the_emulator_makes_the_noise_the_file_states(name):
    dt, duration = RUNS.get(name, (0.1, 50000.0))
    check(allan(f'--imu {FILES / name}', dt, duration), STATED[name])


@pytest.mark.parametrize('name', ['gazebo_imu.sdf', 'rotors_imu.sdf', 'rwth_imu_simulator.yaml',
                                  'gnss_ins_sim_imu_err.py'])
def test_its_kalibr_file_states_the_same_noise(tmp_path, name):
    """
    Check the Kalibr file of a Gauss–Markov or per-axis source.

    The noise it states is the source's (its random walk the Gauss–Markov bias' for τ ≪ T_c,
    one value: the largest), and the emulator makes that noise.
    """
    code, text = qref('imu', 'show', str(FILES / name), '--as', 'kalibr', '--rate', '200')
    assert code == 0
    path = tmp_path / 'imu.yaml'
    path.write_text(text, encoding='utf-8')
    document = parse_yaml(text, 'kalibr')
    stated = {}
    for sensor, (n, k, _) in STATED[name].items():
        written_n = document[f'{sensor}_noise_density']
        written_k = document[f'{sensor}_random_walk']
        assert written_n == pytest.approx(max(n), rel=1e-14)
        # IMU-Simulator's B adds σ_B·√(2/T) to K in quadrature: 0.2 % at most here.
        assert written_k == pytest.approx(max(k), rel=0.002)
        stated[sensor] = (axes(written_n), axes(written_k), None)
    assert read_description(path).dialect == 'kalibr'
    dt, duration = RUNS.get(name, (0.1, 50000.0))
    check(allan(f'--imu {path}', dt, duration), stated)


def test_a_recorded_bag_carries_the_files_noise(tmp_path):
    name = 'gazebo_imu.urdf'
    bag = tmp_path / 'bag'
    code, _ = qref('record', '--imu', str(FILES / name), *STATIC, '--dt', '0.05', '--duration',
                   '1000', '--seed', '5', '--bag', str(bag))
    assert code == 0
    from qref_ros.bag.description import bag_description

    described = bag_description(bag).imu_errors
    expected = read_description(FILES / name).config.with_seed(5).to_mapping()
    assert described == json.loads(json.dumps(expected))
    code, text = qref('allan', str(bag), '--json', '--no-plot')
    assert code == 0
    check(json.loads(text), STATED[name])


def test_a_random_walk_shown_as_gazebo_is_the_same_noise(tmp_path):
    """Kalibr's random walk into Gazebo: its dynamic bias from 0 of driving density K."""
    code, text = qref('imu', 'show', str(FILES / 'kalibr_imu.yaml'), '--as', 'gazebo-sdf')
    assert code == 0
    path = tmp_path / 'imu.sdf'
    path.write_text(text, encoding='utf-8')
    check(allan(f'--imu {path}', 0.1, 50000.0), STATED['kalibr_imu.yaml'])

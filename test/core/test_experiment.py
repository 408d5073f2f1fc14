"""Offline experiment: analytic drift anchors, streaming equivalences, validation, memory."""
from __future__ import annotations

import math
import subprocess
import sys
from typing import Dict

import numpy as np
import pytest
from qref_ros.core import experiment as ex
from qref_ros.core import quaternion as quat
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.drift import error_vector
from qref_ros.core.models import ConingModel, make_model
from qref_ros.core.timegrid import MAX_STEPS, steps_for

CONING_RATE = 2 * math.pi  # rad/s, 1 Hz
CONING_DT = 1 / 12  # s: 12 samples per period, divisible by every window 1…4
CONING_DURATION = 2000.0  # s: 2000 whole periods
HALF_ANGLE = 1e-3  # rad: the α⁴ floors of strapdown-algorithms.md 1.5 stay below 0.3 %

# K_s = Σ_{j−i=s} k_ij of each coning correction (strapdown-algorithms.md 1.2, 1.3), by hand.
CONING_K: Dict[str, Dict[int, float]] = {
    'rotation_vector': {},
    'rotation_vector_1p': {1: 1 / 12},
    'third_order': {1: 1 / 12},
    'two_sample': {1: 2 / 3},
    'three_sample': {1: 27 / 20, 2: 9 / 20},
    'four_sample': {1: 214 / 105, 2: 92 / 105, 3: 54 / 105},
}
WINDOW = {'rotation_vector': 1, 'rotation_vector_1p': 1, 'third_order': 1, 'two_sample': 2,
          'three_sample': 3, 'four_sample': 4}


def coning_drift(name: str) -> float:
    """Return formula 1.2: ε = α²/(N h)·[(N x − sin N x)/2 − 4 sin²(x/2)·Σ K_s sin(s x)]."""
    n, x = WINDOW[name], CONING_RATE * CONING_DT
    ks = sum(k * math.sin(s * x) for s, k in CONING_K[name].items())
    return HALF_ANGLE ** 2 / (n * CONING_DT) * (
        (n * x - math.sin(n * x)) / 2 - 4 * math.sin(x / 2) ** 2 * ks)


@pytest.mark.parametrize('name', sorted(CONING_K))
def test_coning_drift_equals_formula_1_2(name: str) -> None:
    model = ConingModel(HALF_ANGLE, CONING_RATE)
    result = ex.run_experiment(model, name, CONING_DT, CONING_DURATION)
    rate = np.array(result.summary.drift_rate_rad_s)
    eps = coning_drift(name)
    # Sign per 1.2: the computed-minus-true inertial error has slope −ε along the cone axis x.
    assert rate[0] == pytest.approx(-eps, rel=0.01)
    assert np.all(np.abs(rate[1:]) < 0.01 * abs(eps))  # y and z parts are periodic only


def test_third_order_on_coning_is_the_1_12_rule() -> None:
    model = ConingModel(HALF_ANGLE, CONING_RATE)
    third = ex.run_experiment(model, 'third_order', CONING_DT, CONING_DURATION)
    one_p = ex.run_experiment(model, 'rotation_vector_1p', CONING_DT, CONING_DURATION)
    assert third.summary.drift_rate_rad_s[0] == pytest.approx(
        one_p.summary.drift_rate_rad_s[0], rel=0.01)


class ConstantSpin:
    """Pure spin at constant ω (body = reference axis): Λ(t) = exp(ω t/2), θ_n = ω dt."""

    name = 'spin'

    def __init__(self, omega: np.ndarray) -> None:
        self.omega = np.asarray(omega, dtype=float)

    @property
    def params(self) -> Dict[str, float]:
        return {}

    def quaternion(self, t: object) -> np.ndarray:
        return quat.from_rotation_vector(np.multiply.outer(np.asarray(t, float), self.omega))

    def increments(self, dt: float, n: int, start: int = 0) -> np.ndarray:
        return np.tile(self.omega * dt, (n, 1))


SPIN_AXIS = np.array([1.0, 2.0, 2.0]) / 3.0
SPIN_RATE = 10.0  # rad/s
SPIN_DT = 0.01  # s: ωh = 0.1, so the next series term is ~1 % of the leading one at most


@pytest.mark.parametrize('name, coefficient, power', [
    ('first_order', -1 / 12, 2), ('second_order', 1 / 24, 2), ('third_order', 1 / 480, 4)])
def test_pure_spin_truncation_drift_section_1_6(name: str, coefficient: float,
                                                power: int) -> None:
    model = ConstantSpin(SPIN_RATE * SPIN_AXIS)
    want = coefficient * SPIN_RATE * (SPIN_RATE * SPIN_DT) ** power
    # 1.6 assumed normalisation each step; Λ is only rescaled by it, so both must agree.
    for normalize in (False, True):
        alg = make_algorithm(name, normalize=normalize)
        result = ex.run_experiment(model, alg, SPIN_DT, 20.0)  # |error| < 0.2 rad: no wrap
        rate = np.array(result.summary.drift_rate_rad_s)
        assert rate @ SPIN_AXIS == pytest.approx(want, rel=0.02)  # positive = leads
        assert np.linalg.norm(rate - (rate @ SPIN_AXIS) * SPIN_AXIS) < 1e-6 * abs(want)


PAPER_FIG7 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}


def test_series_matches_independent_chain() -> None:
    """Compiled model + engine against numpy model + batch integrate + drift.error_vector."""
    model = make_model('precession', **PAPER_FIG7)
    dt, duration = 1.0, 5000.0
    result = ex.run_experiment(model, 'third_order', dt, duration, series_points=5000)
    inc = model.increments(dt, 5000)
    q_est = make_algorithm('third_order').integrate(inc, model.quaternion(0.0))
    t = np.arange(1, 5001) * dt
    want = error_vector(q_est, model.quaternion(t))
    assert np.array_equal(result.t, t)
    # The models agree to the rounding of their phase arguments, ε·|k t| ≤ 1e-14 rad here,
    # which the recursion carries along: 1e-12 rad bounds it with margin.
    assert np.allclose(result.error, want, rtol=0, atol=1e-12)
    assert result.summary.steps == 5000 and result.summary.duration == duration


@pytest.mark.parametrize('name', ['third_order', 'three_sample'])
def test_chunked_equals_unchunked_and_numpy_source(name: str) -> None:
    model = make_model('three_frequency', k1=-0.015, k2=0.025, k3=0.045)
    runs = [ex.run_experiment(model, name, 0.5, 3000.0, chunk_steps=c, series_points=100)
            for c in (7, 1000, 1 << 20)]
    for other in runs[1:]:
        # φ itself is chunk-independent bit for bit (anchors at multiples of the table size);
        # only the order of the LS sums differs.
        assert np.array_equal(other.error, runs[0].error)
        assert other.summary.final_error_rad == runs[0].summary.final_error_rad
        assert other.summary.max_error_rad == runs[0].summary.max_error_rad
        assert np.allclose(other.summary.drift_rate_rad_s, runs[0].summary.drift_rate_rad_s,
                           rtol=1e-9, atol=1e-22)
        assert other.summary.harmonic_amplitude_rad == pytest.approx(
            runs[0].summary.harmonic_amplitude_rad, rel=1e-9)
    slow = ex.run_experiment(model, name, 0.5, 3000.0, compiled=False, series_points=100)
    assert np.allclose(slow.error, runs[0].error, rtol=0, atol=1e-12)


def test_two_pass_equals_stored(monkeypatch: pytest.MonkeyPatch) -> None:
    model = make_model('precession', **PAPER_FIG7)
    stored = ex.run_experiment(model, 'rotation_vector_1p', 1.0, 20000.0, chunk_steps=3000)
    monkeypatch.setattr(ex, 'STORED_UPDATES_LIMIT', 100)
    streamed = ex.run_experiment(model, 'rotation_vector_1p', 1.0, 20000.0, chunk_steps=3000)
    assert (stored.passes, streamed.passes) == (1, 2)
    assert streamed.summary == stored.summary  # same kernels, same chunks: bit for bit


def test_normalize_changes_no_drift_angle() -> None:
    model = make_model('precession', **PAPER_FIG7)
    raw = ex.run_experiment(model, make_algorithm('third_order'), 1.0, 20000.0)
    unit = ex.run_experiment(model, make_algorithm('third_order', normalize=True), 1.0,
                             20000.0)
    # Normalising only rescales Λ_est and φ ignores the scale: equal up to rounding, which
    # random-walks to ~ε·√n ≈ 2e-14 rad over the 20000 updates; 1e-12 rad bounds it.
    assert np.allclose(raw.summary.drift_rate_rad_s, unit.summary.drift_rate_rad_s,
                       rtol=0, atol=1e-12 / 20000.0)
    assert raw.summary.harmonic_amplitude_rad == pytest.approx(
        unit.summary.harmonic_amplitude_rad, rel=0, abs=1e-12)


def test_progress_and_series_shape() -> None:
    calls = []
    model = ConingModel(HALF_ANGLE, CONING_RATE)
    result = ex.run_experiment(model, 'four_sample', CONING_DT, 100.0, chunk_steps=250,
                               series_points=30, progress=lambda d, t: calls.append((d, t)))
    assert calls == [(248 * k, 1200) for k in range(1, 5)] + [(1200, 1200)]  # 250 → 62 windows
    # 300 updates of 4 steps, ⌈300/30⌉ = 10: every 10th update, the last one included.
    m = np.arange(10, 301, 10)
    np.testing.assert_array_equal(result.t, m * 4 * CONING_DT)
    full = ex.run_experiment(model, 'four_sample', CONING_DT, 100.0, series_points=300)
    np.testing.assert_array_equal(full.t, np.arange(1, 301) * 4 * CONING_DT)
    np.testing.assert_array_equal(result.error, full.error[m - 1])
    assert result.steps_per_s == pytest.approx(1200 / result.elapsed_s, rel=1e-12)


@pytest.mark.parametrize('kwargs, message', [
    ({'dt': 0.0}, r'^dt = 0.0 is not allowed: must be > 0 s$'),
    ({'dt': -1.0}, r'^dt = -1.0 is not allowed: must be > 0 s$'),
    ({'dt': 'a'}, r"^dt = 'a' is not allowed: must be a finite real number$"),
    ({'duration': 0.0}, r'^duration = 0.0 is not allowed: must be > 0 s$'),
    ({'duration': math.inf}, r'^duration = inf is not allowed: must be a finite real'),
    ({'duration': 10.05}, r'^duration = 10.05 is not allowed: must be a whole number of dt'),
    ({'duration': 0.1}, r"^duration = 0.1 is not allowed: gives 1 updates of 'third_order'"),
    ({'frame': 'nav'}, r"^frame = 'nav' is not allowed: must be one of inertial, body$"),
    ({'chunk_steps': 0}, r'^chunk_steps = 0 is not allowed: must be an integer >= 1$'),
    ({'series_points': 0}, r'^series_points = 0 is not allowed: must be an integer >= 1'),
    ({'algorithm': 'nope'}, r"^algorithm = 'nope' is not allowed: must be one of "),
])
def test_validation_messages(kwargs: Dict[str, object], message: str) -> None:
    args = {'model': ConingModel(HALF_ANGLE, CONING_RATE), 'algorithm': 'third_order',
            'dt': 0.1, 'duration': 10.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        ex.run_experiment(**args)


def test_steps_round_duration_over_dt() -> None:
    assert steps_for(0.01, 100.0) == 10000  # 100/0.01 = 10000.000000000002
    assert steps_for(0.1, 0.3) == 3
    assert steps_for(1e-3, 1e7) == MAX_STEPS
    with pytest.raises(ValueError, match=r'^duration = 10000000.001 is not allowed: gives '
                       r'10000000001 steps of dt = 0.001 s; at most 1e\+10 are allowed$'):
        steps_for(1e-3, 1e7 + 1e-3)
    with pytest.raises(ValueError, match=r'^duration = 1000000000.0 is not allowed: gives '
                       r'1e\+21 steps'):
        steps_for(1e-12, 1e9)
    with pytest.raises(ValueError, match='^duration = 1e\\+300 is not allowed: must be at most '
                       '2147483647 s'):
        steps_for(1e-3, 1e300)


MEMORY_SCRIPT = """
import resource, sys
from qref_ros.core.experiment import run_experiment
from qref_ros.core.models import make_model


def peak_kb():
    # VmHWM is this process's own high-water mark. Linux keeps ru_maxrss across execve, so
    # there it starts at the size of the parent that spawned us (the test runner).
    try:
        with open('/proc/self/status') as status:
            for line in status:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


model = make_model('precession', k1=-0.015, k2=0.025, k3=0.005, xi=0.6, eta=0.8)
run_experiment(model, 'third_order', 1.0, 1000.0)  # compile / load the cache first
base = peak_kb()
r = run_experiment(model, 'third_order', 1.0, float(sys.argv[1]), series_points=2000)
print(base, peak_kb(), r.passes)
"""


def test_peak_memory_is_bounded() -> None:
    """
    Run a two-pass (streamed) 4e6-step experiment in a fresh process: far below 300 MB.

    Its growth over the loaded interpreter is the working set, independent of the length.
    """
    out = subprocess.run([sys.executable, '-c', MEMORY_SCRIPT, '4000000'], check=True,
                         capture_output=True, text=True).stdout.split()
    base_kb, peak_kb, passes = int(out[0]), int(out[1]), int(out[2])
    assert passes == 2
    assert peak_kb < 300 * 1024
    assert peak_kb - base_kb < 30 * 1024

"""Reference models: kinematics, special cases, limits, long-run accuracy, validation."""
from __future__ import annotations

import math
import re

from hypothesis import given, settings
from hypothesis import strategies as st
import mpmath
import numpy as np
import pytest
from qref_ros.core import quaternion as quat
from qref_ros.core.models import (ConingModel, make_model, model_parameter_names, PrecessionModel,
                                  ThreeFrequencyModel)

EPS = np.finfo(float).eps
PAPER_CASES = {
    'fig1': {'k1': -0.015, 'k2': 0.025, 'k3': 0.045, 'xi': 0.0, 'eta': 1.0},
    'fig2': {'k1': -0.015, 'k2': 0.025, 'k3': 0.045, 'xi': 40 / 41, 'eta': -9 / 41},
    'fig3': {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8},
    'fig4': {'k1': -0.015, 'k2': 0.025, 'k3': -0.025, 'xi': 0.6, 'eta': 0.8},
}
MODELS = {
    **{name: PrecessionModel(**p) for name, p in PAPER_CASES.items()},
    'fast_precession': PrecessionModel(0.7, -1.3, 0.4, -0.28, 0.96),
    'three_frequency': ThreeFrequencyModel(0.3, -0.2, 0.7),
    'coning': ConingModel(0.1, 2.0),
}


def derivative(f, t: np.ndarray, h: float) -> np.ndarray:
    """Five-point central difference: truncation h⁴ f⁽⁵⁾/30, rounding about eps·|f|/h."""
    return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)


def exact_sum(rows: np.ndarray) -> np.ndarray:
    """Correctly rounded column sums (math.fsum), so the reference adds no rounding."""
    return np.array([math.fsum(column) for column in np.asarray(rows).T])


def max_frequency(model) -> float:
    """Largest angular frequency in the model's rate, for scaling tolerances."""
    p = model.params
    if isinstance(model, ConingModel):
        return abs(p['coning_rate'])
    return 2.0 * (abs(p['k1']) + abs(p['k2']) + abs(p['k3']))


def derivative_tolerance(amplitude: float, w: float, h: float, t_max: float) -> float:
    """
    Five-point stencil error bound with a factor 10 margin.

    Truncation h⁴·A·w⁵/30 for a signal of amplitude A and frequency w; rounding 3·eps/h times
    the signal's absolute error, A + w·t_max (the phase w·t is rounded at t_max).
    """
    return 10.0 * (amplitude * h ** 4 * w ** 5 / 30.0
                   + 3.0 * EPS * (amplitude + w * t_max) / h)


@pytest.mark.parametrize('name', MODELS)
def test_body_rate_is_kinematic_rate_of_quaternion(name: str) -> None:
    """ω of (6) equals 2 Λ̃ ∘ Λ̇ with Λ̇ from an accurate numerical derivative."""
    model = MODELS[name]
    t = np.linspace(0.0, 400.0, 801)
    h = 1e-2 / max(1.0, max_frequency(model))
    q_dot = derivative(model.quaternion, t, h)
    rate = 2.0 * quat.multiply(quat.conjugate(model.quaternion(t)), q_dot)
    tol = 2.0 * derivative_tolerance(1.0, max_frequency(model), h, t[-1])
    np.testing.assert_allclose(rate[:, 0], 0.0, atol=tol)
    np.testing.assert_allclose(rate[:, 1:], model.angular_velocity(t), rtol=0, atol=tol)


@pytest.mark.parametrize('name', MODELS)
def test_angle_derivative_is_rate_and_quaternion_is_unit(name: str) -> None:
    """θ̇ = ω, θ(0) = 0, ‖Λ(t)‖ = 1."""
    model = MODELS[name]
    t = np.linspace(0.0, 400.0, 401)
    h = 1e-2 / max(1.0, max_frequency(model))
    theta_dot = derivative(model.angle, t, h)
    scale = float(np.abs(model.angle(t)).max())
    tol = derivative_tolerance(scale + 1.0, max_frequency(model), h, t[-1])
    np.testing.assert_allclose(theta_dot, model.angular_velocity(t), rtol=0, atol=tol)
    np.testing.assert_array_equal(model.angle(0.0), np.zeros(3))
    np.testing.assert_allclose(quat.norm(model.quaternion(t)), 1.0, rtol=0, atol=4 * EPS)


@pytest.mark.parametrize('name', MODELS)
def test_increments_sum_to_angle_difference(name: str) -> None:
    """Σ θ*_k over n tacts equals θ(t_n) − θ(0); a chunk with start continues the series."""
    model = MODELS[name]
    dt, n = 0.05, 4000
    increments = model.increments(dt, n)
    assert increments.shape == (n, 3)
    expected = model.angle(n * dt) - model.angle(0.0)
    # Each increment carries a few ulp, plus the rounding of its phase f·t (up to f·t_n·eps).
    phase_factor = 1.0 + max_frequency(model) * n * dt
    scale = float(np.abs(increments).sum()) * phase_factor
    np.testing.assert_allclose(exact_sum(increments), expected, rtol=0, atol=8 * EPS * scale)
    np.testing.assert_allclose(
        model.increments(dt, 1000, start=3000), increments[3000:], rtol=0,
        atol=8 * EPS * float(np.abs(increments).max()) * phase_factor)
    assert model.increments(dt, 0).shape == (0, 3)


def test_vectorised_over_any_shape() -> None:
    model = MODELS['fig2']
    t = np.linspace(0.0, 10.0, 24).reshape(2, 3, 4)
    assert model.quaternion(t).shape == (2, 3, 4, 4)
    assert model.angular_velocity(t).shape == (2, 3, 4, 3)
    assert model.angle(t).shape == (2, 3, 4, 3)
    np.testing.assert_array_equal(model.quaternion(t)[1, 2, 3], model.quaternion(t[1, 2, 3]))
    assert model.quaternion(1.5).shape == (4,)


@pytest.mark.parametrize('k', [(0.3, -0.2, 0.7), (-0.015, 0.025, 0.045), (0.1, 0.1, 0.0)])
def test_model_two_is_model_three_mapped(k: tuple) -> None:
    """Model (2) with (k1, k2, k3) = model (3) with ξ=0, η=1, (k2, k1, k3), vector (λ3, λ1, λ2)."""
    k1, k2, k3 = k
    t = np.linspace(-50.0, 300.0, 701)
    old = ThreeFrequencyModel(k1, k2, k3)
    new = PrecessionModel(k2, k1, k3, 0.0, 1.0)
    mapped = new.quaternion(t)[:, [0, 3, 1, 2]]
    direct = np.stack([np.cos(k1 * t) * np.cos(k2 * t), np.sin(k1 * t) * np.cos(k2 * t),
                       np.sin(k2 * t) * np.cos(k3 * t), np.sin(k2 * t) * np.sin(k3 * t)], -1)
    np.testing.assert_allclose(old.quaternion(t), direct, rtol=0, atol=4 * EPS)
    np.testing.assert_allclose(mapped, direct, rtol=0, atol=4 * EPS)


def test_regular_precession_has_constant_spin_rate_and_magnitude() -> None:
    """Figure 4's set: ω3 constant, (ω1, ω2) of constant magnitude, so |ω| constant."""
    model = MODELS['fig4']
    w = model.angular_velocity(np.linspace(0.0, 5000.0, 5001))
    np.testing.assert_allclose(w[:, 2], w[0, 2], rtol=0, atol=4 * EPS)
    transverse = np.hypot(w[:, 0], w[:, 1])
    np.testing.assert_allclose(transverse, transverse[0], rtol=8 * EPS)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), np.linalg.norm(w[0]), rtol=8 * EPS)
    other = MODELS['fig3'].angular_velocity(np.linspace(0.0, 5000.0, 5001))
    assert np.ptp(other[:, 2]) > 1e-3, 'figure 3 is not regular precession: ω3 varies'


def test_coning_satisfies_kinematics_and_closed_form_increment() -> None:
    """Coning: Λ̇ = ½ Λ ∘ ω, and increments equal the PSINS closed form."""
    alpha, rate = 0.3, 5.0
    model = ConingModel(alpha, rate)
    t = np.linspace(0.0, 20.0, 2001)
    h = 1e-3
    omega = np.concatenate([np.zeros((t.size, 1)), model.angular_velocity(t)], axis=1)
    lhs = derivative(model.quaternion, t, h)
    rhs = 0.5 * quat.multiply(model.quaternion(t), omega)
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=derivative_tolerance(1.0, rate, h, t[-1]))
    dt, n = 0.01, 500
    t0 = np.arange(n) * dt
    amplitude = 2 * math.sin(alpha) * math.sin(rate * dt / 2)
    psins = np.stack([np.full(n, -2 * rate * dt * math.sin(alpha / 2) ** 2),
                      -amplitude * np.sin(rate * (t0 + dt / 2)),
                      amplitude * np.cos(rate * (t0 + dt / 2))], axis=1)
    np.testing.assert_allclose(model.increments(dt, n), psins, rtol=0,
                               atol=8 * EPS * amplitude * (1.0 + rate * n * dt))


def gauss_legendre_angle(model, t_end: float, nodes: int = 64, panels: int = 200) -> np.ndarray:
    """θ(t_end) by composite Gauss–Legendre quadrature of ω: independent of (7)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    edges = np.linspace(0.0, t_end, panels + 1)
    half = 0.5 * np.diff(edges)
    centre = 0.5 * (edges[1:] + edges[:-1])
    points = centre[:, None] + half[:, None] * x[None, :]
    rates = model.angular_velocity(points)
    return np.einsum('p,n,pnk->k', half, w, rates)


SINGULAR = {
    'k2 = k3': {'k1': 0.02, 'k2': 0.03, 'k3': 0.03, 'xi': 0.6, 'eta': 0.8},
    '2k1 - k2 + k3 = 0': {'k1': 0.02, 'k2': 0.05, 'k3': 0.01, 'xi': 0.6, 'eta': -0.8},
    '2k1 + k2 - k3 = 0': {'k1': 0.02, 'k2': 0.01, 'k3': 0.05, 'xi': -0.28, 'eta': 0.96},
    'k1 = 0': {'k1': 0.0, 'k2': 0.03, 'k3': -0.02, 'xi': 0.6, 'eta': 0.8},
}
NUDGE_KEY = {'k2 = k3': 'k3', '2k1 - k2 + k3 = 0': 'k3', '2k1 + k2 - k3 = 0': 'k3', 'k1 = 0': 'k1'}


@pytest.mark.parametrize('case', SINGULAR)
def test_exact_at_vanishing_denominators(case: str) -> None:
    """At a zero denominator of (7) the angle equals the quadrature of (6)."""
    model = PrecessionModel(**SINGULAR[case])
    t_end = 300.0
    quadrature = gauss_legendre_angle(model, t_end)
    scale = float(np.abs(model.angular_velocity(np.linspace(0, t_end, 101))).max() * t_end)
    np.testing.assert_allclose(model.angle(t_end), quadrature, rtol=0, atol=64 * EPS * scale)
    increments = model.increments(0.5, 600)
    np.testing.assert_allclose(exact_sum(increments), quadrature, rtol=0, atol=64 * EPS * scale)


@pytest.mark.parametrize('case', SINGULAR)
@pytest.mark.parametrize('offset', [1e-15, 1e-12, 1e-9, -1e-12])
def test_continuous_across_vanishing_denominators(case: str, offset: float) -> None:
    """A parameter 1e-12 away from a zero denominator moves θ by O(offset), no branch jump."""
    params = SINGULAR[case]
    key = NUDGE_KEY[case]
    exact = PrecessionModel(**params)
    near = PrecessionModel(**{**params, key: params[key] + offset})
    t = np.linspace(0.0, 500.0, 51)
    # |∂θ/∂k| ≤ t·|ω| + |∂A,B/∂k|·t ≲ 2 t² max|amplitudes|; bound it generously by t²·4.
    bound = 4.0 * abs(offset) * (t[:, None] ** 2 + t[:, None]) + 64 * EPS * (1 + t[:, None])
    assert np.all(np.abs(near.angle(t) - exact.angle(t)) <= bound)
    inc_exact = exact.increments(1.0, 50, start=400)
    inc_near = near.increments(1.0, 50, start=400)
    assert np.all(np.abs(inc_near - inc_exact) <= 4.0 * abs(offset) * 500.0 + 64 * EPS)


def mp_angle(p: dict, t: mpmath.mpf) -> list:
    """θ(t) of (7) in high precision, literal formula (general parameters only)."""
    k1, k2, k3, xi, eta = (mpmath.mpf(p[k]) for k in ('k1', 'k2', 'k3', 'xi', 'eta'))
    a = eta * (2 * k1 + xi * k2 + xi * k3)
    b = eta * (k2 + k3) / 2
    f_s, f_m, f_p = k2 - k3, 2 * k1 - k2 + k3, 2 * k1 + k2 - k3
    th1 = (a * mpmath.sin(f_s * t) / f_s + b * (1 - xi) * mpmath.sin(f_m * t) / f_m
           - b * (1 + xi) * mpmath.sin(f_p * t) / f_p)
    th2 = (a * (mpmath.cos(-f_s * t) - 1) / f_s + b * (1 - xi) * (mpmath.cos(f_m * t) - 1) / (-f_m)
           + b * (1 + xi) * (mpmath.cos(f_p * t) - 1) / (-f_p))
    th3 = ((2 * xi * k1 + k2 + xi ** 2 * k2 - eta ** 2 * k3) * t
           + (k2 - xi ** 2 * k2 + eta ** 2 * k3) * mpmath.sin(2 * k1 * t) / (2 * k1))
    return [th1, th2, th3]


@pytest.mark.parametrize('case', ['fig2', 'fig3', 'fast_precession'])
def test_long_run_increments_keep_relative_accuracy(case: str) -> None:
    """At t = 1e6 s, dt = 1e-3 s each increment is within 1e-10 relative of the exact value."""
    model = MODELS[case]
    params = model.params
    dt = 1e-3
    start = 10 ** 9  # t = start·dt = 1e6 s
    ours = model.increments(dt, 5, start=start)
    naive = model.angle((start + 1 + np.arange(5)) * dt) - model.angle((start + np.arange(5)) * dt)
    with mpmath.workdps(60):
        mp_dt = mpmath.mpf(dt)  # the double dt, exactly
        for k in range(5):
            t0, t1 = (start + k) * mp_dt, (start + k + 1) * mp_dt
            exact = np.array([float(x1 - x0) for x0, x1 in zip(mp_angle(params, t0),
                                                               mp_angle(params, t1))])
            rel = np.linalg.norm(ours[k] - exact) / np.linalg.norm(exact)
            assert rel <= 1e-10, f'increment {k}: relative error {rel:.2e}'
            naive_rel = np.linalg.norm(naive[k] - exact) / np.linalg.norm(exact)
            assert naive_rel > 100 * rel, 'plain subtraction should be visibly worse here'


finite = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(k1=finite, k2=finite, k3=finite, phase=st.floats(0.0, 2 * math.pi))
def test_property_random_parameters(k1: float, k2: float, k3: float, phase: float) -> None:
    """Unit norm, kinematics and increment sums hold for random parameters."""
    model = PrecessionModel(k1, k2, k3, math.cos(phase), math.sin(phase))
    t = np.linspace(0.0, 30.0, 61)
    np.testing.assert_allclose(quat.norm(model.quaternion(t)), 1.0, rtol=0, atol=8 * EPS)
    h = 1e-3
    q_dot = derivative(model.quaternion, t, h)
    rate = 2.0 * quat.multiply(quat.conjugate(model.quaternion(t)), q_dot)[:, 1:]
    tol = 2.0 * derivative_tolerance(1.0, max_frequency(model), h, t[-1])
    np.testing.assert_allclose(rate, model.angular_velocity(t), rtol=0, atol=tol)
    increments = model.increments(0.1, 300)
    scale = (float(np.abs(increments).sum()) + 1.0) * (1.0 + max_frequency(model) * 30.0)
    np.testing.assert_allclose(exact_sum(increments), model.angle(30.0), rtol=0,
                               atol=16 * EPS * scale)


@pytest.mark.parametrize('kwargs, message', [
    ({'k1': 0.1, 'k2': 0.2, 'k3': 0.3, 'xi': 0.6, 'eta': 0.7},
     'xi = 0.6, eta = 0.7 is not allowed: xi² + eta² = 0.8499'),
    ({'k1': float('nan'), 'k2': 0.2, 'k3': 0.3, 'xi': 0.6, 'eta': 0.8}, 'k1 = nan is not allowed'),
    ({'k1': 0.1, 'k2': float('inf'), 'k3': 0.3, 'xi': 0.6, 'eta': 0.8}, 'k2 = inf is not allowed'),
    ({'k1': 0.1, 'k2': 0.2, 'k3': 'fast', 'xi': 0.6, 'eta': 0.8}, "k3 = 'fast' is not allowed"),
    ({'k1': 0.1, 'k2': 0.2, 'k3': 0.3, 'xi': None, 'eta': 0.8}, 'xi = None is not allowed'),
])
def test_precession_refuses_bad_parameters(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match='^' + re.escape(message)):
        PrecessionModel(**kwargs)


def test_unit_norm_tolerance_is_1e9() -> None:
    PrecessionModel(0.1, 0.2, 0.3, 0.6, 0.8 + 4e-10)
    with pytest.raises(ValueError, match='must be 1 within 1e-09'):
        PrecessionModel(0.1, 0.2, 0.3, 0.6, 0.8 + 2e-9)


@pytest.mark.parametrize('alpha', [0.0, -0.1, math.pi, 4.0, float('nan')])
def test_coning_refuses_half_angle_outside_open_interval(alpha: float) -> None:
    with pytest.raises(ValueError, match=r'^half_angle = .* is not allowed'):
        ConingModel(alpha, 1.0)


@pytest.mark.parametrize('dt, n, start, message', [
    (0.0, 10, 0, 'dt = 0.0 is not allowed: must be > 0 s'),
    (-1e-3, 10, 0, 'dt = -0.001 is not allowed: must be > 0 s'),
    (float('nan'), 10, 0, 'dt = nan is not allowed'),
    (0.1, -1, 0, 'n = -1 is not allowed: must be an integer >= 0'),
    (0.1, 2.5, 0, 'n = 2.5 is not allowed'),
    (0.1, 3, -2, 'start = -2 is not allowed'),
])
def test_increments_refuse_bad_grid(dt: float, n: int, start: int, message: str) -> None:
    with pytest.raises(ValueError, match='^' + message):
        MODELS['fig1'].increments(dt, n, start=start)


def test_make_model_registry_and_errors() -> None:
    assert isinstance(make_model('coning', half_angle=0.1, coning_rate=1.0), ConingModel)
    assert model_parameter_names('precession') == ('k1', 'k2', 'k3', 'xi', 'eta')
    assert make_model('three_frequency', k1=1, k2=2, k3=3).params == {'k1': 1, 'k2': 2, 'k3': 3}
    with pytest.raises(ValueError, match="^model = 'spin' is not allowed: must be one of "
                                         'precession, three_frequency, coning$'):
        make_model('spin')
    with pytest.raises(ValueError, match="^k4 = 1 is not allowed: model 'three_frequency' has"):
        make_model('three_frequency', k1=1, k2=2, k3=3, k4=1)
    with pytest.raises(ValueError, match="^coning_rate is missing: model 'coning' needs"):
        make_model('coning', half_angle=0.1)


def test_the_documented_model_example_runs_everywhere(monkeypatch, capsys) -> None:
    """docs/extending.md's SpinModel: one class and one entry make a model of every command."""
    from pathlib import Path
    import re

    from qref_ros.cli import main as cli, settings
    from qref_ros.core import models
    from qref_ros.core.experiment import run_experiment

    readme = (Path(__file__).resolve().parents[2] / 'docs' / 'extending.md').read_text()
    source = re.search(r'```python\n(class SpinModel.*?)\n# … and in MODELS: (.*?)```',
                       readme, re.S)
    namespace = vars(models).copy()
    exec(source.group(1), namespace)
    entry = eval(re.sub(r'\n#\s*', ' ', source.group(2)).rstrip().rstrip(','), namespace)
    monkeypatch.setitem(models.MODELS, 'spin', entry)
    monkeypatch.setitem(models.PARAMETERS, 'omega', entry.parameters[0])
    monkeypatch.setattr(settings, 'PARAMETERS', models.PARAMETERS)
    model = make_model('spin', omega=2.0)
    np.testing.assert_allclose(model.increments(0.1, 3), [[0, 0, 0.2]] * 3, rtol=0, atol=EPS)
    rate = 2.0 * quat.multiply(quat.conjugate(model.quaternion(1.0)),
                               derivative(model.quaternion, np.array(1.0), 1e-3))[1:]
    np.testing.assert_allclose(rate, [0.0, 0.0, 2.0], rtol=0, atol=1e-9)
    summary = run_experiment(model, 'third_order', 0.1, 100.0).summary
    # Pure spin: the third-order truncation drift Ω⁵h⁴/480 about z (section 1.6 anchor).
    assert summary.samples == 1000
    assert summary.drift_rate_rad_s[2] == pytest.approx(2.0 ** 5 * 0.1 ** 4 / 480, rel=1e-2)
    assert cli.main(['eval', '--model', 'spin', '--omega', '2', '--dt', '0.1', '--duration',
                     '100', '--json', '--quiet']) == 0
    assert '"params": {"omega": 2.0}' in capsys.readouterr().out

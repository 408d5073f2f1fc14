"""
Δv over a tact, the IMU off the rotation centre, and the exact kinematics they rest on.

References are independent of the package: the models' quaternions (2), (3) and coning, and
the body rate (6), are written out here in mpmath, the specific force is the third row of the
rotation matrix of a Hamilton quaternion times g, and every integral is mpmath's adaptive
tanh-sinh quadrature at 30 digits; derivatives are mpmath's numerical ones at that precision.
"""
from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
from qref_ros.core.ideal_imu import delta_velocity, gravity_rule, GravityRule, STANDARD_GRAVITY
from qref_ros.core.kinematics import (angular_acceleration, check_lever_arm,
                                      lever_arm_acceleration, lever_arm_velocity, rate_change,
                                      rate_products)
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream

mp.mp.dps = 30
G = STANDARD_GRAVITY
EPS = np.finfo(float).eps
R = (0.3, -0.2, 0.1)
FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
FAST = {'k1': 0.7, 'k2': -1.3, 'k3': 0.4, 'xi': -0.28, 'eta': 0.96}
"""A fast precession: the body turns through every attitude within seconds."""


def precession_q(p):
    """Quaternion (3) of Plaksiy (2013), scalar first, as mpmath functions of t."""
    k1, k2, k3, xi, eta = (mp.mpf(p[k]) for k in ('k1', 'k2', 'k3', 'xi', 'eta'))
    return lambda t: (mp.cos(k1 * t) * mp.cos(k2 * t) - xi * mp.sin(k1 * t) * mp.sin(k2 * t),
                      eta * mp.sin(k1 * t) * mp.cos(k3 * t),
                      eta * mp.sin(k1 * t) * mp.sin(k3 * t),
                      mp.cos(k1 * t) * mp.sin(k2 * t) + xi * mp.sin(k1 * t) * mp.cos(k2 * t))


def three_frequency_q(p):
    """Quaternion (2)."""
    k1, k2, k3 = (mp.mpf(p[k]) for k in ('k1', 'k2', 'k3'))
    return lambda t: (mp.cos(k1 * t) * mp.cos(k2 * t), mp.sin(k1 * t) * mp.cos(k2 * t),
                      mp.sin(k2 * t) * mp.cos(k3 * t), mp.sin(k2 * t) * mp.sin(k3 * t))


def coning_q(p):
    """Coning about body x: [cos(α/2), 0, sin(α/2) cos Ωt, sin(α/2) sin Ωt]."""
    alpha, rate = mp.mpf(p['half_angle']), mp.mpf(p['coning_rate'])
    return lambda t: (mp.cos(alpha / 2), mp.mpf(0), mp.sin(alpha / 2) * mp.cos(rate * t),
                      mp.sin(alpha / 2) * mp.sin(rate * t))


def precession_rate(p):
    """Body rate (6), as three mpmath functions of t."""
    k1, k2, k3, xi, eta = (mp.mpf(p[k]) for k in ('k1', 'k2', 'k3', 'xi', 'eta'))
    a, b = eta * (2 * k1 + xi * k2 + xi * k3), eta * (k2 + k3) / 2
    fs, fm, fp = k2 - k3, 2 * k1 - k2 + k3, 2 * k1 + k2 - k3
    return (lambda t: a * mp.cos(fs * t) + b * (1 - xi) * mp.cos(fm * t)
            - b * (1 + xi) * mp.cos(fp * t),
            lambda t: a * mp.sin(-fs * t) + b * (1 - xi) * mp.sin(fm * t)
            + b * (1 + xi) * mp.sin(fp * t),
            lambda t: (2 * xi * k1 + k2 + xi ** 2 * k2 - eta ** 2 * k3)
            + (k2 - xi ** 2 * k2 + eta ** 2 * k3) * mp.cos(2 * k1 * t))


def relative_tolerance(model, t):
    """1e-14, plus the rounding of the phases ν·t (each off by |ν t|·ε, ν up to the top one)."""
    return 1e-14 + 8 * EPS * max(model.harmonics.frequencies()) * abs(float(t))


def gravity_up_in_body(q):
    """R(Λ)ᵀ (0, 0, g): the third row of the rotation matrix of Λ = (w, x, y, z), times g."""
    w, x, y, z = q
    return (2 * G * (x * z - w * y), 2 * G * (y * z + w * x), G * (w * w - x * x - y * y + z * z))


def reference_delta_velocity(quaternion, n, dt):
    """∫ R(Λ)ᵀ(0, 0, g) dt over [t_{n−1}, t_n] at 30 digits."""
    t0, t1 = mp.mpf(n - 1) * mp.mpf(dt), mp.mpf(n) * mp.mpf(dt)
    return np.array([float(mp.quad(lambda t: gravity_up_in_body(quaternion(t))[axis],
                                   [t0, (t0 + t1) / 2, t1])) for axis in range(3)])


CASES = [
    ('precession', FIG3, precession_q, 0.01, (1, 2, 1000, 200000)),
    ('precession', FAST, precession_q, 0.05, (1, 7, 3001)),
    ('three_frequency', {'k1': -0.015, 'k2': 0.025, 'k3': 0.045}, three_frequency_q, 0.1,
     (1, 5000)),
    ('coning', {'half_angle': 0.5, 'coning_rate': 2 * math.pi}, coning_q, 1.0, (1, 3, 40)),
]
"""Model, parameters, its quaternion here, Δt, tacts. Coning at 1 Hz with Δt = 1 s needs
several panels; the others one."""


@pytest.mark.parametrize('name, params, quaternion, dt, tacts', CASES,
                         ids=[f'{c[0]}-{c[3]}' for c in CASES])
def test_delta_velocity_equals_a_30_digit_quadrature(name, params, quaternion, dt, tacts):
    model = make_model(name, **params)
    for n in tacts:
        got = delta_velocity(model, n, 1, dt)[0]
        want = reference_delta_velocity(quaternion(params), n, dt)
        # 1e-12 of |Δv| (≈ g·Δt here): far above the rounding of a sum of g·Δt-sized terms,
        # far below what a quadrature too coarse for the model's harmonics leaves.
        assert np.linalg.norm(want) > 0.5 * G * dt
        assert np.max(np.abs(got - want)) <= 1e-12 * np.linalg.norm(want), (n, got - want)


def test_the_rule_splits_fast_motions_into_panels_and_bounds_its_error():
    coning = make_model('coning', half_angle=0.5, coning_rate=2 * math.pi)
    slow = gravity_rule(make_model('precession', **FIG3).harmonics, 0.001)
    fast = gravity_rule(coning.harmonics, 1.0)
    assert slow.panels == 1 and slow.nodes <= 3
    assert fast.panels > 1
    for rule in (slow, fast):
        assert rule.error_bound <= 2.0 ** -56
        assert math.isclose(rule.weights.sum(), 1.0, rel_tol=4 * EPS)
        assert np.all(np.diff(rule.fractions) > 0) and 0 < rule.fractions[0] < 1
    # Without its panels the fast case misses by far more than the tolerance above: the
    # panels are what makes it exact, not the test's slack.
    coarse = GravityRule(8, 1, *_one_panel(8), 0.0)
    want = reference_delta_velocity(coning_q({'half_angle': 0.5, 'coning_rate': 2 * math.pi}),
                                    3, 1.0)
    error = np.max(np.abs(delta_velocity(coning, 3, 1, 1.0, rule=coarse)[0] - want))
    assert error > 1e-9 * np.linalg.norm(want)


def _one_panel(nodes):
    x, w = np.polynomial.legendre.leggauss(nodes)
    return 0.5 * (x + 1.0), 0.5 * w


def test_delta_velocity_does_not_depend_on_how_the_stream_is_cut():
    stream = GyroStream(make_model('precession', **FAST), 0.01, 0, lever_arm=R)
    whole = stream.batch(1, 600)
    parts = [stream.batch(first, size) for first, size in ((1, 50), (51, 137), (188, 413))]
    assert np.concatenate([p.delta_velocity for p in parts]).tobytes() \
        == whole.delta_velocity.tobytes()
    assert np.array_equal(whole.specific_force, whole.delta_velocity / 0.01)


def test_lever_arm_velocity_equals_the_quadrature_of_the_analytic_acceleration():
    model = make_model('precession', **FAST)
    omega = precession_rate(FAST)
    r = [mp.mpf(v) for v in R]

    def acceleration(t, axis):
        w = [f(t) for f in omega]
        dw = [mp.diff(f, t) for f in omega]
        cross = lambda a, b: (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],  # noqa
                              a[0] * b[1] - a[1] * b[0])
        return (cross(dw, r)[axis] + cross(w, cross(w, r))[axis])

    dt = 0.05
    for n in (1, 17, 4000):
        t0, t1 = mp.mpf(n - 1) * dt, mp.mpf(n) * dt
        want = np.array([float(mp.quad(lambda t: acceleration(t, a), [t0, t1]))
                         for a in range(3)])
        tolerance = relative_tolerance(model, t1)
        got = lever_arm_velocity(model, np.array([(n - 0.5) * dt]), dt, R)[0]
        np.testing.assert_allclose(got, want, rtol=0, atol=tolerance * np.linalg.norm(want))
        point = lever_arm_acceleration(model, np.array([float(t1)]), R)[0]
        np.testing.assert_allclose(point, [float(acceleration(t1, a)) for a in range(3)],
                                   rtol=0, atol=tolerance * np.linalg.norm(point))
    # The IMU's Δv is the body's plus exactly that.
    centred = delta_velocity(model, 17, 1, dt)[0]
    moved = delta_velocity(model, 17, 1, dt, lever_arm=R)[0]
    np.testing.assert_array_equal(
        moved, centred + lever_arm_velocity(model, np.array([16.5 * dt]), dt, R)[0])


def test_rate_kinematics_against_the_body_rate_six():
    model = make_model('precession', **FAST)
    omega = precession_rate(FAST)
    t = np.array([0.0, 0.37, 12.5, 1e4 + 0.125])
    h = 0.02
    change = rate_change(model.harmonics, t, h)
    products = rate_products(model.harmonics, t, h)
    accel = angular_acceleration(model.harmonics, t)
    for k, tk in enumerate(t):
        t0, t1 = mp.mpf(tk) - mp.mpf(h) / 2, mp.mpf(tk) + mp.mpf(h) / 2
        tolerance = relative_tolerance(model, tk)
        want = np.array([float(f(t1) - f(t0)) for f in omega])
        np.testing.assert_allclose(change[k], want, rtol=0,
                                   atol=tolerance * np.abs(want).max())
        want = np.array([[float(mp.quad(lambda s: omega[i](s) * omega[j](s), [t0, t1]))
                          for j in range(3)] for i in range(3)])
        np.testing.assert_allclose(products[k], want, rtol=0,
                                   atol=tolerance * np.abs(want).max())
        want = np.array([float(mp.diff(f, mp.mpf(tk))) for f in omega])
        np.testing.assert_allclose(accel[k], want, rtol=0, atol=tolerance * np.abs(want).max())


@pytest.mark.parametrize('value', [[0.1, 0.2], [0.1, 0.2, float('nan')], 'abc', [True, 0, 0],
                                   [2000.0, 0.0, 0.0], 0.3])
def test_a_bad_lever_arm_is_refused_naming_it(value):
    with pytest.raises(ValueError, match=r'^lever_arm = .* is not allowed: must be 3 finite'):
        check_lever_arm(value)
    assert check_lever_arm([0.3, -0.2, 1]) == (0.3, -0.2, 1.0)

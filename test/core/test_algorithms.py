"""Attitude algorithms: registry, formulas, compiled recursion == numpy twin, chunking."""
from __future__ import annotations

import numpy as np
import pytest
from qref_ros.core import quaternion as quat
from qref_ros.core.algorithms import (algorithm_names, make_algorithm, reference_integrate,
                                      tact_quaternions)
from qref_ros.core.codes import KIND_EXP, KIND_FIRST, KIND_SECOND, KIND_THIRD
from qref_ros.core.models import make_model

EPS = np.finfo(float).eps
NAMES = algorithm_names()


def _increments(n: int = 600, dt: float = 0.5) -> np.ndarray:
    model = make_model('precession', k1=-0.015, k2=0.025, k3=0.045, xi=40 / 41, eta=-9 / 41)
    return model.increments(dt, n) * 20.0  # |θ| ~ 0.5 rad: every term of each formula counts


def _q0() -> np.ndarray:
    return quat.normalize([0.9, 0.1, -0.3, 0.2])


def test_registry_names_and_windows() -> None:
    assert NAMES == ('first_order', 'second_order', 'third_order', 'rotation_vector',
                     'rotation_vector_1p', 'two_sample', 'three_sample', 'four_sample')
    windows = {name: make_algorithm(name).samples_per_update for name in NAMES}
    assert windows == {'first_order': 1, 'second_order': 1, 'third_order': 1,
                       'rotation_vector': 1, 'rotation_vector_1p': 1, 'two_sample': 2,
                       'three_sample': 3, 'four_sample': 4}
    assert not make_algorithm('third_order').normalize


def test_bad_names_and_options() -> None:
    with pytest.raises(ValueError, match=r"^algorithm = 'x' is not allowed: must be one of "
                       r'first_order, second_order, third_order, rotation_vector, '):
        make_algorithm('x')
    with pytest.raises(ValueError, match=r"^renorm = True is not allowed: algorithm 'two_sample' "
                       r'has no such option \(its options are normalize\)$'):
        make_algorithm('two_sample', renorm=True)
    with pytest.raises(ValueError, match=r'^normalize = 1 is not allowed: must be true or false'):
        make_algorithm('two_sample', normalize=1)
    alg = make_algorithm('third_order')
    with pytest.raises(ValueError, match=r'^q0 = .* must be 4 finite numbers'):
        alg.integrate(np.zeros((3, 3)), [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r'^increments of shape \(3, 2\) are not allowed'):
        alg.integrate(np.zeros((3, 2)), [1.0, 0.0, 0.0, 0.0])


def _reference(name: str, inc: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Independent numpy transcription of each formula of the module docstring."""
    pairs = {'two_sample': lambda t: 2 / 3 * np.cross(t[0], t[1]),
             'three_sample': lambda t: (9 / 20 * np.cross(t[0], t[2])
                                        + 27 / 40 * np.cross(t[1], t[2] - t[0])),
             'four_sample': lambda t: np.cross(54 / 105 * t[0] + 92 / 105 * t[1]
                                               + 214 / 105 * t[2], t[3])}
    q = q0
    out = []
    prev = np.zeros(3)
    n_window = make_algorithm(name).samples_per_update
    for m in range(inc.shape[0] // n_window):
        window = inc[m * n_window:(m + 1) * n_window]
        th = window[0]
        t2 = th @ th
        if name == 'first_order':
            dq = np.r_[1.0, th / 2]
        elif name == 'second_order':
            dq = np.r_[1 - t2 / 8, th / 2]
        elif name == 'third_order':  # (9), (10)
            dq = np.r_[1 - t2 / 8, th / 2 * (1 - t2 / 24) + np.cross(prev, th) / 24]
        elif name == 'rotation_vector':
            dq = quat.from_rotation_vector(th)
        elif name == 'rotation_vector_1p':
            dq = quat.from_rotation_vector(th + np.cross(prev, th) / 12)
        else:
            dq = quat.from_rotation_vector(window.sum(axis=0) + pairs[name](window))
        prev = window[-1]
        q = quat.multiply(q, dq)
        out.append(q)
    return np.array(out)


@pytest.mark.parametrize('name', NAMES)
def test_formulas_against_independent_transcription(name: str) -> None:
    inc = _increments(n=48)
    q0 = _q0()
    got = make_algorithm(name).integrate(inc, q0)
    want = _reference(name, inc, q0)
    # Same formula, different operation order: a few ε per update, growing with the count;
    # |Λ| itself drifts (no normalisation), so compare relative to |Λ|.
    scale = np.linalg.norm(want, axis=1)[:, None]
    steps = np.arange(1, want.shape[0] + 1)[:, None]
    assert got.shape == want.shape
    assert np.all(np.abs(got - want) <= 16 * EPS * steps * scale)


@pytest.mark.parametrize('name', NAMES)
@pytest.mark.parametrize('normalize', [False, True])
def test_compiled_recursion_equals_its_numpy_twin(name: str, normalize: bool) -> None:
    """The compiled advance against reference_integrate (numpy: windows, Σθ, c, then ∘)."""
    inc = _increments()
    q0 = _q0()
    alg = make_algorithm(name, normalize=normalize)
    batch = alg.integrate(inc, q0)
    twin = reference_integrate(alg, inc, q0)
    # The same operations in the same order, except sin/cos/sqrt of the exp form, which numpy
    # and libm may round differently by an ulp: 4 ε per update, accumulated.
    steps = np.arange(1, batch.shape[0] + 1)[:, None]
    assert twin.shape == batch.shape == (inc.shape[0] // alg.samples_per_update, 4)
    assert np.all(np.abs(twin - batch) <= 4 * EPS * steps * np.abs(batch).max())
    if alg.spec.kind != KIND_EXP:  # no transcendental function: bit for bit
        assert np.array_equal(twin, batch)


def test_tact_quaternion_forms() -> None:
    """tact_quaternions: each form's closed expression on one sample (eqs. (9), (10) too)."""
    s, c = np.array([[0.3, -0.2, 0.1]]), np.array([[1e-3, 2e-3, -3e-3]])
    s2 = float(s[0] @ s[0])
    assert np.array_equal(tact_quaternions(KIND_FIRST, s, c)[0], [1.0, 0.15, -0.1, 0.05])
    assert np.allclose(tact_quaternions(KIND_SECOND, s, c)[0], [1 - s2 / 8, 0.15, -0.1, 0.05],
                       rtol=0, atol=EPS)
    third = np.r_[1 - s2 / 8, 0.5 * (s[0] * (1 - s2 / 24) + c[0])]
    assert np.allclose(tact_quaternions(KIND_THIRD, s, c)[0], third, rtol=0, atol=EPS)
    phi = s[0] + c[0]
    angle = np.linalg.norm(phi)
    exp = np.r_[np.cos(angle / 2), np.sin(angle / 2) * phi / angle]
    assert np.allclose(tact_quaternions(KIND_EXP, s, c)[0], exp, rtol=0, atol=2 * EPS)


@pytest.mark.parametrize('name', NAMES)
def test_chunked_advance_equals_one_call(name: str) -> None:
    inc = _increments(n=1001)
    alg = make_algorithm(name)
    whole = alg.integrate(inc, _q0())
    state = alg.start(_q0())
    cuts = [0, 1, 2, 7, 8, 100, 555, 1001]
    parts = [alg.advance(state, inc[a:b]) for a, b in zip(cuts[:-1], cuts[1:])]
    assert np.array_equal(np.concatenate(parts), whole)
    assert state.updates == whole.shape[0]
    assert state.pending == 1001 % alg.samples_per_update
    assert np.array_equal(state.quaternion, whole[-1])


def test_leftover_samples_are_ignored_by_integrate() -> None:
    inc = _increments(n=11)
    assert make_algorithm('four_sample').integrate(inc, _q0()).shape == (2, 4)
    assert make_algorithm('three_sample').integrate(inc[:2], _q0()).shape == (0, 4)


def test_normalize_rescales_only() -> None:
    """
    Normalise: |Λ| changes, the attitude does not (up to rounding).

    Scaling a quaternion commutes with the products.
    """
    inc = _increments()
    for name in NAMES:
        raw = make_algorithm(name).integrate(inc, _q0())
        unit = make_algorithm(name, normalize=True).integrate(inc, _q0())
        assert np.allclose(np.linalg.norm(unit, axis=1), 1.0, rtol=0, atol=1e-14)
        steps = np.arange(1, raw.shape[0] + 1)[:, None]
        assert np.all(np.abs(quat.normalize(raw) - unit) <= 8 * EPS * steps)


def test_third_order_first_step_uses_zero_previous_increment() -> None:
    th = np.array([0.1, -0.2, 0.3])
    got = make_algorithm('third_order').integrate(th[None, :], [1.0, 0.0, 0.0, 0.0])[0]
    t2 = th @ th
    assert np.allclose(got, np.r_[1 - t2 / 8, th / 2 * (1 - t2 / 24)], rtol=0, atol=1e-16)

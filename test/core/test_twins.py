"""
Every compiled helper against its numpy twin over the same inputs (docs/architecture.md).

The pattern of pyins' test_numba_integrate.py: the numba kernels of qref_ros.core._kernels are
private; each is held equal to the numpy code that states the same formula, to rounding.
(The recursion twin, reference_integrate, is in test_algorithms.py; the error-vector twin in
test_drift.py.)
"""
from __future__ import annotations

import numpy as np
import pytest
from qref_ros.core import _kernels, quaternion as quat
from qref_ros.core.codes import FRAME_CODES
from qref_ros.core.drift import DriftAccumulator, error_vector
from qref_ros.core.experiment import kernel_model, PHASE_TABLE_SIZE
from qref_ros.core.models import make_model, pack

EPS = np.finfo(float).eps
MODELS = {
    'fig3': ('precession', {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}),
    'fast': ('precession', {'k1': 0.7, 'k2': -1.3, 'k3': 0.4, 'xi': -0.28, 'eta': 0.96}),
    'k2 = k3': ('precession', {'k1': 0.02, 'k2': 0.03, 'k3': 0.03, 'xi': 0.6, 'eta': 0.8}),
    'k1 = 0': ('precession', {'k1': 0.0, 'k2': 0.03, 'k3': -0.02, 'xi': 0.6, 'eta': 0.8}),
    'three_frequency': ('three_frequency', {'k1': 0.3, 'k2': -0.2, 'k3': 0.7}),
    'coning': ('coning', {'half_angle': 0.1, 'coning_rate': 2.0}),
}


def compiled_sample(model, dt: float, start: int, n: int):
    """Increments of steps start+1 … start+n and Λ at their ends, from the compiled sampler."""
    incs, refs = np.empty((n, 3)), np.empty((n, 4))
    _kernels.sample(kernel_model(pack(model, dt), dt), start, n, dt, incs, refs)
    return incs, refs


@pytest.mark.parametrize('case', MODELS)
@pytest.mark.parametrize('start', [0, 1, PHASE_TABLE_SIZE - 3, 5 * PHASE_TABLE_SIZE + 17, 10 ** 7])
def test_compiled_sampler_equals_the_numpy_model(case: str, start: int) -> None:
    """_kernels.sample (phase tables, exact anchors) == models.increments and .quaternion."""
    model = make_model(MODELS[case][0], **MODELS[case][1])
    dt, n = 0.05, 3 * PHASE_TABLE_SIZE
    incs, refs = compiled_sample(model, dt, start, n)
    want_incs = model.increments(dt, n, start=start)
    want_refs = model.quaternion((start + 1 + np.arange(n)) * dt)
    # e^{ik t} = anchor · table[m]: two rounded products of unit phasors, a few ε each, and the
    # phase k·t itself is rounded at |k t| (the anchor's); the same holds for numpy's cos(k t).
    t_end = (start + n) * dt
    phase = 8 * EPS * (1.0 + max(np.abs(pack(model, dt).k).max() * t_end, 1.0))
    scale = np.abs(want_incs).max()
    np.testing.assert_allclose(incs, want_incs, rtol=0, atol=phase * scale + 16 * EPS * scale)
    np.testing.assert_allclose(refs, want_refs, rtol=0, atol=phase + 16 * EPS)


def test_sampler_does_not_depend_on_the_chunking() -> None:
    """Anchors sit at multiples of the table size: any split gives the same bits."""
    model = make_model(MODELS['fast'][0], **MODELS['fast'][1])
    whole = compiled_sample(model, 0.01, 0, 5000)
    parts = [compiled_sample(model, 0.01, a, b - a) for a, b in ((0, 7), (7, 1030), (1030, 5000))]
    for k in range(2):
        assert np.array_equal(whole[k], np.concatenate([p[k] for p in parts]))


def _pairs(n: int, seed: int, angle: float):
    rng = np.random.default_rng(seed)
    ref = quat.normalize(rng.normal(size=(n, 4)))
    err = rng.normal(size=(n, 3)) * angle
    return np.ascontiguousarray(quat.multiply(quat.from_rotation_vector(err), ref)), ref


@pytest.mark.parametrize('frame', FRAME_CODES)
def test_accumulate_equals_drift_accumulator(frame: str) -> None:
    """_kernels.accumulate (errors and LS sums per chunk) == error_vector + DriftAccumulator."""
    est, ref = _pairs(4000, 3, 1e-3)
    step, centre = 0.01, 20.0
    sums = np.zeros(10)
    phi = np.empty((4000, 3))
    for first in range(0, 4000, 1000):
        _kernels.accumulate(est[first:first + 1000], ref[first:first + 1000],
                            FRAME_CODES[frame], first, step, centre, sums, phi[first:])
    want_phi = error_vector(est, ref, frame)
    np.testing.assert_allclose(phi, want_phi, rtol=0, atol=16 * EPS * 1e-3 * 4)
    acc = DriftAccumulator(centre)
    acc.add(np.arange(1, 4001) * step, want_phi)
    # Sums of 4000 terms in another order: n ε relative to the sum of the magnitudes.
    magnitudes = np.r_[4000, np.abs(acc.sums[1:3]), np.abs(want_phi).sum(axis=0),
                       np.abs((np.arange(1, 4001) * step - centre) @ want_phi), acc.sums[9]]
    np.testing.assert_allclose(sums, acc.sums, rtol=0, atol=4000 * EPS * magnitudes.max())
    slope_kernel = DriftAccumulator(centre)
    slope_kernel.sums = sums
    np.testing.assert_allclose(slope_kernel.fit()[0], acc.fit()[0], rtol=1e-9, atol=1e-18)


def test_residual_kernels_equal_numpy() -> None:
    """residual_peak (from quaternions) and max_residual (from φ) == the numpy residual."""
    est, ref = _pairs(3000, 4, 1e-2)
    phi = error_vector(est, ref)
    step, centre, first = 0.1, 123.0, 17
    line = np.array([[1e-4, -2e-4, 3e-5], [1e-3, 0.0, -1e-3]])
    tau = (first + 1 + np.arange(3000)) * step - centre
    residual = phi - line[1] - np.outer(tau, line[0])
    want = float(np.max(np.einsum('ij,ij->i', residual, residual)))
    from_phi = _kernels.max_residual(np.ascontiguousarray(phi), first, step, centre, line)
    from_q = _kernels.residual_peak(est, ref, FRAME_CODES['inertial'], first, step, centre, line)
    assert from_phi == pytest.approx(want, rel=1e-12)
    assert from_q == pytest.approx(want, rel=1e-9)

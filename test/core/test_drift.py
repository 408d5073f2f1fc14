"""Error vector, LS drift rate, drift summary and its streaming accumulator."""
from __future__ import annotations

import numpy as np
import pytest
from qref_ros.core import _kernels
from qref_ros.core import quaternion as quat
from qref_ros.core.codes import FRAME_CODES
from qref_ros.core.drift import (drift_rate, DriftAccumulator, error_vector, RAD_S_TO_DEG_H,
                                 summarize)
from support.rotations import rotation_matrix

EPS = np.finfo(float).eps


def _log(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (angle < π), from its trace and skew part."""
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return angle * axis / np.linalg.norm(axis)


def _random_pairs(rng: np.random.Generator, n: int, max_angle: float):
    ref = quat.normalize(rng.normal(size=(n, 4)))
    err = rng.normal(size=(n, 3))
    err *= (rng.uniform(1e-3, max_angle, n) / np.linalg.norm(err, axis=1))[:, None]
    return ref, err


def test_error_vector_against_rotation_matrices() -> None:
    rng = np.random.default_rng(3)
    ref, err = _random_pairs(rng, 50, 3.0)
    est_inertial = quat.multiply(quat.from_rotation_vector(err), ref)
    est_body = quat.multiply(ref, quat.from_rotation_vector(err))
    # Also flip the sign of half of the estimates: the error must not care.
    est_inertial[::2] *= -1
    got_i = error_vector(est_inertial, ref)
    got_b = error_vector(est_body, ref, frame='body')
    for k in range(50):
        r_est, r_ref = rotation_matrix(quat.normalize(est_inertial[k])), rotation_matrix(ref[k])
        want_i = _log(r_est @ r_ref.T)
        want_b = _log(rotation_matrix(ref[k]).T @ rotation_matrix(est_body[k]))
        # arccos of the trace loses digits near 0 and π: 1e-7 rad covers both here.
        assert np.allclose(got_i[k], want_i, rtol=0, atol=1e-7)
        assert np.allclose(got_b[k], want_b, rtol=0, atol=1e-7)
        assert np.allclose(got_i[k], err[k], rtol=0, atol=1e-12)
        assert np.allclose(got_b[k], err[k], rtol=0, atol=1e-12)


def test_error_vector_small_angles_and_scale() -> None:
    ref = quat.normalize([0.3, -0.4, 0.5, 0.6])
    for angle in (1e-15, 1e-9, 1e-4, 0.5):
        e = np.array([angle, -2 * angle, 0.5 * angle])
        est = quat.multiply(quat.from_rotation_vector(e), ref) * 3.7  # not unit on purpose
        # Composing with ref rounds each component by ~ε: an absolute floor of a few ε.
        assert np.allclose(error_vector(est, ref), e, rtol=1e-12, atol=8 * EPS)
    with pytest.raises(ValueError, match=r"^frame = 'nav' is not allowed: must be one of "
                       r'inertial, body$'):
        error_vector(ref, ref, frame='nav')


def test_compiled_error_equals_error_vector() -> None:
    """The engine's error (atan series for |v|/w < 1/8, atan2 above) against drift.error_vector."""
    rng = np.random.default_rng(5)
    for max_angle in (1e-3, 0.3, 3.0):
        ref, err = _random_pairs(rng, 2000, max_angle)
        scale = rng.uniform(0.5, 2, 2000)[:, None]
        est = quat.multiply(quat.from_rotation_vector(err), ref) * scale
        for frame, code in FRAME_CODES.items():
            want = error_vector(est, ref, frame)
            got = np.empty_like(want)
            _kernels.error_vectors(np.ascontiguousarray(est), ref, code, got)
            # Both are exact to rounding: a few ε of |φ| (series truncation < 1e-17 relative).
            assert np.all(np.abs(got - want) <= 16 * EPS * np.linalg.norm(want, axis=1)[:, None])


def _synthetic(n: int = 20001, duration: float = 1000.0):
    t = np.linspace(0.0, duration, n)
    slope = np.array([2e-6, -5e-7, 0.0])
    amplitude = np.array([3e-5, 0.0, 4e-5])  # norm 5e-5 rad
    omega = 2 * np.pi / 50.0  # 20 whole periods
    errors = 1e-4 + np.outer(t, slope) + np.outer(np.sin(omega * t), amplitude)
    return t, errors, slope, amplitude, omega


def test_summary_of_linear_plus_sinusoid() -> None:
    t, errors, slope, amplitude, omega = _synthetic()
    s = summarize(t, errors)
    # LS of A sin(ωt) over whole periods has slope −12A/(ωT²)·(1 + O(1/n)) (∫t sin = −T/ω).
    bias = 12 * amplitude / (omega * t[-1] ** 2)
    assert np.allclose(s.drift_rate_rad_s, slope - bias, rtol=1e-3, atol=1e-15)
    assert np.allclose(drift_rate(t, errors), [np.polyfit(t, errors[:, i], 1)[0]
                                               for i in range(3)], rtol=1e-10, atol=1e-18)
    assert s.drift_rate_deg_h == pytest.approx(
        np.linalg.norm(s.drift_rate_rad_s) * 206264.806, rel=1e-8)
    assert RAD_S_TO_DEG_H == pytest.approx(206264.806, abs=5e-4)  # quoted to 3 decimals
    # The sinusoid about the fitted line: its amplitude, up to the tilt the bias puts on the
    # line over the run (|bias|·T/2) and sampling of the peak (cos(ω dt/2) ≈ 1 − 2e-6).
    tilt = np.linalg.norm(bias) * t[-1] / 2
    assert abs(s.harmonic_amplitude_rad - np.linalg.norm(amplitude)) <= tilt + 1e-9
    assert s.final_error_rad == pytest.approx(tuple(errors[-1]), rel=1e-15)
    assert s.max_error_rad == pytest.approx(np.linalg.norm(errors, axis=1).max(), rel=1e-15)
    assert (s.steps, s.samples, s.duration) == (t.size, t.size, 1000.0)
    assert set(s.as_dict()) >= {'drift_rate_rad_s', 'drift_rate_deg_h', 'max_error_rad',
                                'final_error_rad', 'harmonic_amplitude_rad', 'steps'}


def test_accumulator_matches_in_memory_summary() -> None:
    t, errors, *_ = _synthetic()
    whole = summarize(t, errors, steps=7, duration=1000.0)
    acc = DriftAccumulator(t_center=500.0)
    for a in range(0, t.size, 3333):
        acc.add(t[a:a + 3333], errors[a:a + 3333])
    peak = max(acc.residual_peak(t[a:a + 5000], errors[a:a + 5000])
               for a in range(0, t.size, 5000))
    s = acc.summary(peak, steps=7, duration=1000.0)
    # Different summation order only: the sums agree to ~n ε relative.
    assert np.allclose(s.drift_rate_rad_s, whole.drift_rate_rad_s, rtol=1e-9, atol=1e-20)
    assert s.harmonic_amplitude_rad == pytest.approx(whole.harmonic_amplitude_rad, rel=1e-9)
    assert s.max_error_rad == pytest.approx(whole.max_error_rad, rel=1e-15)
    assert s.final_error_rad == whole.final_error_rad
    assert s.samples == t.size and s.steps == 7


def test_series_validation() -> None:
    with pytest.raises(ValueError, match=r'^errors of shape \(3, 2\) are not allowed'):
        summarize(np.arange(3.0), np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r'^1 samples are not allowed: the LS fit needs'):
        drift_rate([0.0], np.zeros((1, 3)))
    with pytest.raises(ValueError, match=r'^0 samples are not allowed'):
        DriftAccumulator().fit()


def test_accumulator_at_one_time_has_no_line() -> None:
    """Samples all stamped at one time (duplicates) give no slope, never a 0/0 NaN."""
    acc = DriftAccumulator(t_center=0.0)
    acc.add(np.full(4, 2.5), np.ones((4, 3)))
    assert acc.count == 4 and not acc.can_fit()
    with pytest.raises(ValueError, match=r'^4 samples are not allowed: .* two different times'):
        acc.fit()
    acc.add([3.5], np.full((1, 3), 2.0))
    slope, _ = acc.fit()
    np.testing.assert_allclose(slope, np.ones(3), rtol=1e-12)  # (0.8 / 0.8): S_te / S_tt


@pytest.mark.parametrize('shapes', [((5, 3), (5, 3)), ((7, 3), (3,)), ((3,), (2, 4, 3))])
def test_cross_is_numpys_bit_for_bit(shapes) -> None:
    """quat.cross writes numpy's arithmetic out: the same bits, broadcast alike."""
    rng = np.random.default_rng(11)
    a, b = rng.normal(size=shapes[0]) * 1e3, rng.normal(size=shapes[1]) * 1e-3
    got = quat.cross(a, b)
    assert got.shape == np.cross(a, b).shape
    assert np.array_equal(got, np.cross(a, b))

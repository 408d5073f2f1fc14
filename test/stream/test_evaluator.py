"""
EvaluatorCore judges any estimator: its own stamps, other rates, other frames, other clocks.

Every figure is checked against an independent computation here: rotation matrices for the
tilt and heading (not the quaternion formulas of core.drift), the model evaluated directly for
the truth at an estimate's stamp.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from qref_ros.core import quaternion as quat
from qref_ros.core.description import RunDescription
from qref_ros.core.reference import ModelTruth
from qref_ros.stream.processors import EvaluatorCore
from support.rotations import rotation_matrix

FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
START_NS = 1_700_000_000_000_000_000
DESCRIPTION = RunDescription('precession', FIG3, 0.01, START_NS, 100.0)
EPS = np.finfo(float).eps


def matrix(q: np.ndarray) -> np.ndarray:
    """Body-to-reference rotation matrices of scalar-first quaternions, normalised (n, 3, 3)."""
    return rotation_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))


def independent_tilt_heading(q_est: np.ndarray, q_ref: np.ndarray):
    """Tilt: angle of the body-frame up vectors; heading: yaw of R_est·R_refᵀ's twist."""
    r_est, r_ref = matrix(q_est), matrix(q_ref)
    up_est, up_ref = r_est[:, 2, :], r_ref[:, 2, :]  # Rᵀ·z: the third row
    tilt = np.arccos(np.clip(np.einsum('ij,ij->i', up_est, up_ref), -1.0, 1.0))
    delta = r_est @ np.transpose(r_ref, (0, 2, 1))
    # twist about z of a rotation matrix: the angle of its x-y block's rotation part
    heading = np.arctan2(delta[:, 1, 0] - delta[:, 0, 1], delta[:, 0, 0] + delta[:, 1, 1])
    return tilt, heading


def truth(stamps: np.ndarray) -> np.ndarray:
    """Evaluate the model at the stamps directly (t = (stamp − start)·1e-9)."""
    from qref_ros.core.models import make_model

    return make_model('precession', **FIG3).quaternion((stamps - START_NS) * 1e-9)


def test_model_truth_is_exact_at_tacts_and_between() -> None:
    model = ModelTruth(DESCRIPTION)
    tacts = START_NS + np.arange(0, 10001, 997) * 10_000_000
    from qref_ros.core.tacts import GyroStream

    stream = GyroStream(DESCRIPTION.reference_model(), 0.01, START_NS, 100.0)
    np.testing.assert_array_equal(model.at(tacts[1:]),
                                  stream.batch(1, 10000).truth[np.arange(996, 10000, 997)])
    between = START_NS + np.array([3_333_333, 7_777_777_777])
    np.testing.assert_allclose(model.at(between), truth(between), rtol=0, atol=4 * EPS)
    end = START_NS + 100 * 10 ** 9
    assert model.outside([START_NS - 10 ** 9 - 5, START_NS - 10 ** 9, START_NS, end,
                          end + 10 ** 9, end + 10 ** 9 + 7]).tolist() == [-5, 0, 0, 0, 0, 7]


def test_own_clock_estimates_are_judged_at_their_stamps() -> None:
    """An estimate at 30 Hz with a 2 ms stamp offset: the truth is the model at its stamp."""
    core = EvaluatorCore()
    core.set_model(ModelTruth(DESCRIPTION))
    stamps = START_NS + 2_000_000 + np.arange(300) * 33_333_333
    rng = np.random.default_rng(1)
    error = rng.normal(size=(300, 3)) * 1e-3
    estimates = quat.multiply(quat.from_rotation_vector(error), truth(stamps))
    core.add_estimate(stamps, estimates, received_ns=stamps + 1_500_000)
    got_stamps, phi = core.flush()
    np.testing.assert_array_equal(got_stamps, stamps)
    np.testing.assert_allclose(phi, error, rtol=0, atol=1e-14)
    status = core.status()
    assert status.matched == status.estimates == 300 and status.unmatched_estimate == 0
    assert status.latency['latency_p50_ms'] == pytest.approx(1.5, abs=1e-3)
    assert status.attitude['estimate_rate_hz'] == pytest.approx(30.0, rel=1e-6)
    tilt, heading = independent_tilt_heading(estimates, truth(stamps))
    assert status.attitude['tilt_error_max_rad'] == pytest.approx(tilt.max(), rel=1e-9)
    assert status.attitude['heading_error_max_rad'] == pytest.approx(np.abs(heading).max(),
                                                                     rel=1e-9)
    assert status.attitude['error_angle_max_rad'] == pytest.approx(
        np.linalg.norm(error, axis=1).max(), rel=1e-9)


def test_estimates_wait_for_the_model_then_are_judged() -> None:
    core = EvaluatorCore()
    stamps = START_NS + 5_000_000 + np.arange(10) * 10_000_000
    core.add_estimate(stamps, truth(stamps))
    assert core.status().pending_estimate == 10 and core.flush()[0].size == 0
    core.set_model(ModelTruth(DESCRIPTION))
    got, phi = core.flush()
    assert got.tolist() == stamps.tolist() and np.abs(phi).max() < 1e-14


def test_tact_stamps_still_wait_for_their_truth_message() -> None:
    """auto: an estimate on the tact grid is matched with the truth message of its stamp."""
    core = EvaluatorCore()
    core.set_model(ModelTruth(DESCRIPTION))
    stamps = START_NS + np.arange(1, 11) * 10_000_000
    core.add_estimate(stamps, truth(stamps))
    assert core.status().pending_estimate == 10
    core.add_truth(stamps, truth(stamps))
    assert core.flush()[0].tolist() == stamps.tolist()
    assert core.status().pending_truth == 0


def test_a_clock_mismatch_is_counted_not_judged() -> None:
    core = EvaluatorCore()
    core.set_model(ModelTruth(DESCRIPTION))
    stamps = START_NS - 3 * 10 ** 9 + np.arange(5) * 1_234_567  # 3 s before tact 0
    core.add_estimate(stamps, truth(stamps))
    status = core.status()
    assert status.outside_span == 5 and status.matched == 0 and status.level == 1
    assert core.last_outside_ns == pytest.approx(-2e9 + 4 * 1_234_567)  # beyond the margin


@pytest.mark.parametrize('world', ['enu_yawed', 'ned'])
def test_alignments(world: str) -> None:
    """An exact estimator in another world frame: initial and gravity remove the offset."""
    stamps = START_NS + 1_000_000 + np.arange(200) * 50_000_000
    q_ref = truth(stamps)
    yaw = quat.from_rotation_vector([0.0, 0.0, 0.7])
    ned = quat.multiply(quat.from_rotation_vector(np.pi / np.sqrt(2) * np.array([1, 1, 0])),
                        yaw)
    offset = yaw if world == 'enu_yawed' else ned
    estimates = quat.multiply(offset, q_ref)
    results = {}
    for alignment in ('none', 'initial', 'gravity'):
        core = EvaluatorCore(alignment=alignment)
        core.set_model(ModelTruth(DESCRIPTION))
        core.add_estimate(stamps, estimates)
        core.flush()
        results[alignment] = core.status().attitude
    assert results['initial']['error_angle_max_rad'] < 1e-12
    assert results['gravity']['tilt_error_max_rad'] < 1e-7
    assert results['gravity']['heading_error_max_rad'] < 1e-12
    if world == 'enu_yawed':  # same vertical: no tilt even without alignment, heading 0.7
        assert results['none']['tilt_error_max_rad'] < 1e-7
        assert results['none']['heading_error_max_rad'] == pytest.approx(0.7, abs=1e-9)
    else:  # NED: z down, so the raw estimate looks upside down
        assert results['none']['tilt_error_max_rad'] == pytest.approx(math.pi, abs=1e-6)


def test_gravity_alignment_judges_tilt_and_reports_a_free_heading() -> None:
    """A heading that drifts at 1 mrad/s while the tilt is exact: tilt 0, heading grows."""
    stamps = START_NS + 1_000_000 + np.arange(500) * 100_000_000
    q_ref = truth(stamps)
    t = (stamps - stamps[0]) * 1e-9
    drift = quat.from_rotation_vector(np.outer(1e-3 * t, [0.0, 0.0, 1.0]))
    estimates = quat.multiply(quat.multiply(drift, quat.from_rotation_vector([0, 0, 2.0])),
                              q_ref)
    core = EvaluatorCore(alignment='gravity')
    core.set_model(ModelTruth(DESCRIPTION))
    core.add_estimate(stamps, estimates)
    core.flush()
    attitude = core.status().attitude
    assert attitude['tilt_error_max_rad'] < 1e-7
    assert attitude['heading_error_max_rad'] == pytest.approx(1e-3 * t[-1], rel=1e-6)
    tilt, heading = independent_tilt_heading(core.alignment.apply(estimates, q_ref), q_ref)
    assert attitude['heading_error_rad'] == pytest.approx(heading[-1], rel=1e-9)


def test_bad_reference_and_alignment_are_refused() -> None:
    with pytest.raises(ValueError, match="^reference = 'x' is not allowed: must be one of "):
        EvaluatorCore(reference='x')
    with pytest.raises(ValueError, match="^alignment = 'up' is not allowed: must be one of "):
        EvaluatorCore(alignment='up')


@pytest.mark.parametrize('batch', [1, 10, 997, 5000])
def test_the_tilt_and_heading_split_is_the_same_whatever_the_batches(batch: int) -> None:
    """Computed at status time (or every SPLIT_ROWS pairs), equal bit for bit to all at once."""
    from qref_ros.core.drift import tilt_heading
    from qref_ros.stream.processors.evaluator import SPLIT_ROWS

    stamps = START_NS + np.arange(3 * SPLIT_ROWS) * 10_000_000
    q_ref = truth(stamps)
    t = (stamps - stamps[0]) * 1e-9
    wobble = np.stack([1e-4 * np.sin(0.7 * t), 2e-4 * np.cos(1.3 * t), 3e-4 * np.sin(t)], -1)
    estimates = quat.multiply(quat.from_rotation_vector(wobble), q_ref)
    core = EvaluatorCore()
    for start in range(0, len(stamps), batch):
        part = slice(start, start + batch)
        core.add_truth(stamps[part], q_ref[part])
        core.add_estimate(stamps[part], estimates[part])
        core.flush()
    attitude = core.status().attitude
    tilt, heading = tilt_heading(estimates, q_ref)
    angle = np.linalg.norm(quat.to_rotation_vector(quat.multiply(estimates,
                                                                 quat.conjugate(q_ref))), axis=-1)
    assert attitude['tilt_error_rad'] == tilt[-1]
    assert attitude['tilt_error_max_rad'] == tilt.max()
    assert attitude['heading_error_rad'] == heading[-1]
    assert attitude['heading_error_max_rad'] == np.abs(heading).max()
    assert attitude['error_angle_max_rad'] == pytest.approx(angle.max(), rel=1e-9)
    assert core._unsplit_rows == 0

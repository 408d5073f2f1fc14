"""
The wire of timing faults and how the evaluator judges under them.

TimeReference bytes are checked against rclpy's own serialization; the evaluator is fed a
perfect stack (the exact attitude at the instant each sample's stamp stands for, stamped
with that sensor stamp), which must be judged with no error at all, and its latency must be
the stack's own.
"""
from __future__ import annotations

import numpy as np
import pytest
from qref_ros.core.models import make_model
from qref_ros.core.reference import ModelTruth
from qref_ros.imu.timing import TimingConfig
from qref_ros.stream import cdr, stamping
from qref_ros.stream.processors import EmulatorCore, EvaluatorCore
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import TimeReference

FIG3 = make_model('precession', k1=-0.015, k2=0.025, k3=0.005, xi=0.6, eta=0.8)
START = 1_700_000_000_000_000_000


@pytest.mark.parametrize('frame, source', [('imu_link', 'qref_ros true time'), ('', ''),
                                           ('ab', 'xyz')])
def test_time_reference_reads_back_through_rclpy_and_moves_as_a_whole(frame, source):
    data = stamping.encode_time_reference([1_700_000_000_123_456_789], frame,
                                          [1_700_000_001_000_000_007], source)[0]
    message = deserialize_message(data, TimeReference)
    assert (message.header.stamp.sec, message.header.stamp.nanosec, message.header.frame_id,
            message.time_ref.sec, message.time_ref.nanosec, message.source) == (
        1_700_000_000, 123_456_789, frame, 1_700_000_001, 7, source)
    moved = stamping.shift_time_reference(data, 2_999_999_999)
    stamps, times = stamping.decode_time_reference([moved])
    assert (stamps[0], times[0]) == (1_700_000_003_123_456_788, 1_700_000_004_000_000_006)
    assert deserialize_message(moved, TimeReference).source == source


def test_restamping_changes_the_stamp_bytes_only():
    data = cdr.encode_vector3_stamped([START + 5], 'imu_link', [[0.1, -2.0, 3e-9]])[0]
    moved = stamping.restamp(data, START + 987_654_321)
    assert cdr.header_stamp_ns(moved) == START + 987_654_321
    assert moved[:4] == data[:4] and moved[12:] == data[12:]


def _released(timing: TimingConfig, tacts: int):
    core = EmulatorCore(FIG3, 0.001, tacts * 0.001, start_ns=START, timing=timing)
    rows = []
    first = 1
    while not core.done(first):
        events, batch = core.events(first, 64)
        rows += [(due, row) for due, _, event in events for row in event if row[1] is not None]
        first += len(batch.imu)
    return core, rows


def test_a_perfect_stack_under_timing_faults_is_judged_without_error():
    """Estimates stamped with sensor stamps: judged at the instants the stamps stand for."""
    timing = TimingConfig(seed=3, stamp_jitter=4e-4, drop_probability=0.05,
                          duplicate_probability=0.05, burst_size=3, delay=0.007,
                          clock_offset=12.5, clock_drift=-80.0, clock_jump_at=0.2,
                          clock_jump=-0.05)
    core, rows = _released(timing, 600)
    evaluator = EvaluatorCore(alignment='none')
    evaluator.set_model(ModelTruth(core.description()))
    stamps, times = stamping.decode_time_reference([row[-1] for _, row in rows])
    truth = FIG3.quaternion((times - START) * 1e-9)
    arrivals = START + np.array([due for due, _ in rows]) + 300_000  # the stack takes 0.3 ms
    half = len(rows) // 2
    # half the estimates come before their stamps' pairings: they wait, then are judged
    evaluator.add_estimate(stamps[:half], truth[:half], arrivals[:half])
    assert evaluator.status().pending_estimate == half
    evaluator.add_time_references(stamps, times)
    evaluator.add_estimate(stamps[half:], truth[half:], arrivals[half:])
    judged, errors = evaluator.flush()
    status = evaluator.status()
    assert status.matched == len(rows) == core.faults.counts.samples_sent
    assert status.pending_estimate == 0 and status.outside_span == 0
    np.testing.assert_array_equal(np.sort(judged), np.sort(times))
    assert np.abs(errors).max() < 1e-15
    # latency is arrival − (instant + delay): the stack's 0.3 ms, not the 7 ms of the fault
    assert status.latency['latency_p50_ms'] == pytest.approx(0.3, abs=0.001)
    assert status.timing == {'time_references': len(rows), 'unmapped_estimates': 0}


def test_estimates_sharing_a_burst_stamp_are_each_judged_at_its_read_out():
    timing = TimingConfig(burst_size=4)
    core, rows = _released(timing, 40)
    stamps, times = stamping.decode_time_reference([row[-1] for _, row in rows])
    assert len(set(stamps.tolist())) == 10 and np.all(times == stamps)
    evaluator = EvaluatorCore()
    evaluator.set_model(ModelTruth(core.description()))
    evaluator.add_time_references(stamps, times)
    # a stack that estimates each sample's own tact, stamped with the burst's one stamp
    own = FIG3.quaternion(np.arange(1, 41) * 0.001)
    evaluator.add_estimate(stamps, own)
    judged, errors = evaluator.flush()
    assert judged.tolist() == times.tolist() and evaluator.status().matched == 40
    angle = np.linalg.norm(errors, axis=1).reshape(10, 4)
    assert np.all(angle[:, 3] < 1e-15) and np.all(angle[:, :3] > 1e-6)

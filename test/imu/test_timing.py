"""
The timing fault model against independent references: the clock, bursts, drops, seeding.

Stamps are recomputed here from the clock's definition with Python integers; the drop
chain's share and run length are compared with the two-state chain's exact figures; the
seeding is held to its contract (one stream per term, the IMU error model untouched).
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from qref_ros.checks import Refusal
from qref_ros.core.models import make_model
from qref_ros.imu.sensor_errors import ImuErrorConfig, SensorTermConfig
from qref_ros.imu.timing import TimingConfig, TimingModel
from qref_ros.stream import cdr, stamping
from qref_ros.stream.processors import EmulatorCore

FIG3 = make_model('precession', k1=-0.015, k2=0.025, k3=0.005, xi=0.6, eta=0.8)
START = 1_700_000_000_250_000_000
DT_NS = 1_000_000


@pytest.mark.parametrize('values, name, rule', [
    ({'stamp_jitter': -1e-4}, 'stamp_jitter', 'must be a finite number >= 0 (s)'),
    ({'drop_probability': 1.5}, 'drop_probability', 'must be a probability, 0 to 1'),
    ({'duplicate_probability': -0.1}, 'duplicate_probability', 'a probability, 0 to 1'),
    ({'burst_size': 0}, 'burst_size', 'an integer from 1 to'),
    ({'burst_size': 2.5}, 'burst_size', 'an integer from 1 to'),
    ({'burst_size': True}, 'burst_size', 'an integer from 1 to'),
    ({'drop_burst_length': 0.5}, 'drop_burst_length', 'or a mean run length >= 1'),
    ({'drop_burst_length': 2.0, 'drop_probability': 0.7}, 'drop_probability',
     'drop_burst_length/(1 + drop_burst_length) = 0.666667'),
    ({'delay': float('nan')}, 'delay', 'must be a finite number'),
    ({'clock_drift': 2e5}, 'clock_drift', 'within ±100000 (ppm)'),
    ({'clock_offset': -1e10}, 'clock_offset', 'within ±2147483647 (s'),
    ({'clock_jump_at': -1.0}, 'clock_jump_at', '>= 0 (s)'),
    ({'seed': -3}, 'seed', 'an integer >= 0'),
])
def test_a_bad_value_is_refused_naming_it(values, name, rule):
    with pytest.raises(Refusal) as refused:
        TimingConfig(**values)
    assert refused.value.name == name and rule in str(refused.value), str(refused.value)


def test_an_unknown_key_of_a_section_is_refused():
    with pytest.raises(ValueError, match='timing.jitter is not a timing key'):
        TimingConfig.from_mapping({'jitter': 1e-4})


def _core(timing=None, imu_errors=None, duration=0.2):
    return EmulatorCore(FIG3, 0.001, duration, start_ns=START, timing=timing,
                        imu_errors=imu_errors)


def _all_events(core, batch):
    out, first = [], 1
    while not core.done(first):
        events, taken = core.events(first, batch)
        out += events
        first += len(taken.imu)
    return out


def test_without_faults_each_tact_is_one_event_with_the_bytes_of_its_batch():
    """No timing, or timing whose every fault is off: the messages of batch() at n·Δt."""
    plain = _core().batch(1, 200).messages()
    for timing in (None, TimingConfig(seed=9)):
        events = _all_events(_core(timing), 50)
        assert [e[0] for e in events] == [n * DT_NS for n in range(1, 201)]
        assert [e[1] for e in events] == list(range(1, 201))
        assert [row for e in events for row in e[2]] == plain


def test_events_do_not_depend_on_how_the_run_is_cut_into_batches():
    timing = TimingConfig(seed=4, stamp_jitter=3e-4, drop_probability=0.1,
                          drop_burst_length=3.0, duplicate_probability=0.1, burst_size=3,
                          delay=0.0042, clock_offset=-0.3, clock_drift=40.0,
                          clock_jump_at=0.1, clock_jump=0.02)
    assert _all_events(_core(timing), 50) == _all_events(_core(timing), 7) \
        == _all_events(_core(timing), 200)


def _expected_clock(elapsed_ns: int, timing: TimingConfig) -> int:
    """s(t) − t_0 of the sensor clock's definition, in exact rational arithmetic."""
    drift = Fraction(timing.clock_drift) * Fraction(1, 10 ** 6) * elapsed_ns
    jump = round(Fraction(timing.clock_jump) * 10 ** 9) if elapsed_ns >= round(
        Fraction(timing.clock_jump_at) * 10 ** 9) else 0
    return elapsed_ns + round(Fraction(timing.clock_offset) * 10 ** 9) + round(drift) + jump


def test_stamps_bursts_and_releases_follow_the_clock_definition():
    """Bursts of 4 stamped alike at the read-out; the clock's offset, drift and jump exact."""
    timing = TimingConfig(burst_size=4, delay=0.0123, clock_offset=2.5, clock_drift=150.0,
                          clock_jump_at=0.1, clock_jump=-0.04)
    core = _core(timing, duration=0.203)
    rows = [(due, row) for due, _, rows in _all_events(core, 50) for row in rows
            if row[1] is not None]
    exact = _core(duration=0.203).batch(1, 203)
    assert len(rows) == 203
    expected = []
    for i, (due, row) in enumerate(rows):
        tact = i + 1
        read = min(-(-tact // 4) * 4, 203)  # the end of the burst, or of the run
        stamp = cdr.header_stamp_ns(row[1])
        expected.append(START + _expected_clock(read * DT_NS, timing))
        assert stamp == expected[-1], tact
        assert due == read * DT_NS + 12_300_000
        assert row[1] == stamping.restamp(exact.delta[i], stamp)
        assert row[0] == stamping.restamp(exact.imu[i], stamp) and row[2] is None
        assert stamping.decode_time_reference([row[-1]]) == ([stamp], [START + read * DT_NS])
    # the −40 ms jump at 100 ms makes the samples after it older than those sent before
    late = sum(stamp < max(expected[:i]) for i, stamp in enumerate(expected) if i)
    assert 30 <= late == core.faults.counts.late_samples
    assert core.faults.counts.duplicated_samples == 0


def test_each_term_draws_from_its_own_stream_and_the_error_model_is_untouched():
    jitter = TimingConfig(seed=11, stamp_jitter=2e-4)
    both = TimingConfig(seed=11, stamp_jitter=2e-4, drop_probability=0.2,
                        duplicate_probability=0.3)
    a, b = TimingModel(jitter, DT_NS, None), TimingModel(both, DT_NS, None)
    ra, rb = a.plan(1, 5000, START), b.plan(1, 5000, START)
    stamps = dict(zip(ra.tacts.tolist(), ra.stamp_ns.tolist()))
    assert all(stamps[t] == s for t, s in zip(rb.tacts.tolist(), rb.stamp_ns.tolist()))
    # the documented streams: spawn key (3, 0) the jitter, one normal per read-out; (3, 1)
    # the drops and (3, 2) the duplicates, one uniform per tact
    streams = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(11, spawn_key=(3, t))))
               for t in range(3)]
    jitter = np.rint(2e-4 * 1e9 * streams[0].standard_normal(5000)).astype(np.int64)
    kept = np.flatnonzero(streams[1].random(5000) >= 0.2) + 1
    twice = streams[2].random(5000) < 0.3
    assert ra.stamp_ns.tolist() == (START + np.arange(1, 5001) * DT_NS + jitter).tolist()
    assert rb.tacts.tolist() == np.repeat(kept, 1 + twice[kept - 1]).tolist()
    errors = ImuErrorConfig(seed=11, gyroscope=SensorTermConfig(noise_density=1e-3))
    with_faults = _core(both, errors).batch(1, 200).increment
    np.testing.assert_array_equal(with_faults, _core(None, errors).batch(1, 200).increment)


def test_drops_in_runs_have_the_chains_share_and_mean_length():
    """
    Drop p = 0.05 in runs of mean length L = 4 over 400000 tacts: about 5000 runs.

    A run's length is geometric with mean L and standard deviation √(L(L − 1)) ≈ 3.5, so the
    mean over 5000 runs has a standard error of 0.05 (0.2 is four of them); the share of
    drops is the runs' total over the tacts, its relative standard error about 1.5 % (10 %
    allowed). Independent drops (L = 0) have runs of mean length 1/(1 − p).
    """
    for length, expected_run in ((4.0, 4.0), (0.0, 1 / (1 - 0.05))):
        model = TimingModel(TimingConfig(seed=2, drop_probability=0.05,
                                         drop_burst_length=length), DT_NS, None)
        kept = np.zeros(400_001, dtype=bool)
        kept[model.plan(1, 400_000, START).tacts] = True
        dropped = ~kept[1:]
        edges = np.diff(np.r_[0, dropped.astype(np.int8), 0])
        runs = np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)
        assert runs.mean() == pytest.approx(expected_run, abs=0.2)
        assert dropped.mean() == pytest.approx(0.05, rel=0.1)
        assert model.counts.dropped_samples == dropped.sum()

"""
The emulator's /diagnostics levels (stream.health), rule by rule, from made-up progress.

Times are monotonic nanoseconds; a real-time stream at 100 Hz (Δt = 10 ms, rate factor 1)
reports once a second, its last tact sent just before each report.
"""
from __future__ import annotations

from qref_ros.stream.health import EmulatorHealth, Progress, RATE_TOLERANCE, STALL_S
from qref_ros.stream.status import LEVEL_ERROR, LEVEL_OK, LEVEL_WARN

S = 1_000_000_000


def at(second: float, tacts: int, late: int = 0, **changes) -> Progress:
    """Progress at ``second`` after tact 0, tact ``tacts`` sent at that second."""
    values = {'now_ns': round(second * S) + 5_000_000, 'started': True, 'finished': False,
              'last_sent': (tacts, round(second * S)), 'late_tacts': late, 'overdue_ns': 0,
              'expected_rate_hz': 100.0}
    values.update(changes)
    return Progress(**values)


def judged(*reports: Progress):
    health = EmulatorHealth()
    return [health.judge(report) for report in reports]


def test_on_schedule_is_ok_and_the_rate_is_exact():
    first, second, third = judged(at(0.0, 0, started=False), at(1.0, 100), at(2.0, 200))
    assert (first.level, first.message) == (LEVEL_OK, 'waiting for tact 0')
    assert second.level == LEVEL_OK and second.message == 'publishing'
    assert third.level == LEVEL_OK and third.rate_hz == 100.0
    assert third.message == 'publishing at 100 Hz'


def test_a_late_tact_warns_for_its_window_only():
    reports = judged(at(1.0, 100), at(2.0, 200, late=3), at(3.0, 300, late=3))
    assert [r.level for r in reports] == [LEVEL_OK, LEVEL_WARN, LEVEL_OK]
    assert reports[1].late_in_window == 3 and 'late by more than one tact' in reports[1].message


def test_a_rate_off_by_more_than_the_tolerance_warns():
    slow = 100 * (1 - 2 * RATE_TOLERANCE)
    within = 100 * (1 - RATE_TOLERANCE / 2)
    two = 100 + round(slow)
    reports = judged(at(1.0, 100), at(2.0, two), at(3.0, two + round(within)))
    assert [r.level for r in reports] == [LEVEL_OK, LEVEL_WARN, LEVEL_OK]
    assert 'expected 100 Hz' in reports[1].message


def test_a_rate_factor_change_is_not_judged_over_its_window():
    reports = judged(at(1.0, 100), at(2.0, 300, expected_rate_hz=200.0),
                     at(3.0, 500, expected_rate_hz=200.0), at(4.0, 600, expected_rate_hz=200.0))
    assert [r.level for r in reports] == [LEVEL_OK, LEVEL_OK, LEVEL_OK, LEVEL_WARN]


def test_fast_mode_has_no_rate_target():
    reports = judged(at(1.0, 100, expected_rate_hz=0.0), at(2.0, 100000, expected_rate_hz=0.0))
    assert [r.level for r in reports] == [LEVEL_OK, LEVEL_OK]


def test_a_stall_an_error_and_a_stop_are_errors_a_finish_is_not():
    stall = round(STALL_S * S) + 1
    reports = judged(at(1.0, 100), at(2.0, 100, overdue_ns=stall))
    assert reports[1].level == LEVEL_ERROR and reports[1].message.startswith('stalled')
    assert judged(at(1.0, 100, overdue_ns=stall - 2))[0].level == LEVEL_OK
    failed = judged(at(1.0, 50, error='realtime publishing failed: OSError()'))[0]
    assert (failed.level, failed.message) == (LEVEL_ERROR, 'realtime publishing failed: OSError()')
    stopped = judged(at(1.0, 100), at(1.5, 150, stopped=True))[1]
    assert (stopped.level, stopped.message) == (LEVEL_ERROR, 'stopped after 150 tacts')
    finished = judged(at(1.0, 100), at(2.0, 200, finished=True, stopped=True))[1]
    assert (finished.level, finished.message) == (LEVEL_OK, 'finished: 200 tacts')

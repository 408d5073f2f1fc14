"""
The emulator's health on /diagnostics: achieved rate, late tacts, stalls, and their level.

Judged once per report (1 Hz) from the publishing loop's progress since the previous report,
as diagnostic_updater's FrequencyStatus and TimeStampStatus judge theirs (docs/nodes.md,
"/diagnostics"); the first rule that applies gives the level:

1. ERROR: publishing failed, or the node stops before its planned end (an unbounded run
   always does).
2. OK: waiting for tact 0; finished.
3. ERROR: stalled, a tact overdue by more than STALL_S (real time) or no tact for STALL_S (fast).
4. WARN: a tact of the last window went out more than one tact period (Δt/rate_factor) after
   it was due.
5. WARN, real time: the rate achieved over the window is off rate_factor/Δt by more than
   RATE_TOLERANCE (not judged over a window in which rate_factor changed).
6. OK: publishing.

The rate achieved is measured between the send times of the last tact before each report,
(n₂ − n₁)/(s₂ − s₁), so it is exact for a stream on schedule whatever Δt and the window.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

from qref_ros.stream.status import LEVEL_ERROR, LEVEL_OK, LEVEL_WARN

RATE_TOLERANCE = 0.1
"""Relative rate error that WARNs (diagnostic_updater's FrequencyStatusParam default)."""
STALL_S = 1.0
"""A tact overdue this long (real time), or this long without one (fast): ERROR."""


@dataclass(frozen=True)
class Progress:
    """Where the publishing loop stands at a report (monotonic ns throughout)."""

    now_ns: int
    started: bool
    """Tact 0 went out."""
    finished: bool
    """Every planned tact went out."""
    last_sent: Tuple[int, int]
    """(tact index, send time) of the last tact published; (0, tact 0's time) at first."""
    late_tacts: int
    """Tacts so far that went out more than one tact period after their due time."""
    overdue_ns: int
    """Real time: now − the due time of the next tact; fast: now − the last send."""
    expected_rate_hz: float = 0.0
    """rate_factor/Δt in real time; 0 in fast mode (no target)."""
    error: str = ''
    """Why publishing failed, if it did."""
    stopped: bool = False
    """The node is closing before ``finished``."""


@dataclass(frozen=True)
class Health:
    """One judgement: level, message, and the figures it rests on."""

    level: int
    message: str
    rate_hz: float
    """Tacts per wall second over the last window (the previous value when none went out)."""
    late_in_window: int


class EmulatorHealth:
    """Judges successive reports of one run (it keeps the previous report's progress)."""

    def __init__(self, tolerance: float = RATE_TOLERANCE, stall_s: float = STALL_S) -> None:
        self.tolerance = tolerance
        self.stall_ns = round(stall_s * 1e9)
        self._last: Optional[Progress] = None
        self.rate_hz = 0.0

    def judge(self, now: Progress) -> Health:
        """Return the level of ``now`` against the previous report; remember ``now``."""
        before = self._last
        late = now.late_tacts - (before.late_tacts if before is not None else 0)
        rate_known = False
        if before is not None and before.started and now.last_sent[0] > before.last_sent[0] \
                and now.last_sent[1] > before.last_sent[1]:
            self.rate_hz = ((now.last_sent[0] - before.last_sent[0]) * 1e9
                            / (now.last_sent[1] - before.last_sent[1]))
            rate_known = before.expected_rate_hz == now.expected_rate_hz
        self._last = now
        level, message = self._level(now, late, rate_known)
        return Health(level, message, self.rate_hz, late)

    def _level(self, now: Progress, late: int, rate_known: bool) -> Tuple[int, str]:
        tacts = now.last_sent[0]
        if now.error:
            return LEVEL_ERROR, now.error
        if now.stopped and not now.finished:
            return LEVEL_ERROR, f'stopped after {tacts} tacts'
        if not now.started:
            return LEVEL_OK, 'waiting for tact 0'
        if now.finished:
            return LEVEL_OK, f'finished: {tacts} tacts'
        if now.overdue_ns > self.stall_ns:
            what = ('tact overdue by' if now.expected_rate_hz else 'no tact for')
            return LEVEL_ERROR, f'stalled: {what} {now.overdue_ns * 1e-9:.3g} s'
        if late:
            return LEVEL_WARN, f'{late} tacts late by more than one tact period'
        expected = now.expected_rate_hz
        if rate_known and expected and abs(self.rate_hz - expected) > self.tolerance * expected:
            return LEVEL_WARN, f'rate {self.rate_hz:.6g} Hz, expected {expected:.6g} Hz'
        return LEVEL_OK, (f'publishing at {self.rate_hz:.6g} Hz' if self.rate_hz
                          else 'publishing')

"""
Live drift evaluation: estimate and truth matched by exact stamp, drift fitted as they come.

Both streams are buffered by stamp up to ``buffer_limit`` entries each; an entry pushed out
unmatched is counted, never silently dropped. A restart of the truth stream (a stamp jump of at
least ``restart_after_ns``, see StampTracker) starts a new fit segment.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Dict, Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from qref_ros.core.drift import check_frame, DriftAccumulator, error_vector, RAD_S_TO_DEG_H
from qref_ros.core.sequence import RESTART, StampTracker

Match = Tuple[int, NDArray[np.float64]]
"""(stamp ns, error vector φ rad) of one matched pair."""


@dataclass
class StampMatcher:
    """Pairs Λ_est and Λ_ref of equal stamps and accumulates the drift fit of the segment."""

    frame: str = 'inertial'
    buffer_limit: int = 10000
    restart_after_ns: int = 1_000_000_000
    truth: 'OrderedDict[int, NDArray[np.float64]]' = field(default_factory=OrderedDict)
    estimate: 'OrderedDict[int, NDArray[np.float64]]' = field(default_factory=OrderedDict)
    matched: int = 0
    unmatched_truth: int = 0
    unmatched_estimate: int = 0
    restarts: int = 0

    def __post_init__(self) -> None:
        check_frame(self.frame)
        self.truth_tracker = StampTracker(restart_after_ns=self.restart_after_ns)
        self.estimate_tracker = StampTracker(restart_after_ns=self.restart_after_ns)
        self._new_segment()

    def _new_segment(self) -> None:
        self.accumulator = DriftAccumulator()
        self.segment_start_ns: Optional[int] = None
        self.last_error = np.zeros(3)

    def add_truth(self, stamp_ns: int, q: NDArray[np.float64]) -> Optional[Match]:
        """Take Λ_ref(stamp); return the match if its estimate is already here."""
        if self.truth_tracker.classify(stamp_ns) == RESTART:
            self.restarts += 1
            self.unmatched_estimate += len(self.estimate)
            self.estimate.clear()
            self._new_segment()
        partner = self.estimate.pop(stamp_ns, None)
        if partner is None:
            self._store(self.truth, stamp_ns, q, 'unmatched_truth')
            return None
        return self._match(stamp_ns, partner, q)

    def add_estimate(self, stamp_ns: int, q: NDArray[np.float64]) -> Optional[Match]:
        """Take Λ_est(stamp); return the match if its truth is already here."""
        self.estimate_tracker.classify(stamp_ns)
        partner = self.truth.pop(stamp_ns, None)
        if partner is None:
            self._store(self.estimate, stamp_ns, q, 'unmatched_estimate')
            return None
        return self._match(stamp_ns, q, partner)

    def _store(self, buffer: 'OrderedDict[int, NDArray[np.float64]]', stamp_ns: int,
               q: NDArray[np.float64], counter: str) -> None:
        buffer[stamp_ns] = q
        while len(buffer) > self.buffer_limit:
            buffer.popitem(last=False)
            setattr(self, counter, getattr(self, counter) + 1)

    def _match(self, stamp_ns: int, q_est: NDArray[np.float64],
               q_ref: NDArray[np.float64]) -> Match:
        error = error_vector(q_est, q_ref, self.frame)
        if self.segment_start_ns is None:
            self.segment_start_ns = stamp_ns
        t = (stamp_ns - self.segment_start_ns) * 1e-9
        self.accumulator.add(np.array([t]), error[None, :])
        self.matched += 1
        self.last_error = error
        return stamp_ns, error

    def status(self) -> Dict[str, float]:
        """
        Drift rate of the segment, largest error and counts.

        A truth waiting for its estimate is pending, not unmatched, until it is pushed out of
        the buffer or the run ends.
        """
        result: Dict[str, float] = {
            'matched': self.matched, 'unmatched_truth': self.unmatched_truth,
            'unmatched_estimate': self.unmatched_estimate, 'pending_truth': len(self.truth),
            'pending_estimate': len(self.estimate), 'restarts': self.restarts,
            'missing_truth_tacts': self.truth_tracker.missing,
            'missing_estimate_tacts': self.estimate_tracker.missing,
            'segment_samples': self.accumulator.count,
        }
        if self.accumulator.count >= 2:
            slope, _ = self.accumulator.fit()
            result.update({f'drift_rate_{axis}_rad_s': float(s) for axis, s in zip('xyz', slope)})
            result['drift_rate_deg_h'] = float(np.linalg.norm(slope)) * RAD_S_TO_DEG_H
            result['max_error_rad'] = float(np.sqrt(self.accumulator.sums[9]))
        return result

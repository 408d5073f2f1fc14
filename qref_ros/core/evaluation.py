"""
Live drift evaluation: estimate and truth matched by exact stamp, drift fitted as they come.

Both streams are buffered by stamp up to ``buffer_limit`` entries each; an entry pushed out
unmatched is counted, never silently dropped. Matched pairs wait in a batch until ``flush``,
which computes their error vectors together (vectorised) and adds them to the fit. A restart of
the truth stream (StampTracker) starts a new fit segment.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from qref_ros.core.drift import check_frame, DriftAccumulator, error_vector, RAD_S_TO_DEG_H
from qref_ros.core.sequence import RESTART, StampTracker

Matches = Tuple[NDArray[np.int64], NDArray[np.float64]]
"""Stamps (k,) in ns and error vectors φ (k, 3) in rad of matched pairs, in match order."""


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
        self._batch: List[Tuple[int, NDArray[np.float64], NDArray[np.float64]]] = []
        self._done: List[Matches] = []
        self._new_segment()

    def _new_segment(self) -> None:
        self.accumulator = DriftAccumulator()
        self.segment_start_ns: Optional[int] = None
        self.last_error = np.zeros(3)

    def add_truth(self, stamp_ns: int, q: NDArray[np.float64]) -> None:
        """Take Λ_ref(stamp); pair it with its estimate if that is already here."""
        if self.truth_tracker.classify(stamp_ns) == RESTART:
            self.restarts += 1
            self.unmatched_estimate += len(self.estimate)
            self.estimate.clear()
            self._done.append(self._evaluate())
            self._new_segment()
        partner = self.estimate.pop(stamp_ns, None)
        if partner is None:
            self._store(self.truth, stamp_ns, q, 'unmatched_truth')
        else:
            self._batch.append((stamp_ns, partner, q))
            self.matched += 1

    def add_estimate(self, stamp_ns: int, q: NDArray[np.float64]) -> None:
        """Take Λ_est(stamp); pair it with its truth if that is already here."""
        self.estimate_tracker.classify(stamp_ns)
        partner = self.truth.pop(stamp_ns, None)
        if partner is None:
            self._store(self.estimate, stamp_ns, q, 'unmatched_estimate')
        else:
            self._batch.append((stamp_ns, q, partner))
            self.matched += 1

    def flush(self) -> Matches:
        """Evaluate the pairs matched since the last flush; return their stamps and errors."""
        done = [*self._done, self._evaluate()]
        self._done = []
        return (np.concatenate([s for s, _ in done]),
                np.concatenate([e for _, e in done]).reshape(-1, 3))

    def _store(self, buffer: 'OrderedDict[int, NDArray[np.float64]]', stamp_ns: int,
               q: NDArray[np.float64], counter: str) -> None:
        buffer[stamp_ns] = q
        while len(buffer) > self.buffer_limit:
            buffer.popitem(last=False)
            setattr(self, counter, getattr(self, counter) + 1)

    def _evaluate(self) -> Matches:
        """Error vectors of the batch, added to the current segment's fit."""
        batch, self._batch = self._batch, []
        if not batch:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        stamps = np.array([b[0] for b in batch], dtype=np.int64)
        errors = error_vector(np.array([b[1] for b in batch]), np.array([b[2] for b in batch]),
                              self.frame)
        if self.segment_start_ns is None:
            self.segment_start_ns = int(stamps[0])
        self.accumulator.add((stamps - self.segment_start_ns) * 1e-9, errors)
        self.last_error = errors[-1]
        return stamps, errors

    def status(self) -> Dict[str, float]:
        """
        Drift rate of the segment, largest error and counts.

        A truth waiting for its estimate is pending, not unmatched, until it is pushed out of
        the buffer or the run ends. Pairs not yet flushed are evaluated first (and handed out
        by the next ``flush``).
        """
        self._done.append(self._evaluate())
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

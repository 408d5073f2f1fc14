"""
EvaluatorCore: estimate and truth matched by exact stamp, the drift fitted as they come.

Both streams are buffered by stamp up to ``buffer_limit`` entries each; an entry pushed out
unmatched is counted, never silently dropped. Matched pairs wait in a batch until ``flush``,
which computes their error vectors together (vectorised) and adds them to the fit. A restart of
the truth stream (StampTracker) starts a new fit segment. ``status`` is the one drift status,
published live on drift/status and written by ``qref record`` alike.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Dict, List, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qref_ros.core import cdr
from qref_ros.core.drift import check_frame, DriftAccumulator, error_vector, RAD_S_TO_DEG_H
from qref_ros.core.sequence import RESTART, StampTracker
from qref_ros.core.status import DRIFT_KEYS, EvaluatorStatus
from qref_ros.core.timegrid import NS_PER_S

Matches = Tuple[NDArray[np.int64], NDArray[np.float64]]
"""Stamps (k,) in ns and error vectors φ (k, 3) in rad of matched pairs, in match order."""
Buffer = 'OrderedDict[int, NDArray[np.float64]]'


class EvaluatorCore:
    """Pairs Λ_est and Λ_ref of equal stamps and accumulates the drift fit of the segment."""

    def __init__(self, frame: str = 'inertial', buffer_limit: int = 10000,
                 restart_after_ns: int = NS_PER_S) -> None:
        self.frame = check_frame(frame)
        self.buffer_limit = int(buffer_limit)
        self.truth: Buffer = OrderedDict()
        self.estimate: Buffer = OrderedDict()
        self.matched = 0
        self.unmatched_truth = 0
        self.unmatched_estimate = 0
        self.restarts = 0
        self.truth_tracker = StampTracker(restart_after_ns=restart_after_ns)
        self.estimate_tracker = StampTracker(restart_after_ns=restart_after_ns)
        self._batch: List[Tuple[NDArray[np.int64], NDArray[np.float64],
                                NDArray[np.float64]]] = []
        self._done: List[Matches] = []
        self._new_segment()

    def _new_segment(self) -> None:
        self.accumulator = DriftAccumulator()
        self.segment_start_ns: Optional[int] = None

    @property
    def last_truth_ns(self) -> Optional[int]:
        """Stamp of the latest truth in sequence, None before the first."""
        return self.truth_tracker.last_ns

    def add_truth(self, stamps_ns: ArrayLike, quaternions: ArrayLike) -> None:
        """Take Λ_ref (n, 4) at ``stamps_ns`` (n,); pair each with its estimate if it is here."""
        stamps = np.asarray(stamps_ns, dtype=np.int64).tolist()
        q = np.asarray(quaternions, dtype=float).reshape(-1, 4)
        kinds = self.truth_tracker.classify_all(stamps)
        if kinds is None and not self.estimate:  # in sequence, nothing waits: buffer them
            self.truth.update(zip(stamps, q))
            self._trim(self.truth, 'unmatched_truth')
            return
        for i, stamp in enumerate(stamps):
            if kinds is not None and kinds[i] == RESTART:
                self.restarts += 1
                self.unmatched_estimate += len(self.estimate)
                self.estimate.clear()
                self._done.append(self._evaluate())
                self._new_segment()
            partner = self.estimate.pop(stamp, None) if self.estimate else None
            if partner is None:
                self.truth[stamp] = q[i]
                self._trim(self.truth, 'unmatched_truth')
            else:
                self._pair([stamp], partner[None], q[i][None])

    def add_estimate(self, stamps_ns: ArrayLike, quaternions: ArrayLike) -> None:
        """Take Λ_est (n, 4) at ``stamps_ns`` (n,); pair each with its truth if it is here."""
        stamps = np.asarray(stamps_ns, dtype=np.int64).tolist()
        q = np.asarray(quaternions, dtype=float).reshape(-1, 4)
        self.estimate_tracker.classify_all(stamps)
        partners = [self.truth.pop(stamp, None) for stamp in stamps]
        found = [i for i, p in enumerate(partners) if p is not None]
        if found:
            self._pair([stamps[i] for i in found], q[found],
                       np.array([partners[i] for i in found]))
        if len(found) < len(stamps):
            for i, p in enumerate(partners):
                if p is None:
                    self.estimate[stamps[i]] = q[i]
            self._trim(self.estimate, 'unmatched_estimate')

    def _pair(self, stamps: List[int], estimates: NDArray[np.float64],
              truths: NDArray[np.float64]) -> None:
        self._batch.append((np.array(stamps, dtype=np.int64), estimates, truths))
        self.matched += len(stamps)

    def flush(self) -> Matches:
        """Evaluate the pairs matched since the last flush; return their stamps and errors."""
        done = [*self._done, self._evaluate()]
        self._done = []
        return (np.concatenate([s for s, _ in done]),
                np.concatenate([e for _, e in done]).reshape(-1, 3))

    def error_messages(self, matches: Matches) -> List[bytes]:
        """drift/error (geometry_msgs/Vector3Stamped, φ in rad, frame = the error frame)."""
        stamps, errors = matches
        return cdr.encode_vector3_stamped(stamps, self.frame, errors)

    def _trim(self, buffer: Buffer, counter: str) -> None:
        """Push the oldest entries out of a full buffer, counting them as unmatched."""
        excess = len(buffer) - self.buffer_limit
        for _ in range(max(0, excess)):
            buffer.popitem(last=False)
        if excess > 0:
            setattr(self, counter, getattr(self, counter) + excess)

    def _evaluate(self) -> Matches:
        """Error vectors of the batch, added to the current segment's fit."""
        batch, self._batch = self._batch, []
        if not batch:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        stamps = np.concatenate([b[0] for b in batch])
        errors = error_vector(np.concatenate([b[1] for b in batch]),
                              np.concatenate([b[2] for b in batch]), self.frame)
        if self.segment_start_ns is None:
            self.segment_start_ns = int(stamps[0])
        self.accumulator.add((stamps - self.segment_start_ns) * 1e-9, errors)
        return stamps, errors

    def status(self, recorded: Optional[Dict[str, int]] = None,
               publishers: Optional[Dict[str, int]] = None) -> EvaluatorStatus:
        """
        Drift rate of the segment, largest error and counts.

        A truth waiting for its estimate is pending, not unmatched, until it is pushed out of
        the buffer or the run ends. Pairs not yet flushed are evaluated first (and handed out
        by the next ``flush``).
        """
        self._done.append(self._evaluate())
        status = EvaluatorStatus(
            matched=self.matched, unmatched_truth=self.unmatched_truth,
            unmatched_estimate=self.unmatched_estimate, pending_truth=len(self.truth),
            pending_estimate=len(self.estimate), restarts=self.restarts,
            missing_truth_tacts=self.truth_tracker.missing,
            missing_estimate_tacts=self.estimate_tracker.missing,
            segment_samples=self.accumulator.count,
            recorded=dict(recorded or {}), publishers=dict(publishers or {}))
        if self.accumulator.count >= 2:
            slope, _ = self.accumulator.fit()
            values = [*(float(s) for s in slope), float(np.linalg.norm(slope)) * RAD_S_TO_DEG_H,
                      float(np.sqrt(self.accumulator.sums[9]))]
            status.drift = dict(zip(DRIFT_KEYS, values))
        return status

"""
EvaluatorCore: any estimate judged against the exact truth, the drift fitted as it comes.

The truth of an estimate is the truth message of the same stamp when there is one (our
integrator's estimates, at the tacts), else the model at the estimate's own stamp
(core.reference.ModelTruth, from the run description): an estimator at another rate, between
tacts or stamped by its own clock is judged exactly. ``reference`` chooses: ``auto`` (the
default: a stamp on the tact grid waits for its truth message, any other is computed),
``stamp`` (truth messages only) or ``model`` (always computed). Buffers are bounded by
``buffer_limit``; an entry pushed out unmatched is counted, never silently dropped. Matched
pairs wait until ``flush``, which aligns the estimates (core.reference.Alignment), computes
the error vectors and adds them to the fit; their tilt and heading wait for ``status`` (or
SPLIT_ROWS pairs), because numpy's fixed cost per call made them a large share of the live
consumers' CPU when computed per 10 ms batch (the same values: each row is computed alike in
any batch, test_evaluator checks it bit for bit). A restart of the truth stream starts a new fit
segment. ``status`` is the one drift status, published live on drift/status and written by
``qref record`` alike.

Under timing faults (the run description says so, or time references come) the estimate's
stamp is a sensor stamp: ``add_time_references`` pairs each sensor stamp with the true
instant it stands for (imu/time_reference), and every estimate is judged against the model at
the true instant of its stamp, the latest pairing of that stamp (docs/conventions.md,
"Timing faults"); one whose stamp has not been paired yet waits for it. Its latency is
arrival − (that instant + the configured delay): the stack's own, not the fault's.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import refuse
from qref_ros.core.drift import (check_frame, DriftAccumulator, error_vector, RAD_S_TO_DEG_H,
                                 tilt_heading)
from qref_ros.core.reference import Alignment, ModelTruth
from qref_ros.core.timegrid import NS_PER_S
from qref_ros.stream import cdr
from qref_ros.stream.lateness import LatenessStats
from qref_ros.stream.sequence import DUPLICATE, RESTART, StampTracker
from qref_ros.stream.status import ATTITUDE_KEYS, DRIFT_KEYS, EvaluatorStatus, LATENCY_KEYS

Matches = Tuple[NDArray[np.int64], NDArray[np.float64]]
"""Stamps (k,) in ns and error vectors φ (k, 3) in rad of matched pairs, in match order."""
Buffer = 'OrderedDict[int, NDArray[np.float64]]'
REFERENCES = ('auto', 'stamp', 'model')
SPLIT_ROWS = 4096
"""Pairs whose tilt and heading are computed at once at the latest (bounds what waits)."""


class EvaluatorCore:
    """Pairs each Λ_est with its Λ_ref and accumulates the drift fit of the segment."""

    def __init__(self, frame: str = 'inertial', buffer_limit: int = 10000,
                 restart_after_ns: int = NS_PER_S, *, reference: str = 'auto',
                 alignment: str = 'none') -> None:
        self.frame = check_frame(frame)
        if reference not in REFERENCES:
            raise refuse('reference', reference, f'must be one of {", ".join(REFERENCES)}')
        self.reference = reference
        self.alignment = Alignment(alignment)
        self.model: Optional[ModelTruth] = None
        self.buffer_limit = int(buffer_limit)
        self.truth: Buffer = OrderedDict()
        self.estimate: Buffer = OrderedDict()
        self.matched = self.unmatched_truth = self.unmatched_estimate = self.restarts = 0
        self.estimates = self.outside_span = 0
        self.last_outside_ns = 0
        self.latency = LatenessStats()
        self.truth_tracker = StampTracker(restart_after_ns=restart_after_ns)
        self.estimate_tracker = StampTracker(restart_after_ns=restart_after_ns)
        self._batch: List[Tuple[NDArray[np.int64], NDArray[np.float64],
                                NDArray[np.float64]]] = []
        self._done: List[Matches] = []
        self._split = np.zeros(5)
        """Last tilt, max tilt, last heading, max |heading|, max error angle (rad)."""
        self._unsplit: List[Tuple[NDArray[np.float64], NDArray[np.float64],
                                  NDArray[np.float64]]] = []
        """Aligned estimates, truths and error vectors not yet in ``_split``."""
        self._unsplit_rows = 0
        self._first_ns: Optional[int] = None
        self.timed = False
        """Estimates carry sensor stamps, judged at the true instant paired with them."""
        self.delay_ns = 0
        self.stamp_times: 'OrderedDict[int, int]' = OrderedDict()
        """Sensor stamp → the true instant it stands for (the latest pairing), ns."""
        self.unmapped: 'OrderedDict[int, List[Tuple[NDArray[np.float64], Optional[int]]]]' = \
            OrderedDict()
        """Estimates (and arrivals) whose stamp has no pairing yet, by stamp."""
        self.time_references = 0
        self._new_segment()

    def _new_segment(self) -> None:
        self.accumulator = DriftAccumulator()
        self.segment_start_ns: Optional[int] = None

    @property
    def last_truth_ns(self) -> Optional[int]:
        """Stamp of the latest truth in sequence, None before the first."""
        return self.truth_tracker.last_ns

    def set_model(self, model: ModelTruth) -> None:
        """Take the model the truth can be computed from; judge the estimates that waited."""
        self.model = model
        timing = model.description.timing
        if timing is not None:
            self.delay_ns = round(float(timing.get('delay', 0.0)) * NS_PER_S)
            self._timed()
        if self.timed:
            self._judge_timed(list(self.unmapped))
            return
        if self.reference != 'stamp' and self.estimate:
            stamps, estimates = list(self.estimate), list(self.estimate.values())
            self.estimate.clear()
            self._by_model(stamps, np.array(estimates))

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

    def _timed(self) -> None:
        """Judge by the pairings from now on; estimates that waited for a truth wait for one."""
        if not self.timed:
            self.timed = True
            for stamp, q in self.estimate.items():
                self.unmapped.setdefault(stamp, []).append((q, None))
            self.estimate.clear()

    def add_time_references(self, stamps_ns: ArrayLike, true_ns: ArrayLike) -> None:
        """Pair sensor stamps (n,) with the true instants (n,) they stand for; judge who waited."""
        self._timed()
        stamps = np.asarray(stamps_ns, dtype=np.int64).tolist()
        times = np.asarray(true_ns, dtype=np.int64).tolist()
        self.time_references += len(stamps)
        for stamp, t in zip(stamps, times):
            self.stamp_times[stamp] = t
            self.stamp_times.move_to_end(stamp)
        while len(self.stamp_times) > self.buffer_limit:
            self.stamp_times.popitem(last=False)
        self._judge_timed([s for s in dict.fromkeys(stamps) if s in self.unmapped])

    def _judge_timed(self, stamps: Sequence[int]) -> None:
        """Judge the waiting estimates of ``stamps`` that can be now (paired, model known)."""
        if self.model is None:
            return
        rows: List[Tuple[int, NDArray[np.float64], Optional[int]]] = []
        for stamp in stamps:
            t = self.stamp_times.get(stamp)
            if t is not None and stamp in self.unmapped:
                rows += [(t, q, arrival) for q, arrival in self.unmapped.pop(stamp)]
        if not rows:
            return
        times = np.array([r[0] for r in rows], dtype=np.int64)
        off = self.model.outside(times)
        inside = np.flatnonzero(off == 0)
        if inside.size < len(rows):
            self.outside_span += len(rows) - inside.size
            self.last_outside_ns = int(off[off != 0][-1])
        for i in inside.tolist():
            if rows[i][2] is not None:
                self.latency.add(rows[i][2] - rows[i][0] - self.delay_ns)
        if inside.size:
            chosen = times[inside]
            if self._first_ns is None:
                self._first_ns = int(chosen[0])
            self.estimate_tracker.classify_all(chosen.tolist())
            self._pair(chosen.tolist(), np.array([rows[i][1] for i in inside.tolist()]),
                       self.model.at(chosen))

    def _add_timed(self, stamps: List[int], q: NDArray[np.float64],
                   received_ns: Optional[Sequence[int]]) -> None:
        arrivals: List[Optional[int]] = (list(np.asarray(received_ns, dtype=np.int64).tolist())
                                         if received_ns is not None else [None] * len(stamps))
        for stamp, row, arrival in zip(stamps, q, arrivals):
            self.unmapped.setdefault(stamp, []).append((row, arrival))
        excess = len(self.unmapped) - self.buffer_limit
        for _ in range(max(0, excess)):
            self.unmatched_estimate += len(self.unmapped.popitem(last=False)[1])
        self._judge_timed(list(dict.fromkeys(stamps)))

    def add_estimate(self, stamps_ns: ArrayLike, quaternions: ArrayLike,
                     received_ns: Optional[Sequence[int]] = None) -> None:
        """
        Take Λ_est (n, 4) at ``stamps_ns`` (n,); pair each with its truth.

        ``received_ns``: the arrival of each (wall ns), if known; the latency is arrival −
        stamp (under timing faults: arrival − the stamp's true instant − the delay).
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64).tolist()
        q = np.asarray(quaternions, dtype=float).reshape(-1, 4)
        self.estimates += len(stamps)
        if self.timed:
            self._add_timed(stamps, q, received_ns)
            return
        if stamps and self._first_ns is None:
            self._first_ns = stamps[0]
        if received_ns is not None:
            judged = (np.ones(len(stamps), dtype=bool) if self.model is None
                      else self.model.outside(stamps) == 0)
            for stamp, arrival, inside in zip(
                    stamps, np.asarray(received_ns, dtype=np.int64).tolist(), judged):
                if inside:  # one stamped outside the span is a clock mismatch, not a delay
                    self.latency.add(arrival - stamp)
        self.estimate_tracker.classify_all(stamps)
        if self.reference == 'model':
            self._by_model(stamps, q)
            return
        partners = [self.truth.pop(stamp, None) for stamp in stamps]
        found = [i for i, p in enumerate(partners) if p is not None]
        if found:
            self._pair([stamps[i] for i in found], q[found],
                       np.array([partners[i] for i in found]))
        waiting = [i for i, p in enumerate(partners) if p is None]
        computed = [i for i in waiting if self._computed(stamps[i])]
        if computed:
            self._by_model([stamps[i] for i in computed], q[computed])
        for i in sorted(set(waiting) - set(computed)):
            self.estimate[stamps[i]] = q[i]
        self._trim(self.estimate, 'unmatched_estimate')

    def _computed(self, stamp: int) -> bool:
        """Whether an estimate without a truth message is judged by the model now (auto)."""
        if self.reference != 'auto' or self.model is None:
            return False
        off_grid = (stamp - self.model.start_ns) % self.model.dt_ns != 0
        return off_grid or bool(self.model.outside([stamp])[0])

    def _by_model(self, stamps: List[int], estimates: NDArray[np.float64]) -> None:
        """Pair estimates with the model's truth at their stamps; refuse those off its span."""
        if self.model is None:
            for stamp, q in zip(stamps, estimates):
                self.estimate[stamp] = q
            self._trim(self.estimate, 'unmatched_estimate')
            return
        off = self.model.outside(stamps)
        inside = np.flatnonzero(off == 0)
        if inside.size < len(stamps):
            self.outside_span += len(stamps) - inside.size
            self.last_outside_ns = int(off[off != 0][-1])
        if inside.size:
            chosen = np.asarray(stamps, dtype=np.int64)[inside]
            self._pair(chosen.tolist(), estimates[inside], self.model.at(chosen))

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
        """Align and take the error vectors of the batch; add them to the fit."""
        batch, self._batch = self._batch, []
        if not batch:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        stamps = np.concatenate([b[0] for b in batch])
        truths = np.concatenate([b[2] for b in batch])
        estimates = self.alignment.apply(np.concatenate([b[1] for b in batch]), truths)
        errors = error_vector(estimates, truths, self.frame)
        self._unsplit.append((estimates, truths, errors))
        self._unsplit_rows += len(stamps)
        if self._unsplit_rows >= SPLIT_ROWS:
            self._update_split()
        if self.segment_start_ns is None:
            self.segment_start_ns = int(stamps[0])
        self.accumulator.add((stamps - self.segment_start_ns) * 1e-9, errors)
        return stamps, errors

    def _update_split(self) -> None:
        """Tilt, heading and error angle of the pairs evaluated since the last update."""
        if not self._unsplit:
            return
        estimates, truths, errors = (np.concatenate(parts) for parts in zip(*self._unsplit))
        self._unsplit, self._unsplit_rows = [], 0
        tilt, heading = tilt_heading(estimates, truths)
        split = self._split
        split[0], split[2] = tilt[-1], heading[-1]
        split[1] = max(split[1], float(tilt.max()))
        split[3] = max(split[3], float(np.abs(heading).max()))
        split[4] = max(split[4], float(np.sqrt(np.max(np.einsum('ij,ij->i', errors, errors)))))

    def status(self, recorded: Optional[Dict[str, int]] = None,
               publishers: Optional[Dict[str, int]] = None) -> EvaluatorStatus:
        """
        Drift rate of the segment, the error split, latency and counts.

        A truth waiting for its estimate is pending, not unmatched, until it is pushed out of
        the buffer or the run ends. Pairs not yet flushed are evaluated first (and handed out
        by the next ``flush``).
        """
        self._done.append(self._evaluate())
        self._update_split()
        status = EvaluatorStatus(
            matched=self.matched, unmatched_truth=self.unmatched_truth,
            unmatched_estimate=self.unmatched_estimate, pending_truth=len(self.truth),
            pending_estimate=len(self.estimate) + sum(map(len, self.unmapped.values())),
            restarts=self.restarts,
            missing_truth_tacts=self.truth_tracker.missing,
            missing_estimate_tacts=self.estimate_tracker.missing,
            segment_samples=self.accumulator.count, estimates=self.estimates,
            outside_span=self.outside_span,
            duplicate_estimates=self.estimate_tracker.counts[DUPLICATE],
            outside_span_offset_s=self.last_outside_ns * 1e-9,
            recorded=dict(recorded or {}), publishers=dict(publishers or {}))
        if self.accumulator.can_fit():
            slope, _ = self.accumulator.fit()
            values = [*(float(s) for s in slope), float(np.linalg.norm(slope)) * RAD_S_TO_DEG_H,
                      float(np.sqrt(self.accumulator.sums[9]))]
            status.drift = dict(zip(DRIFT_KEYS, values))
        if self.matched:
            last = self.estimate_tracker.last_ns
            span_s = (last - self._first_ns) * 1e-9 if last and self._first_ns else 0.0
            rate = (self.estimates - 1) / span_s if span_s > 0 else 0.0
            status.attitude = dict(zip(ATTITUDE_KEYS, [*map(float, self._split), rate]))
        if self.timed:
            status.timing = {'time_references': self.time_references,
                             'unmapped_estimates': sum(map(len, self.unmapped.values()))}
        if self.latency.count:
            status.latency = dict(zip(LATENCY_KEYS, (self.latency.percentile_ns(50) / 1e6,
                                                     self.latency.percentile_ns(99) / 1e6,
                                                     self.latency.max_ns / 1e6)))
        return status

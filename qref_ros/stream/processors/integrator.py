"""
IntegratorCore: a strapdown algorithm on any gyro stream, batch by batch.

Input ``delta_angle`` takes θ*_n itself; input ``imu`` forms θ*_n = ω_n·(stamp_n − stamp_{n−1}),
as a real IMU consumer must. Alignment is the truth Λ(t_a) at the tact just before the first
increment (``truth``), or a given quaternion (``given``). A stamp gap or a restart of the
source re-aligns from the truth instead of integrating across it; a duplicate or reordered
stamp is dropped. Each batch runs the algorithm's compiled ``advance`` over its runs of
consecutive samples, so the estimates equal the offline ones bit for bit.

``imu/data``'s orientation covariance (REP-145: rad², about the fixed x, y, z axes) is
diagonal: ``orientation_stddev``² (the algorithm's own error) plus the variance the input's
angular_velocity_covariance carries into the attitude since the last alignment, Σ σ²_ω,k·Δt_k²
per axis (the white rate noise integrates into an attitude random walk).
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from itertools import groupby
from typing import List, Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import refuse
from qref_ros.core.algorithms import check_quaternion, CoefficientAlgorithm, IntegratorState
from qref_ros.stream import cdr
from qref_ros.stream.sequence import FIRST, GAP, NEXT, RESTART, StampTracker
from qref_ros.stream.status import IntegratorStatus

ORIENTATION_STDDEV = 1e-6
"""rad: the default σ of the algorithm's own attitude error in imu/data's covariance."""
TRUTH_BUFFER = 4096
"""Truth quaternions kept by stamp for (re-)alignment."""
PENDING_LIMIT = 4096
"""Increments held while waiting for the alignment truth."""
INPUTS = ('delta_angle', 'imu')
ALIGNMENTS = ('truth', 'given')
IMU = cdr.MESSAGES['sensor_msgs/msg/Imu']


@dataclass(frozen=True)
class Samples:
    """Input samples in columns: stamps, rates or increments, and what imu/data copies."""

    stamps: NDArray[np.int64]
    values: NDArray[np.float64]
    """θ*_n (delta_angle) or ω_n (imu), (k, 3)."""
    frames: List[str]
    force: Optional[NDArray[np.float64]] = None
    """Specific force (k, 3), m/s²; None: not measured (delta_angle input, zeros)."""
    rate_covariance: Optional[NDArray[np.float64]] = None
    force_covariance: Optional[NDArray[np.float64]] = None

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    def part(self, index: Union[slice, NDArray[np.int64]]) -> Samples:
        """Return the samples at ``index``."""
        rows = np.arange(len(self))[index]
        return Samples(self.stamps[rows], self.values[rows], [self.frames[i] for i in rows],
                       *(None if a is None else a[rows] for a in
                         (self.force, self.rate_covariance, self.force_covariance)))

    @staticmethod
    def join(parts: Sequence[Samples]) -> Samples:
        """Return the samples of ``parts`` one after the other."""
        if len(parts) == 1:
            return parts[0]

        def column(name: str) -> Optional[NDArray[np.float64]]:
            if getattr(parts[0], name) is None:
                return None
            return np.concatenate([getattr(p, name) for p in parts])

        return Samples(np.concatenate([p.stamps for p in parts]),
                       np.concatenate([p.values for p in parts]),
                       [f for p in parts for f in p.frames], column('force'),
                       column('rate_covariance'), column('force_covariance'))


@dataclass
class IntegratorOutput:
    """The updates completed in one call, and their messages."""

    stamps: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    quaternions: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    attitude: List[bytes] = field(default_factory=list)
    """attitude/orientation, geometry_msgs/QuaternionStamped."""
    imu: List[bytes] = field(default_factory=list)
    """imu/data: the input Imu with the orientation filled (empty unless asked for)."""
    events: List[str] = field(default_factory=list)
    """What happened to the stream (gaps, re-alignments, dropped stamps), one line each."""


class IntegratorCore:
    """Aligns, integrates and encodes; the attitude_integrator node is a thin shell on it."""

    def __init__(self, algorithm: CoefficientAlgorithm, *, input_kind: str = 'delta_angle',
                 alignment: str = 'truth', given_q0: Optional[ArrayLike] = None,
                 frame_id: str = 'odom', publish_imu: bool = True,
                 orientation_stddev: float = ORIENTATION_STDDEV) -> None:
        if input_kind not in INPUTS:
            raise refuse('input', input_kind, f'must be one of {", ".join(INPUTS)}')
        if alignment not in ALIGNMENTS:
            raise refuse('alignment', alignment, f'must be one of {", ".join(ALIGNMENTS)}')
        self.algorithm = algorithm
        self.input_kind = input_kind
        self.alignment = alignment
        self.given_q0 = check_quaternion('initial_orientation',
                                         [1.0, 0.0, 0.0, 0.0] if given_q0 is None else given_q0)
        self.frame_id = frame_id
        self.publish_imu = publish_imu
        if not (np.isfinite(orientation_stddev) and orientation_stddev >= 0.0):
            raise refuse('orientation_stddev', orientation_stddev, 'must be a finite number >= 0')
        self.orientation_variance = float(orientation_stddev) ** 2
        """rad², the algorithm's own part of imu/data's orientation covariance."""
        self.walk_variance = np.zeros(3)
        """rad² per axis the rate noise carried into the attitude since the alignment."""
        self.truth: 'OrderedDict[int, NDArray[np.float64]]' = OrderedDict()
        self.pending: List[Samples] = []
        self.tracker = StampTracker()
        self.state: Optional[IntegratorState] = None
        self.aligned_ns: Optional[int] = None
        self.last_input_ns = 0
        self.updates = 0
        self.realignments = 0
        self._run: List[Samples] = []
        self._out = IntegratorOutput()
        # Load the compiled recursion now (a while even from numba's cache): the first batch of
        # a live stream must not wait for it while its messages pile up.
        self.algorithm.advance(self.algorithm.start(self.given_q0), np.zeros((1, 3)))

    def set_tact(self, tact_ns: int) -> None:
        """
        Judge stamp steps by the source's tact (emulator/description) instead of learning it.

        A learnt tact is the smallest step seen so far: a stream that loses messages from its
        start (best effort) can teach 2Δt or more, and a step of that size is then taken for
        the next tact and integrated across.
        """
        self.tracker.tact_ns, self.tracker.learn_tact = tact_ns, False

    def take_truth(self, stamps_ns: ArrayLike, quaternions: ArrayLike) -> IntegratorOutput:
        """Keep Λ_ref by stamp for alignment; integrate what waited for it."""
        stamps = np.asarray(stamps_ns, dtype=np.int64).tolist()
        self.truth.update(zip(stamps, np.asarray(quaternions, dtype=float).reshape(-1, 4)))
        while len(self.truth) > TRUTH_BUFFER:
            self.truth.popitem(last=False)
        if self.state is None and self.pending:
            self._start_run()
        return self._finish()

    def take_increments(self, stamps_ns: ArrayLike, increments: ArrayLike,
                        sensor_frames: Sequence[str]) -> IntegratorOutput:
        """Take θ*_n (n, 3) rad of imu/delta_angle."""
        return self._take(Samples(np.asarray(stamps_ns, dtype=np.int64).reshape(-1),
                                  np.asarray(increments, dtype=float).reshape(-1, 3),
                                  list(sensor_frames)))

    def take_imu(self, stamps_ns: ArrayLike, rows: ArrayLike,
                 sensor_frames: Sequence[str]) -> IntegratorOutput:
        """Take decoded sensor_msgs/Imu rows (n, 37) (cdr.MESSAGES layout) of imu/data_raw."""
        rows = np.asarray(rows, dtype=float).reshape(-1, IMU.doubles)
        return self._take(Samples(
            np.asarray(stamps_ns, dtype=np.int64).reshape(-1), rows[:, IMU['angular_velocity']],
            list(sensor_frames), rows[:, IMU['linear_acceleration']],
            rows[:, IMU['angular_velocity_covariance']],
            rows[:, IMU['linear_acceleration_covariance']]))

    def _take(self, samples: Samples) -> IntegratorOutput:
        kinds = self.tracker.classify_all(samples.stamps.tolist())
        if kinds is None and self.state is not None:  # in sequence and aligned: one run
            self._run.append(samples)
            return self._finish()
        for i in range(len(samples)):
            kind = NEXT if kinds is None else kinds[i]
            stamp = int(samples.stamps[i])
            if kind in (FIRST, GAP, RESTART):
                self._integrate()
                if kind != FIRST:
                    self._out.events.append(f'{kind} at stamp {stamp} ns: re-aligning')
                    self.realignments += 1
                self.state = None
                self.pending = []
            elif kind != NEXT:
                self._out.events.append(f'{kind} stamp {stamp} ns dropped')
                continue
            sample = samples.part(slice(i, i + 1))
            if self.state is None:
                self.pending.append(sample)
                if len(self.pending) > PENDING_LIMIT:
                    self.pending.pop(0)
                self._start_run()
            else:
                self._run.append(sample)
        return self._finish()

    def _start_run(self) -> None:
        """Align if possible; the pending samples after the alignment tact start the run."""
        start = self._align()
        if start is not None:
            self._run = self.pending[start:]
            self.pending = []

    def _align(self) -> Optional[int]:
        """
        Start the algorithm at a truth Λ(t_a) with every later pending increment at hand.

        t_a is the tact just before a pending increment (the first one whose predecessor's
        truth has arrived), so after a gap the attitude restarts exactly where the increments
        continue. Return the index of the first pending increment to integrate, or None to
        wait: for more truth, or for the tact, which comes from the increments or, before there
        are two of them, from the truth stream (the emulator's tact 0 and tact 1).
        """
        stamps = [int(p.stamps[0]) for p in self.pending]
        if self.alignment == 'given' and self.aligned_ns is None:
            self.state = self.algorithm.start(self.given_q0)
            self.aligned_ns = self.last_input_ns = stamps[0] - (self.tracker.tact_ns or 0)
            self.walk_variance = np.zeros(3)
            return 0
        tact = self.tracker.tact_ns or self._truth_tact()
        if tact is None:
            return None
        candidates = [(stamps[0] - tact, 0)] + [(stamps[i - 1], i)
                                                for i in range(1, len(stamps) + 1)]
        found = next(((a, i) for a, i in candidates if a in self.truth), None)
        if found is None:
            return None
        stamp0, index = found
        self.state = self.algorithm.start(self.truth[stamp0])
        self.aligned_ns = self.last_input_ns = stamp0
        self.walk_variance = np.zeros(3)
        return index

    def _truth_tact(self) -> Optional[int]:
        """Smallest forward step of the truth stamps seen, or None with fewer than two."""
        stamps = sorted(self.truth)
        steps = [b - a for a, b in zip(stamps, stamps[1:]) if b > a]
        return min(steps) if steps else None

    def _integrate(self) -> None:
        """Run the algorithm over the samples of the current run; collect the updates."""
        parts, self._run = self._run, []
        if not parts or self.state is None:
            return
        run = Samples.join(parts)
        stamps, values = run.stamps, run.values
        interval_s = np.diff(stamps, prepend=self.last_input_ns) * 1e-9
        self.last_input_ns = int(stamps[-1])
        increments = values * interval_s[:, None] if self.input_kind == 'imu' else values
        before = self.state.pending
        estimates = self.algorithm.advance(self.state, increments)
        if not estimates.shape[0]:
            return
        window = self.algorithm.samples_per_update
        at = np.arange(window - before - 1, len(run), window)[:estimates.shape[0]]
        self.updates += estimates.shape[0]
        out = self._out
        out.stamps = np.concatenate([out.stamps, stamps[at]])
        out.quaternions = np.concatenate([out.quaternions, estimates])
        out.attitude += cdr.encode_quaternion_stamped(stamps[at], self.frame_id, estimates)
        walk = self._walk(run, interval_s)
        if not self.publish_imu:
            return
        chosen = run.part(at)
        orientation_cov = np.zeros((len(at), 9))
        orientation_cov[:, [0, 4, 8]] = self.orientation_variance + walk[at]
        if self.input_kind == 'imu':
            rates = chosen.values
        else:
            rates = increments[at] / interval_s[at, None]
        force = np.zeros_like(rates) if chosen.force is None else chosen.force
        rate_cov = cdr.UNKNOWN if chosen.rate_covariance is None else chosen.rate_covariance
        force_cov = (cdr.NOT_REPORTED if chosen.force_covariance is None
                     else chosen.force_covariance)
        start = 0
        for frame, group in groupby(chosen.frames):
            end = start + len(list(group))
            rows = slice(start, end)
            out.imu += cdr.encode_imu(
                chosen.stamps[rows], frame, estimates[rows], rates[rows], force[rows],
                orientation_covariance=orientation_cov[rows],
                angular_velocity_covariance=rate_cov if rate_cov.ndim == 1 else rate_cov[rows],
                linear_acceleration_covariance=(force_cov if force_cov.ndim == 1
                                                else force_cov[rows]))
            start = end

    def _walk(self, run: Samples, interval_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Return the rate noise's attitude variance after each sample of ``run``, (k, 3)."""
        if run.rate_covariance is None:
            return np.broadcast_to(self.walk_variance, (len(run), 3))
        variance = run.rate_covariance[:, [0, 4, 8]]
        reported = run.rate_covariance[:, :1] != -1.0  # REP-145: -1 is "not reported"
        steps = np.where(reported, np.maximum(variance, 0.0), 0.0) * (interval_s ** 2)[:, None]
        walk = self.walk_variance + np.cumsum(steps, axis=0)
        self.walk_variance = walk[-1].copy()
        return walk

    def _finish(self) -> IntegratorOutput:
        self._integrate()
        out, self._out = self._out, IntegratorOutput()
        return out

    def status(self) -> IntegratorStatus:
        """Return the updates, re-alignments and stamp kinds seen so far."""
        return IntegratorStatus(self.algorithm.name, self.updates, self.realignments,
                                self.tracker.missing, dict(self.tracker.counts))

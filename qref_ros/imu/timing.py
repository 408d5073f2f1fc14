"""
Seeded timing faults of a sensor on an exact truth: stamps, drops, duplicates, bursts, delay.

The sample of tact n is still the exact increment of [t_{n−1}, t_n]; what the faults change is
when it goes out, how often, and the stamp it carries (docs/imu-errors.md, section 11). The
sensor clock reads s(t) = t + offset + drift·(t − t_0) + jump·[t − t_0 ≥ jump_at]; a sample
is stamped s(t_r) + σ·z at the instant t_r it is read out: its own tact end, or, in a burst,
the end of the burst's last tact (a driver reading a FIFO stamps the whole read alike). It is
published at t_r + delay. Drops follow a two-state chain (mean run length
``drop_burst_length``), duplicates are drawn per tact. Each random term has its own
np.random.SeedSequence stream, spawn key (TIMING_STREAM, term), after the IMU error model's
sensors, so turning one term on changes no other term's draws nor the error model's.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
import numbers
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from qref_ros.checks import refuse

TIMING_STREAM = 3
"""First spawn key of the timing streams; the IMU error model's sensors use 0, 1 and 2."""
TERMS = ('stamp_jitter', 'drop', 'duplicate')
"""Random terms, in the order of their spawn key: stream (TIMING_STREAM, term)."""
NS_PER_S = 1_000_000_000
PPM = 1e-6
MAX_DRIFT_PPM = 1e5
"""|clock_drift| allowed: 10 % (a faster drift is no clock)."""
MAX_DELAY_S = 3600.0
MAX_CLOCK_STEP_S = 2 ** 31 - 1
"""|clock_offset| and |clock_jump| allowed: the span of builtin_interfaces/Time."""
MAX_BURST = 100_000

UNITS = {'stamp_jitter': 's', 'drop_probability': '', 'drop_burst_length': 'tacts',
         'duplicate_probability': '', 'burst_size': 'tacts', 'delay': 's', 'clock_offset': 's',
         'clock_drift': 'ppm', 'clock_jump_at': 's', 'clock_jump': 's'}
DESCRIPTIONS = {
    'stamp_jitter': 'sigma of the Gaussian error of each header stamp',
    'drop_probability': 'share of tacts never sent, 0 to 1',
    'drop_burst_length': 'mean length of a run of drops (0: each tact dropped on its own)',
    'duplicate_probability': 'probability that a sample is sent twice, 0 to 1',
    'burst_size': 'samples released together, stamped alike (a driver reading a FIFO)',
    'delay': "constant delay from a sample's read-out to its publication",
    'clock_offset': 'offset of the sensor clock from the true clock',
    'clock_drift': 'rate error of the sensor clock',
    'clock_jump_at': 'model time from tact 0 at which the sensor clock steps',
    'clock_jump': 'step of the sensor clock at clock_jump_at (0: none)'}
"""What each key means (node parameter descriptions, docs)."""


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(float(value)):
        raise refuse(name, value, 'must be a finite number' + _unit(name))
    return float(value)


def _unit(name: str) -> str:
    unit = UNITS.get(name.split('.')[-1], '')
    return f' ({unit})' if unit else ''


@dataclass(frozen=True)
class TimingConfig:
    """The timing faults of a sensor (all zero: every sample on time, once, stamped exactly)."""

    seed: int = 0
    """Root of the SeedSequence; each random term is its own child stream."""
    stamp_jitter: float = 0.0
    drop_probability: float = 0.0
    drop_burst_length: float = 0.0
    duplicate_probability: float = 0.0
    burst_size: int = 1
    delay: float = 0.0
    clock_offset: float = 0.0
    clock_drift: float = 0.0
    clock_jump_at: float = 0.0
    clock_jump: float = 0.0

    def __post_init__(self) -> None:
        """Check every value; raise a Refusal naming the first bad one."""
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
            raise refuse('seed', seed, 'must be an integer >= 0')
        object.__setattr__(self, 'seed', int(seed))
        for name in ('stamp_jitter', 'delay', 'clock_jump_at'):
            value = _real(name, getattr(self, name))
            if value < 0.0 or (name == 'delay' and value > MAX_DELAY_S):
                high = f' and <= {MAX_DELAY_S:g}' if name == 'delay' else ''
                raise refuse(name, getattr(self, name),
                             f'must be a finite number >= 0{high}{_unit(name)}')
            object.__setattr__(self, name, value)
        for name in ('drop_probability', 'duplicate_probability'):
            value = _real(name, getattr(self, name))
            if not 0.0 <= value <= 1.0:
                raise refuse(name, getattr(self, name), 'must be a probability, 0 to 1')
            object.__setattr__(self, name, value)
        for name in ('clock_offset', 'clock_jump'):
            value = _real(name, getattr(self, name))
            if abs(value) > MAX_CLOCK_STEP_S:
                raise refuse(name, getattr(self, name),
                             f'must be within ±{MAX_CLOCK_STEP_S} (s, the span of ROS Time)')
            object.__setattr__(self, name, value)
        drift = _real('clock_drift', self.clock_drift)
        if abs(drift) > MAX_DRIFT_PPM:
            raise refuse('clock_drift', self.clock_drift,
                         f'must be within ±{MAX_DRIFT_PPM:g} (ppm)')
        object.__setattr__(self, 'clock_drift', drift)
        size = self.burst_size
        if isinstance(size, bool) or not isinstance(size, numbers.Integral) \
                or not 1 <= size <= MAX_BURST:
            raise refuse('burst_size', size, f'must be an integer from 1 to {MAX_BURST}')
        object.__setattr__(self, 'burst_size', int(size))
        length = _real('drop_burst_length', self.drop_burst_length)
        if length != 0.0 and length < 1.0:
            raise refuse('drop_burst_length', self.drop_burst_length,
                         'must be 0 (independent drops) or a mean run length >= 1 (tacts)')
        p = self.drop_probability
        if length >= 1.0 and p > length / (1.0 + length):
            raise refuse('drop_probability', p, f'must be <= drop_burst_length/(1 + '
                         f'drop_burst_length) = {length / (1.0 + length):.6g} with '
                         f'drop_burst_length = {length:g}: runs of that mean length cannot '
                         'drop a larger share')
        object.__setattr__(self, 'drop_burst_length', length)

    @property
    def is_ideal(self) -> bool:
        """Tell whether no fault is on: then the stream is sent as without a timing model."""
        return all(getattr(self, f.name) == f.default for f in fields(self) if f.name != 'seed')

    def with_seed(self, seed: int) -> TimingConfig:
        """Return the same faults with another seed (``--seed`` overrides the file)."""
        return TimingConfig(**{**asdict(self), 'seed': seed})

    def to_mapping(self) -> Dict[str, Any]:
        """Plain-Python form (an error file's ``timing:`` section, with the seed)."""
        return asdict(self)

    def parameters(self) -> Dict[str, Any]:
        """Return the emulator's parameters of these faults: ``timing.<key>``, ``seed``."""
        return {'seed': self.seed, **{f'timing.{key}': getattr(self, key)
                                      for key, _ in timing_keys()}}

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any], seed: Optional[int] = None
                     ) -> TimingConfig:
        """Build from a ``timing:`` section; unknown keys are refused, ``seed`` if not in it."""
        if not isinstance(mapping, Mapping):
            raise refuse('timing', mapping, f'must be a mapping of {", ".join(UNITS)}')
        known = {f.name for f in fields(cls)}
        for key in mapping:
            if key not in known:
                raise ValueError(f'timing.{key} is not a timing key: the keys are '
                                 + ', '.join(UNITS))
        values = dict(mapping)
        if seed is not None and 'seed' not in values:
            values['seed'] = seed
        return cls(**values)


def timing_keys() -> List[Tuple[str, Any]]:
    """(key, default) of every timing parameter, in order (the node's ``timing.<key>``)."""
    return [(f.name, f.default) for f in fields(TimingConfig) if f.name != 'seed']


@dataclass(frozen=True)
class Release:
    """The samples a batch of tacts sends, in the order they go out (a duplicate twice)."""

    tacts: NDArray[np.int64]
    """Tact of each sample (its exact increment is that tact's), (m,)."""
    stamp_ns: NDArray[np.int64]
    """Header stamp, the sensor clock at the read-out plus the jitter, (m,)."""
    read_ns: NDArray[np.int64]
    """True instant of the read-out the stamp stands for, t_r, (m,)."""
    release_ns: NDArray[np.int64]
    """When it goes out, ns from tact 0: t_r − t_0 + delay, (m,)."""


@dataclass
class TimingCounts:
    """What the faults did to the samples sent so far."""

    samples_sent: int = 0
    """Sample messages sent on each sensor topic (a duplicate counts twice)."""
    dropped_samples: int = 0
    duplicated_samples: int = 0
    late_samples: int = 0
    """Samples stamped before a sample sent earlier (a backward step of the stamps)."""


class TimingModel:
    """
    The timing faults of one stream, tact after tact (draws independent of the batching).

    ``plan(first, count, start_ns)`` takes tacts first … first + count − 1 (following the last
    call) and returns the samples released by them; a kept sample whose read-out lies beyond
    the batch waits for it (a burst still filling).
    """

    def __init__(self, config: TimingConfig, dt_ns: int, steps: Optional[int]) -> None:
        self.config = config
        self.dt_ns = int(dt_ns)
        self.steps = steps
        seeds = [np.random.SeedSequence(config.seed, spawn_key=(TIMING_STREAM, i))
                 for i in range(len(TERMS))]
        self._generators = {term: np.random.Generator(np.random.PCG64(seed))
                            for term, seed in zip(TERMS, seeds)}
        self.jitter_ns = config.stamp_jitter * NS_PER_S
        self.delay_ns = round(config.delay * NS_PER_S)
        self.offset_ns = round(config.clock_offset * NS_PER_S)
        self.jump_ns = round(config.clock_jump * NS_PER_S)
        self.jump_at_ns = round(config.clock_jump_at * NS_PER_S)
        length = config.drop_burst_length
        p = config.drop_probability
        self._stay = 1.0 - 1.0 / length if length >= 1.0 else p
        """P(drop | the tact before dropped)."""
        self._enter = p / ((1.0 - p) * length) if length >= 1.0 else p
        """P(drop | the tact before kept); the chain's stationary share of drops is p."""
        self._dropped_before: Optional[bool] = None
        self._next = 1
        self._fifo: List[Tuple[int, ...]] = []
        """(tact, copies, read-out tact) of kept samples waiting for their read-out."""
        self._max_stamp: Optional[int] = None
        self.counts = TimingCounts()

    def clock_ns(self, tacts: NDArray[np.int64], start_ns: int) -> NDArray[np.int64]:
        """Sensor clock at the end of ``tacts``, without jitter: s(t_n), integer ns."""
        elapsed = np.asarray(tacts, dtype=np.int64) * self.dt_ns
        drift = np.rint(self.config.clock_drift * PPM * elapsed.astype(np.float64))
        jump = np.where(elapsed >= self.jump_at_ns, self.jump_ns, 0)
        return start_ns + elapsed + self.offset_ns + drift.astype(np.int64) + jump

    def _drops(self, count: int) -> NDArray[np.bool_]:
        p = self.config.drop_probability
        if p <= 0.0:
            return np.zeros(count, dtype=bool)
        u = self._generators['drop'].random(count)
        if self.config.drop_burst_length < 1.0:
            return u < p
        out = np.empty(count, dtype=bool)
        before = self._dropped_before
        for i in range(count):
            threshold = p if before is None else self._stay if before else self._enter
            before = out[i] = bool(u[i] < threshold)
        self._dropped_before = before
        return out

    def plan(self, first: int, count: int, start_ns: int) -> Release:
        """Return the samples tacts first … first + count − 1 release; advance the model."""
        if first != self._next:
            raise refuse('first', first, f'the timing streams are at tact {self._next}, so the '
                         'batch must start there')
        self._next = first + count
        tacts = np.arange(first, first + count, dtype=np.int64)
        dropped = self._drops(count)
        copies = np.ones(count, dtype=np.int64)
        if self.config.duplicate_probability > 0.0:
            copies += self._generators['duplicate'].random(count) \
                < self.config.duplicate_probability
        size = self.config.burst_size
        reads = -(-tacts // size) * size
        if self.steps is not None:
            reads = np.minimum(reads, self.steps)
        read_tacts = tacts[reads == tacts]
        noise = (self._generators['stamp_jitter'].standard_normal(read_tacts.size)
                 if self.jitter_ns > 0.0 else np.zeros(read_tacts.size))
        read_stamps = (self.clock_ns(read_tacts, start_ns)
                       + np.rint(self.jitter_ns * noise).astype(np.int64))
        self.counts.dropped_samples += int(np.count_nonzero(dropped))
        waiting = np.array(self._fifo, dtype=np.int64).reshape(-1, 3)
        candidates = np.concatenate([waiting, np.stack([tacts, copies, reads], 1)[~dropped]])
        last = int(tacts[-1]) if count else first - 1
        released = candidates[candidates[:, 2] <= last]
        self._fifo = [tuple(row) for row in candidates[candidates[:, 2] > last].tolist()]
        times = released[:, 1]
        self.counts.duplicated_samples += int(np.sum(times - 1))
        read = np.repeat(released[:, 2], times)
        stamps = read_stamps[np.searchsorted(read_tacts, read)] if read.size else read
        if stamps.size:
            before = np.maximum.accumulate(np.r_[self._max_stamp if self._max_stamp is not None
                                                 else stamps[0], stamps])[:-1]
            self.counts.late_samples += int(np.count_nonzero(stamps < before))
            self._max_stamp = int(max(before[-1], stamps[-1]))
        self.counts.samples_sent += int(stamps.size)
        return Release(np.repeat(released[:, 0], times), stamps, start_ns + read * self.dt_ns,
                       read * self.dt_ns + self.delay_ns)

    @property
    def waiting_tacts(self) -> List[int]:
        """Tacts of the kept samples waiting for their read-out (a burst still filling)."""
        return [row[0] for row in self._fifo]

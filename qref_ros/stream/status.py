"""
Typed status of the three processors, and their DiagnosticArray key/value form.

Every node publishes its status as diagnostic_msgs/DiagnosticArray (one DiagnosticStatus,
values as text) on its own status topic, and the same status on ``/diagnostics`` named
``<node name>: <task>`` with a hardware_id, as diagnostic_updater writes them
(``diagnostics_cdr``); ``qref run`` and the tests read them back with ``from_pairs``. The keys
are written here only. A value is the repr of a Python int or float, so it parses exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
import math
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from qref_ros.stream.cdr import encode_diagnostic_array

LEVEL_OK = 0
LEVEL_WARN = 1
LEVEL_ERROR = 2
LEVEL_STALE = 3
"""diagnostic_msgs/DiagnosticStatus levels (a byte each)."""
HARDWARE_ID = 'qref_ros'
TASKS = {'gyro_emulator': 'imu stream', 'attitude_integrator': 'attitude',
         'drift_evaluator': 'drift'}
"""The task of each node's /diagnostics status: ``<node name>: <task>``."""

Pairs = List[Tuple[str, str]]
RECORDED = 'recorded '
PUBLISHERS = 'publishers '
TIMING = 'timing '
"""Prefix of the emulator's timing-fault counts."""
DRIFT_KEYS = ('drift_rate_x_rad_s', 'drift_rate_y_rad_s', 'drift_rate_z_rad_s',
              'drift_rate_deg_h', 'max_error_rad')
ATTITUDE_KEYS = ('tilt_error_rad', 'tilt_error_max_rad', 'heading_error_rad',
                 'heading_error_max_rad', 'error_angle_max_rad', 'estimate_rate_hz')
"""The error split (core.drift.tilt_heading) over the whole run, and the estimate rate."""
LATENCY_KEYS = ('latency_p50_ms', 'latency_p99_ms', 'latency_max_ms')
"""Arrival − stamp of the estimates (live only)."""
TIMING_KEYS = ('time_references', 'unmapped_estimates')
"""Under timing faults: stamp pairings taken, estimates whose stamp has none yet."""


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


class Reported:
    """
    A node's status in its two DiagnosticArray forms: its own topic and ``/diagnostics``.

    Each status class gives NAME (its node), ``level``, ``message``, ``pairs()`` and
    ``device`` (the part of its hardware_id after ``qref_ros/``).
    """

    NAME = ''
    level: int
    message: str
    pairs: Callable[[], Pairs]

    @property
    def device(self) -> str:
        """Return what the node stands for: the hardware_id is ``qref_ros/<device>``."""
        return self.NAME

    def cdr(self, stamp_ns: int) -> bytes:
        """Return the DiagnosticArray CDR of its own status topic, stamped ``stamp_ns``."""
        return status_cdr(stamp_ns, self.NAME, self.level, self.message, self.pairs())

    def diagnostic(self, node_name: str) -> Diagnostic:
        """Return the status as /diagnostics carries it: ``<node_name>: <task>``."""
        return Diagnostic(self.level, diagnostic_name(node_name, self.NAME), self.message,
                          f'{HARDWARE_ID}/{self.device}', self.pairs())


@dataclass
class EvaluatorStatus(Reported):
    """What drift_evaluator reports on drift/status (and ``qref record`` writes alike)."""

    matched: int = 0
    unmatched_truth: int = 0
    unmatched_estimate: int = 0
    pending_truth: int = 0
    pending_estimate: int = 0
    restarts: int = 0
    missing_truth_tacts: int = 0
    missing_estimate_tacts: int = 0
    segment_samples: int = 0
    estimates: int = 0
    """Estimate messages received."""
    outside_span: int = 0
    """Estimates stamped outside the truth's span (a clock mismatch), not judged."""
    duplicate_estimates: int = 0
    """Estimates whose stamp repeats the one before."""
    outside_span_offset_s: float = 0.0
    """How far the latest estimate outside the span lay beyond it, s (+ after, − before)."""
    drift: Optional[Dict[str, float]] = None
    """``DRIFT_KEYS`` → value once the segment has 2 samples: rad/s, deg/h, rad."""
    attitude: Optional[Dict[str, float]] = None
    """``ATTITUDE_KEYS`` → value once a pair was judged: rad, Hz."""
    latency: Optional[Dict[str, float]] = None
    """``LATENCY_KEYS`` → value once estimates with an arrival time came: ms."""
    timing: Optional[Dict[str, int]] = None
    """``TIMING_KEYS`` → count, once estimates are judged by time references (timing faults)."""
    recorded: Dict[str, int] = field(default_factory=dict)
    """Absolute topic → messages recorded in the bag so far."""
    publishers: Dict[str, int] = field(default_factory=dict)
    """Subscribed topic → matched publishers (live only)."""

    NAME = 'drift_evaluator'
    COUNTS = ('matched', 'unmatched_truth', 'unmatched_estimate', 'pending_truth',
              'pending_estimate', 'restarts', 'missing_truth_tacts', 'missing_estimate_tacts',
              'segment_samples', 'estimates', 'outside_span', 'duplicate_estimates')

    @property
    def lost(self) -> int:
        """Messages that found no partner (or a clock that does not match the truth's)."""
        return self.unmatched_truth + self.unmatched_estimate + self.outside_span

    @property
    def level(self) -> int:
        """OK when nothing was lost, else WARN."""
        return LEVEL_OK if self.lost == 0 else LEVEL_WARN

    @property
    def message(self) -> str:
        """Return the drift rate as text, or that the evaluator still waits."""
        if self.drift is None:
            return 'waiting for matches'
        return '%.6g deg/h' % self.drift['drift_rate_deg_h']

    def values(self) -> Dict[str, object]:
        """Key → value (int or float) in the order drift/status carries them."""
        values: Dict[str, object] = {k: getattr(self, k) for k in self.COUNTS}
        values['outside_span_offset_s'] = self.outside_span_offset_s
        values.update(self.drift or {})
        values.update(self.attitude or {})
        values.update(self.latency or {})
        values.update(self.timing or {})
        values.update({RECORDED + t: n for t, n in self.recorded.items()})
        values.update({PUBLISHERS + t: n for t, n in self.publishers.items()})
        return values

    def pairs(self) -> Pairs:
        """Key/value text in the order drift/status carries them."""
        return [(k, repr(v)) for k, v in self.values().items()]

    @property
    def device(self) -> str:
        """Return ``evaluator``."""
        return 'evaluator'

    @classmethod
    def from_pairs(cls, pairs: Sequence[Tuple[str, str]]) -> EvaluatorStatus:
        """Parse what ``pairs`` wrote (unknown keys are ignored)."""
        values = dict(pairs)
        status = cls(**{k: int(_number(values[k])) for k in cls.COUNTS if k in values})
        status.outside_span_offset_s = _number(values.get('outside_span_offset_s', '0.0'))
        for name, keys in (('drift', DRIFT_KEYS), ('attitude', ATTITUDE_KEYS),
                           ('latency', LATENCY_KEYS)):
            if all(k in values for k in keys):
                setattr(status, name, {k: _number(values[k]) for k in keys})
        if all(k in values for k in TIMING_KEYS):
            status.timing = {k: int(_number(values[k])) for k in TIMING_KEYS}
        status.recorded = {k[len(RECORDED):]: int(_number(v)) for k, v in values.items()
                           if k.startswith(RECORDED)}
        status.publishers = {k[len(PUBLISHERS):]: int(_number(v)) for k, v in values.items()
                             if k.startswith(PUBLISHERS)}
        return status


@dataclass
class IntegratorStatus(Reported):
    """What attitude_integrator reports on attitude/status."""

    algorithm: str = ''
    updates: int = 0
    realignments: int = 0
    missing_tacts: int = 0
    stamps: Dict[str, int] = field(default_factory=dict)
    """Stamp kind (next, first, gap, duplicate, reordered, restart) → count."""

    NAME = 'attitude_integrator'

    @property
    def problems(self) -> int:
        """Stamps that were not in sequence."""
        return sum(self.stamps.get(k, 0) for k in ('gap', 'duplicate', 'reordered', 'restart'))

    def pairs(self) -> Pairs:
        """Key/value text of attitude/status."""
        values: List[Tuple[str, object]] = [
            ('algorithm', self.algorithm), ('updates', self.updates),
            ('realignments', self.realignments), ('missing_tacts', self.missing_tacts)]
        values += [(f'{k}_stamps', n) for k, n in self.stamps.items()]
        return [(k, v if isinstance(v, str) else repr(v)) for k, v in values]

    @property
    def level(self) -> int:
        """OK while every stamp was in sequence, else WARN."""
        return LEVEL_OK if self.problems == 0 else LEVEL_WARN

    @property
    def message(self) -> str:
        """Return 'ok' or that stamp problems were seen."""
        return 'ok' if self.problems == 0 else 'stamp problems seen'

    @property
    def device(self) -> str:
        """Return the algorithm."""
        return self.algorithm

    @classmethod
    def from_pairs(cls, pairs: Sequence[Tuple[str, str]]) -> IntegratorStatus:
        """Parse what ``pairs`` wrote."""
        values = dict(pairs)
        return cls(values.get('algorithm', ''),
                   *(int(_number(values.get(k, '0')))
                     for k in ('updates', 'realignments', 'missing_tacts')),
                   {k[:-len('_stamps')]: int(_number(v)) for k, v in values.items()
                    if k.endswith('_stamps')})


@dataclass
class EmulatorStatus(Reported):
    """What gyro_emulator reports on emulator/status, and in its report file at exit."""

    clock: str = ''
    published_tacts: int = 0
    """Increments published (tacts 1 … n)."""
    truths: int = 0
    """Truth quaternions published (tact 0 too)."""
    finished: bool = False
    span_s: float = 0.0
    """Wall seconds from tact 0 to the last tact published."""
    waiting_for: str = ''
    """What the emulator waits for before tact 0 (empty once publishing)."""
    lateness: Dict[str, float] = field(default_factory=dict)
    """Realtime only: lateness figures (µs and counts), see stream.lateness."""
    scheduling: str = ''
    rate_hz: float = 0.0
    """Tacts per wall second over the last report window (stream.health)."""
    expected_rate_hz: float = 0.0
    """rate_factor/Δt in real time, 0 in fast mode."""
    late_tacts: int = 0
    """Real time: tacts that went out more than one tact period after their due time."""
    level: int = LEVEL_OK
    """The judgement of stream.health (OK, WARN, ERROR)."""
    summary: str = ''
    """Its message ('' before the first judgement)."""
    model: str = ''
    """The reference model (the hardware_id on /diagnostics)."""
    timing: Dict[str, int] = field(default_factory=dict)
    """With timing faults: samples sent, dropped, duplicated, late (imu.timing.TimingCounts)."""

    NAME = 'gyro_emulator'
    SCALARS = ('clock', 'published_tacts', 'truths', 'finished', 'span_s', 'waiting_for')
    FIGURES = ('rate_hz', 'expected_rate_hz', 'late_tacts')

    @property
    def message(self) -> str:
        """Return the judgement's message, or what the emulator does."""
        if self.summary:
            return self.summary
        return ('finished' if self.finished else
                f'waiting for {self.waiting_for}' if self.waiting_for else 'publishing')

    def pairs(self) -> Pairs:
        """Key/value text of emulator/status."""
        values: List[Tuple[str, object]] = [(k, getattr(self, k))
                                            for k in self.SCALARS + self.FIGURES]
        values += list(self.lateness.items())
        if self.scheduling:
            values.append(('scheduling', self.scheduling))
        values += [(TIMING + k, n) for k, n in self.timing.items()]
        return [(k, v if isinstance(v, str) else repr(v)) for k, v in values]

    @property
    def device(self) -> str:
        """Return the reference model."""
        return self.model or 'emulator'

    def exit_line(self) -> str:
        """Return the emulator's last line: what it published, or what it waited for."""
        if self.truths:
            faults = ('; timing faults: ' + ', '.join(f'{n} {k.replace("_", " ")}'
                                                      for k, n in self.timing.items())
                      if self.timing else '')
            return (f'published {self.published_tacts} tacts ({self.truths} truths) in '
                    f'{self.span_s:.3f} s from tact 0{faults}')
        return f'published 0 tacts (0 truths): was waiting for {self.waiting_for or "nothing"}'

    def as_dict(self) -> Dict[str, object]:
        """Plain dict (for the report file)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, values: Mapping[str, object]) -> EmulatorStatus:
        """Inverse of ``as_dict`` (unknown keys are ignored)."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in known})  # type: ignore[arg-type]

    @classmethod
    def from_pairs(cls, pairs: Sequence[Tuple[str, str]]) -> EmulatorStatus:
        """Parse what ``pairs`` wrote."""
        values = dict(pairs)
        scalars = set(cls.SCALARS) | set(cls.FIGURES) | {'scheduling'}
        return cls(values.get('clock', ''), int(_number(values.get('published_tacts', '0'))),
                   int(_number(values.get('truths', '0'))), values.get('finished') == 'True',
                   _number(values.get('span_s', '0')), values.get('waiting_for', ''),
                   {k: _number(v) for k, v in values.items()
                    if k not in scalars and not k.startswith(TIMING)},
                   values.get('scheduling', ''), _number(values.get('rate_hz', '0')),
                   _number(values.get('expected_rate_hz', '0')),
                   int(_number(values.get('late_tacts', '0'))),
                   timing={k[len(TIMING):]: int(_number(v)) for k, v in values.items()
                           if k.startswith(TIMING)})


def status_cdr(stamp_ns: int, name: str, level: int, message: str, pairs: Pairs) -> bytes:
    """diagnostic_msgs/DiagnosticArray CDR with one status of ``name``."""
    return encode_diagnostic_array(stamp_ns, '', [(level, name, message, HARDWARE_ID, pairs)])


@dataclass(frozen=True)
class Diagnostic:
    """One diagnostic_msgs/DiagnosticStatus: level (a byte), name, message, hardware_id, values."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: Pairs


def diagnostic_name(node_name: str, node: str) -> str:
    """Return ``<node name>: <task>`` as diagnostic_updater names a node's task."""
    return f'{node_name}: {TASKS[node]}'


def diagnostics_cdr(stamp_ns: int, statuses: Sequence[Diagnostic]) -> bytes:
    """diagnostic_msgs/DiagnosticArray CDR of ``statuses``, as /diagnostics carries it."""
    return encode_diagnostic_array(stamp_ns, '', [
        (d.level, d.name, d.message, d.hardware_id, d.values) for d in statuses])

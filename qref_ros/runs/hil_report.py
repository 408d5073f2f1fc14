"""
The verdict of ``qref hil``: its thresholds, its report and how the report is built.

The report is made from the evaluator's closing drift status (stream.status) and what the
emulator (or the player) says it sent; with timing faults the unanswered share is of the
samples the stack was sent, since a dropped sample is not the stack's to answer.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
import json
import math
from typing import Any, Dict, List, Mapping, Optional

from qref_ros.stream.status import EvaluatorStatus

THRESHOLDS = {
    'max_tilt_deg': ('tilt_error_deg_max', 'tilt error', 'deg'),
    'max_heading_deg': ('heading_error_deg_max', 'heading error', 'deg'),
    'max_error_deg': ('error_deg_max', 'total error angle', 'deg'),
    'max_drift_deg_h': ('drift_rate_deg_h', 'drift rate', 'deg/h'),
    'max_latency_ms': ('latency_ms_p99', 'latency p99 (arrival − stamp, real time only)', 'ms'),
    'max_missing_percent': ('unanswered_percent',
                            'share of the tacts sent that the stack left unanswered', 'percent')}
"""Threshold → (the report figure it bounds, what that is, its unit)."""
DEFAULT_THRESHOLDS = {'max_missing_percent': 1.0}
"""A stack that answers each sample answers them all over reliable DDS; 1 % leaves room for a
filter that takes its first samples to initialise. Give 100 for a stack that publishes at a
rate of its own."""


@dataclass
class HilReport:
    """What ``qref hil`` reports (JSON with --report); every figure over the judged window."""

    passed: bool
    failures: List[str]
    thresholds: Dict[str, float]
    tacts: int = 0
    """Samples the emulator sent."""
    estimates: int = 0
    """Estimates the evaluator received."""
    estimates_judged: int = 0
    unanswered_tacts: int = 0
    """Tacts sent for which no estimate was judged: tacts − estimates_judged (at least 0)."""
    unanswered_percent: float = 0.0
    not_judged: Dict[str, float] = field(default_factory=dict)
    """Estimates received but not judged, by reason (outside_span with its offset in s,
    duplicates, unmatched)."""
    tilt_error_deg_max: Optional[float] = None
    heading_error_deg_max: Optional[float] = None
    error_deg_max: Optional[float] = None
    drift_rate_deg_h: Optional[float] = None
    latency_ms_p50: Optional[float] = None
    latency_ms_p99: Optional[float] = None
    latency_ms_max: Optional[float] = None
    estimate_rate_hz: Optional[float] = None
    samples_sent: Optional[int] = None
    """With timing faults: sample messages the stack was sent (a duplicate counts twice);
    the unanswered share is of these, since a dropped sample is not the stack's to answer."""
    dropped_samples: Optional[int] = None
    duplicated_samples: Optional[int] = None
    late_samples: Optional[int] = None
    """Samples stamped before one sent earlier (a backward step of the stamps)."""
    interrupted: Optional[str] = None
    """The signal that ended the run early (SIGINT, SIGTERM), or None."""
    bag: str = ''
    plot: Optional[str] = None
    status: Dict[str, Any] = field(default_factory=dict)
    """The evaluator's last drift status, every key."""

    def to_json(self) -> str:
        """Return the report as indented JSON."""
        return json.dumps(asdict(self), indent=1)

    def verdict(self) -> str:
        """One line: PASS or FAIL and why, with the figures."""
        figures = (f'{self.estimates_judged} of {self.tacts} tacts answered and judged '
                   f'({self.unanswered_percent:.3g} % unanswered), tilt max '
                   f'{_show(self.tilt_error_deg_max)} deg, heading max '
                   f'{_show(self.heading_error_deg_max)} deg, drift '
                   f'{_show(self.drift_rate_deg_h)} deg/h, latency p99 '
                   f'{_show(self.latency_ms_p99)} ms')
        if self.samples_sent is not None:
            figures += (f'; timing faults: {self.samples_sent} samples sent, '
                        f'{self.dropped_samples} dropped, {self.duplicated_samples} duplicated, '
                        f'{self.late_samples} late')
        cut = f' (interrupted by {self.interrupted})' if self.interrupted else ''
        if self.passed:
            return f'PASS{cut}: {figures}'
        return f'FAIL{cut}: {"; ".join(self.failures)} ({figures})'


class HilFailed(RuntimeError):
    """The stack could not be judged at all (none came, a node failed); the verdict says why."""

    def __init__(self, report: HilReport) -> None:
        super().__init__(report.verdict())
        self.report = report


def _show(value: Optional[float]) -> str:
    return 'n/a' if value is None else f'{value:.4g}'


def report_from_status(values: Mapping[str, Any], thresholds: Mapping[str, float],
                       tacts: int, clock: str = 'realtime',
                       faults: Optional[Mapping[str, int]] = None) -> HilReport:
    """
    Build the report and its verdict from the evaluator's closing status values.

    ``faults``: the emulator's timing-fault counts (imu.timing.TimingCounts), when it had
    timing faults; the unanswered share is then of the samples sent.
    """
    status = EvaluatorStatus.from_pairs([(k, repr(v)) for k, v in values.items()])
    attitude, drift, latency = status.attitude or {}, status.drift or {}, status.latency or {}
    degrees = 180.0 / math.pi
    latency = latency if clock == 'realtime' else {}

    def deg(key: str) -> Optional[float]:
        return attitude[key] * degrees if key in attitude else None

    sent = tacts if faults is None else int(faults.get('samples_sent', 0))
    unanswered = max(0, sent - status.matched)
    report = HilReport(
        passed=False, failures=[], thresholds=dict(thresholds), tacts=tacts,
        estimates=status.estimates, estimates_judged=status.matched,
        unanswered_tacts=unanswered,
        unanswered_percent=100.0 * unanswered / sent if sent else 0.0,
        not_judged={'outside_span': status.outside_span,
                    'outside_span_offset_s': status.outside_span_offset_s,
                    # under timing faults estimates that share an instant are all judged
                    'duplicates': 0 if status.timing is not None else status.duplicate_estimates,
                    'unmatched': status.unmatched_estimate + status.pending_estimate},
        tilt_error_deg_max=deg('tilt_error_max_rad'),
        heading_error_deg_max=deg('heading_error_max_rad'),
        error_deg_max=deg('error_angle_max_rad'),
        drift_rate_deg_h=drift.get('drift_rate_deg_h'),
        latency_ms_p50=latency.get('latency_p50_ms'),
        latency_ms_p99=latency.get('latency_p99_ms'),
        latency_ms_max=latency.get('latency_max_ms'),
        estimate_rate_hz=attitude.get('estimate_rate_hz'), status=dict(values))
    if faults is not None:
        report.samples_sent = sent
        report.dropped_samples = int(faults.get('dropped_samples', 0))
        report.duplicated_samples = int(faults.get('duplicated_samples', 0))
        report.late_samples = int(faults.get('late_samples', 0))
    if not status.matched:
        why = [f'{status.estimates} estimates received' if status.estimates
               else 'no estimate received']
        if status.outside_span:
            where = 'after its end' if status.outside_span_offset_s > 0 else 'before its start'
            why.append(f"{status.outside_span} stamped outside the truth's span (the latest "
                       f'{abs(status.outside_span_offset_s):.6g} s {where}: a clock mismatch)')
        report.failures.append(f'no estimate was judged ({"; ".join(why)})')
    for name, limit in thresholds.items():
        figure = THRESHOLDS[name][0]
        value = getattr(report, figure)
        if value is None:
            report.failures.append(f'{figure} not measured (--{name.replace("_", "-")} '
                                   f'{limit:g})')
        elif value > limit:
            report.failures.append(f'{figure} {value:.4g} > {limit:g}')
    report.passed = not report.failures
    return report

"""
``qref hil`` and qref_ros.testing: an outside attitude stack judged against the exact truth.

A HilSession starts drift_evaluator (recording the bag, the truth at any stamp from the
emulator's description, the alignment the user chose); ``run()`` waits for a publisher on the
estimate topic (the stack under test) and for its subscription to the sensor, starts
gyro_emulator (real time by default) for the model time asked for, lets the last estimates
arrive, stops the evaluator and turns its closing report into a HilReport with a verdict
against the thresholds. Node logs and the evaluator's report go next to the bag.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
import json
import math
import os
from pathlib import Path
import subprocess
import time
from typing import Any, Dict, List, Optional

from qref_ros.checks import refuse
from qref_ros.ros import topics
from qref_ros.ros.environment import check_domain_id
from qref_ros.runs.pipeline import (emulator_report, error_line, guard_domain, plot_bag,
                                    start_node, StatusProbe, stop_nodes, wait_until)
from qref_ros.runs.settings import RunSettings
from qref_ros.stream.pacing import START_SETTLE_S
from qref_ros.stream.status import EvaluatorStatus

THRESHOLDS = {
    'max_tilt_deg': ('tilt_error_deg_max', 'tilt error, deg'),
    'max_heading_deg': ('heading_error_deg_max', 'heading error, deg'),
    'max_error_deg': ('error_deg_max', 'total error angle, deg'),
    'max_drift_deg_h': ('drift_rate_deg_h', 'drift rate, deg/h'),
    'max_latency_ms': ('latency_ms_p99', 'latency p99 (arrival − stamp), ms')}
"""Threshold option → (the report figure it bounds, what that is)."""
SETTLE_S = 1.5
"""After the emulator finished: this long without a new estimate ends the run (the
evaluator's status, which counts them, comes once a second)."""
DRAIN_LIMIT_S = 10.0
NODE_START_TIMEOUT_S = 60.0
EVALUATOR_SENSOR_READERS = 2


@dataclass(frozen=True)
class HilOptions:
    """How the stack under test is judged."""

    estimate_topic: str = topics.IMU_DATA
    estimate_type: str = 'Imu'
    alignment: str = 'gravity'
    wait_s: float = 30.0
    """Seconds to wait for a publisher on the estimate topic."""
    clock: str = 'realtime'
    rate_factor: float = 1.0
    bag: Path = Path('out/qref_hil')
    overwrite: bool = False
    thresholds: Dict[str, float] = field(default_factory=dict)
    """THRESHOLDS keys → limit; a figure above its limit fails the run."""
    emulator_extra: Dict[str, object] = field(default_factory=dict)
    recorder_idle: bool = False
    """The evaluator at SCHED_IDLE (runs.pipeline.RECORDER_IDLE_HELP)."""

    def __post_init__(self) -> None:
        if self.estimate_type not in topics.ESTIMATE_TYPES:
            raise refuse('estimate_type', self.estimate_type,
                         f'must be one of {", ".join(topics.ESTIMATE_TYPES)}')
        for name, limit in self.thresholds.items():
            if name not in THRESHOLDS or not math.isfinite(limit) or limit < 0:
                raise refuse(f'--{name.replace("_", "-")}', limit, 'must be a finite number >= 0')


@dataclass
class HilReport:
    """What ``qref hil`` reports (JSON with --report)."""

    estimates: int
    tilt_error_deg_max: Optional[float]
    heading_error_deg_max: Optional[float]
    error_deg_max: Optional[float]
    drift_rate_deg_h: Optional[float]
    latency_ms_p50: Optional[float]
    latency_ms_p99: Optional[float]
    estimate_rate_hz: Optional[float]
    passed: bool
    thresholds: Dict[str, float]
    failures: List[str]
    outside_span: int = 0
    tacts: int = 0
    bag: str = ''
    plot: Optional[str] = None
    status: Dict[str, Any] = field(default_factory=dict)
    """The evaluator's last drift status, every key."""

    def to_json(self) -> str:
        """Return the report as indented JSON."""
        return json.dumps(asdict(self), indent=1)

    def verdict(self) -> str:
        """One line: PASS or FAIL and why."""
        figures = (f'{self.estimates} estimates, tilt max {_show(self.tilt_error_deg_max)} deg, '
                   f'heading max {_show(self.heading_error_deg_max)} deg, drift '
                   f'{_show(self.drift_rate_deg_h)} deg/h, latency p99 '
                   f'{_show(self.latency_ms_p99)} ms')
        if self.passed:
            return f'PASS: {figures}'
        return f'FAIL: {"; ".join(self.failures)} ({figures})'


def _show(value: Optional[float]) -> str:
    return 'n/a' if value is None else f'{value:.4g}'


def report_from_status(values: Dict[str, Any], thresholds: Dict[str, float]) -> HilReport:
    """Build the report and its verdict from the evaluator's closing status values."""
    status = EvaluatorStatus.from_pairs([(k, repr(v)) for k, v in values.items()])
    attitude, drift, latency = status.attitude or {}, status.drift or {}, status.latency or {}
    degrees = 180.0 / math.pi

    def deg(key: str) -> Optional[float]:
        return attitude[key] * degrees if key in attitude else None

    report = HilReport(
        estimates=status.estimates, tilt_error_deg_max=deg('tilt_error_max_rad'),
        heading_error_deg_max=deg('heading_error_max_rad'),
        error_deg_max=deg('error_angle_max_rad'),
        drift_rate_deg_h=drift.get('drift_rate_deg_h'),
        latency_ms_p50=latency.get('latency_p50_ms'), latency_ms_p99=latency.get('latency_p99_ms'),
        estimate_rate_hz=attitude.get('estimate_rate_hz'), passed=False,
        thresholds=dict(thresholds), failures=[], outside_span=status.outside_span,
        status=dict(values))
    if not status.matched:
        report.failures.append('no estimate was judged' + (
            f" ({status.outside_span} stamped outside the truth's span)"
            if status.outside_span else ''))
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


class HilSession:
    """The emulator and the evaluator around a stack under test (a context manager)."""

    def __init__(self, run: RunSettings, options: HilOptions) -> None:
        self.run_settings = run
        self.options = options
        self.bag = options.bag
        self.logs = self.bag.parent / f'{self.bag.name}_logs'
        self.evaluator_report = self.logs / 'drift_evaluator.json'
        self.emulator_report = self.logs / 'gyro_emulator.json'
        self.probe: Optional[StatusProbe] = None
        self.evaluator: Optional[subprocess.Popen] = None
        self.emulator: Optional[subprocess.Popen] = None

    def __enter__(self) -> HilSession:
        check_domain_id()
        if self.bag.exists() and not self.options.overwrite:
            raise refuse('--bag', str(self.bag), 'it exists (use --overwrite)')
        self.logs.mkdir(parents=True, exist_ok=True)
        for path in (self.evaluator_report, self.emulator_report):
            path.unlink(missing_ok=True)
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.probe = StatusProbe()
        o = self.options
        self.evaluator = start_node('drift_evaluator', {
            'estimate_topic': o.estimate_topic, 'estimate_type': o.estimate_type,
            'alignment': o.alignment, 'reference': 'auto', 'frame': self.run_settings.frame,
            'bag': str(self.bag), 'overwrite': o.overwrite,
            'bag_topics': [topics.IMU_RAW, topics.DELTA_ANGLE, topics.TRUTH, o.estimate_topic,
                           topics.DRIFT_ERROR, topics.DRIFT_STATUS],
            'report_file': str(self.evaluator_report)}, self.logs / 'drift_evaluator.log',
            idle=o.recorder_idle)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> List[Optional[int]]:
        """Stop what still runs (emulator first); return the exit codes."""
        codes = stop_nodes([p for p in (self.emulator, self.evaluator) if p is not None])
        if self.probe is not None:
            self.probe.close()
            self.probe = None
        return codes

    def _sensor_subscribers(self) -> List[int]:
        node = self.probe.node
        return [node.count_subscribers(t) for t in (topics.IMU_RAW, topics.DELTA_ANGLE,
                                                    topics.TRUTH)]

    def run(self) -> HilReport:
        """Run the emulator past the stack; return the judged report (raises on no stack)."""
        probe, o, evaluator = self.probe, self.options, self.evaluator
        if not wait_until(probe, lambda: probe.status.publishers.get(topics.TRUTH, -1) >= 0,
                          NODE_START_TIMEOUT_S, [evaluator]):
            reason = error_line(self._log('drift_evaluator'))
            raise RuntimeError(f'the evaluator did not start: {reason}')
        # The evaluator records imu/data_raw and imu/delta_angle: one subscription on each;
        # the stack under test adds at least one more. The evaluator itself must see the
        # stack's publisher (its status says so), and discovery settle both ways.
        if not wait_until(probe, lambda: probe.status.publishers.get(o.estimate_topic, 0) >= 1
                          and sum(self._sensor_subscribers()[:2]) > EVALUATOR_SENSOR_READERS,
                          o.wait_s, [evaluator]):
            raise RuntimeError(f'no estimator within {o.wait_s:g} s: nothing publishes '
                               f'{o.estimate_topic} or subscribes to {topics.IMU_RAW} / '
                               f'{topics.DELTA_ANGLE}')
        probe.spin(START_SETTLE_S)
        guard_domain(probe, [evaluator], 'qref hil')
        run = self.run_settings
        self.emulator = start_node('gyro_emulator', {
            'model': run.model_name, **run.params, 'dt': run.dt, 'duration': run.duration,
            'clock': o.clock, 'rate_factor': o.rate_factor, 'start_on': 'min_subscribers',
            'min_subscribers': self._sensor_subscribers(),
            'report_file': str(self.emulator_report), **o.emulator_extra},
            self._log('gyro_emulator'))
        while self.emulator.poll() is None:
            probe.spin(0.2)
        self._settle()
        last = probe.status.values()
        codes = self.close()
        values = self._evaluator_values(last)
        report = report_from_status(values, o.thresholds)
        published = emulator_report(self.emulator_report)
        report.tacts = published.published_tacts if published else 0
        report.bag = str(self.bag)
        if any(code != 0 for code in codes):
            reasons = [error_line(self._log(n)) for n in ('gyro_emulator', 'drift_evaluator')]
            report.failures.append(f'a node failed (exit codes {codes}): '
                                   + '; '.join(r for r in reasons if r))
            report.passed = False
        plot = plot_bag(self.bag) if self.bag.exists() else None
        report.plot = str(plot) if plot else None
        return report

    def _settle(self) -> None:
        """Let the last estimates arrive: until none came for SETTLE_S (at most a limit)."""
        deadline = time.monotonic() + DRAIN_LIMIT_S
        seen, quiet_since = -1, time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - quiet_since < SETTLE_S:
            self.probe.spin(0.2)
            if self.probe.status.estimates != seen:
                seen, quiet_since = self.probe.status.estimates, time.monotonic()

    def _evaluator_values(self, last: Dict[str, Any]) -> Dict[str, Any]:
        """Return the evaluator's closing report, or its last status if it wrote none."""
        try:
            return json.loads(self.evaluator_report.read_text(encoding='utf-8'))
        except (OSError, ValueError):
            return last

    def _log(self, node: str) -> Path:
        return self.logs / f'{node}.log'

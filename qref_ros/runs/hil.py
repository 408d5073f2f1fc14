"""
``qref hil`` and qref_ros.testing: an outside attitude stack judged against the exact truth.

A HilSession checks everything first (the nodes' parameters, the bag, the report file, the
thresholds), starts drift_evaluator (recording the bag, the truth at any stamp from the
emulator's description, the alignment the user chose); ``run()`` waits for a publisher on the
estimate topic (the stack under test) and for its subscription to the sensor, starts
gyro_emulator (real time by default) for the model time asked for, lets the last estimates
arrive, stops the evaluator and turns its closing report into a HilReport with a verdict
against the thresholds. Processes are started and watched by runs.processes, as for
``qref run``; node logs and reports go next to the bag.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Any, Dict, List, Mapping, Optional, Tuple, TYPE_CHECKING

from qref_ros.checks import Refusal, refuse
from qref_ros.core.reference import ALIGNMENTS
from qref_ros.ros import topics
from qref_ros.ros.environment import SharedDomain
from qref_ros.runs.hil_play import (evaluator_topics, play_source, played, PLAYER,
                                    player_parameters, PlaySource)
from qref_ros.runs.hil_report import (DEFAULT_THRESHOLDS, HilFailed, HilReport,
                                      report_from_status, THRESHOLDS)
from qref_ros.runs.processes import (check_nodes, check_report, COMMAND_OPTIONS, default_bag,
                                     emulator_parameters, emulator_report, error_line,
                                     NODE_START_TIMEOUT_S, plot_bag, REALTIME_PRIORITY, RunPaths,
                                     start_node, StatusProbe, stop_nodes)
from qref_ros.runs.settings import RunSettings
from qref_ros.signals import Interrupted
from qref_ros.stream.pacing import START_SETTLE_S

if TYPE_CHECKING:
    from qref_ros.imu.timing import TimingConfig

SETTLE_S = 1.5
"""After the emulator finished: this long without a new estimate ends the run (the
evaluator's status, which counts them, comes once a second)."""
DRAIN_LIMIT_S = 10.0
EVALUATOR = 'drift_evaluator'
EMULATOR = 'gyro_emulator'
EVALUATOR_SENSOR_READERS = 2
"""The evaluator's own subscriptions on imu/data_raw and imu/delta_angle (it records both)."""
CLOCKS = ('realtime', 'fast')
FAST_PACING = {'flow_control_topic': topics.DRIFT_ERROR, 'flow_control_window': 100,
               'flow_control_timeout': 1.0}
"""Fast mode: the emulator runs at most 100 tacts ahead of the last judged estimate, so a
stack that keeps up gets every sample however fast it is; one that does not answer moves the
run on a batch a second."""


@dataclass(frozen=True)
class HilOptions:
    """How the stack under test is judged; every value is checked here."""

    estimate_topic: str = topics.IMU_DATA
    estimate_type: str = 'Imu'
    alignment: str = 'gravity'
    wait_s: float = 30.0
    """Seconds to wait for a publisher on the estimate topic."""
    clock: str = 'realtime'
    rate_factor: float = 1.0
    bag: Optional[Path] = None
    """The bag to record; None: a fresh one under out/ (``default_bag``)."""
    overwrite: bool = False
    thresholds: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_THRESHOLDS))
    """THRESHOLDS keys → limit; a figure above its limit fails the run."""
    report: Optional[Path] = None
    """Where the JSON report is written."""
    emulator_extra: Dict[str, object] = field(default_factory=dict)
    """More gyro_emulator parameters (the IMU error model's, benchmarks')."""
    recorder_idle: bool = False
    """The evaluator at SCHED_IDLE (processes.RECORDER_IDLE_HELP)."""
    timing: Optional[TimingConfig] = None
    """The sensor's timing faults (imu.timing); None: every sample on time, once, exact."""
    play: Optional[Path] = None
    """A recorded qref_ros bag played in place of the emulator (runs.hil_play)."""

    def __post_init__(self) -> None:
        if self.estimate_type not in topics.ESTIMATE_TYPES:
            raise refuse('estimate_type', self.estimate_type,
                         f'must be one of {", ".join(topics.ESTIMATE_TYPES)}')
        if self.alignment not in ALIGNMENTS:
            raise refuse('alignment', self.alignment, f'must be one of {", ".join(ALIGNMENTS)}')
        if self.clock not in CLOCKS:
            raise refuse('clock', self.clock, f'must be one of {", ".join(CLOCKS)}')
        for name, value in (('wait_s', self.wait_s), ('rate_factor', self.rate_factor)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0:
                raise refuse(name, value, 'must be a finite number > 0')
        for name, limit in self.thresholds.items():
            if name not in THRESHOLDS:
                raise Refusal(str(name), rule=f'not a threshold; they are {", ".join(THRESHOLDS)}')
            if isinstance(limit, bool) or not isinstance(limit, (int, float)) \
                    or not math.isfinite(limit) or limit < 0:
                raise refuse(name, limit, 'must be a finite number >= 0')
        if self.clock == 'fast' and 'max_latency_ms' in self.thresholds:
            raise refuse('max_latency_ms', self.thresholds['max_latency_ms'],
                         'latency is arrival − stamp on the wall clock: only with clock realtime')
        missing = self.thresholds.get('max_missing_percent', 0.0)
        if missing > 100:
            raise refuse('max_missing_percent', missing, 'must be a percentage, 0 to 100')
        if self.play is not None and (self.clock != 'realtime' or self.timing is not None
                                      or self.emulator_extra):
            raise refuse('play', str(self.play), 'a played bag brings its own sensor and runs '
                         'in real time: not with clock fast, timing faults or IMU errors')


class HilSession:
    """The emulator and the evaluator around a stack under test (a context manager)."""

    def __init__(self, run: RunSettings, options: HilOptions,
                 signals: Optional[List[int]] = None) -> None:
        self.run_settings = run
        self.options = options
        self.paths = RunPaths.of(options.bag if options.bag is not None
                                 else default_bag('qref_hil'))
        self.signals: List[int] = signals if signals is not None else []
        """Signals noted by the caller (signals.noted); one ends the run with a report."""
        self.source: Optional[PlaySource] = None
        """The bag played in place of the emulator (``--play``), once checked."""
        self.probe: Optional[StatusProbe] = None
        self.evaluator: Optional[subprocess.Popen] = None
        self.emulator: Optional[subprocess.Popen] = None

    @property
    def bag(self) -> Path:
        """Return the bag this session records."""
        return self.paths.bag

    def node_parameters(self, sensor_readers: List[int]) -> Dict[str, Dict[str, object]]:
        """Return the evaluator's and the emulator's parameters."""
        o, run = self.options, self.run_settings
        timing = o.timing.parameters() if o.timing is not None else {}
        if self.source is not None:
            sender = {PLAYER: player_parameters(self.source, o.rate_factor, sensor_readers,
                                                self.paths.report(PLAYER), REALTIME_PRIORITY)}
        else:
            sender = {EMULATOR: emulator_parameters(
                run, o.clock, o.rate_factor, sensor_readers, self.paths.report(EMULATOR),
                {**(FAST_PACING if o.clock == 'fast' else {}), **o.emulator_extra, **timing})}
        return {
            EVALUATOR: {
                'estimate_topic': o.estimate_topic, 'estimate_type': o.estimate_type,
                'alignment': o.alignment, 'reference': 'auto', 'frame': run.frame,
                'bag': str(self.paths.bag), 'overwrite': o.overwrite,
                'bag_topics': [topics.IMU_RAW, topics.DELTA_ANGLE, topics.DELTA_VELOCITY,
                               topics.TRUTH, o.estimate_topic, topics.DRIFT_ERROR,
                               topics.DRIFT_STATUS, topics.DIAGNOSTICS]
                + evaluator_topics(self.source, bool(timing)),
                'report_file': str(self.paths.report(EVALUATOR))}, **sender}

    def check(self) -> None:
        """Refuse, before anything is created or started, what the run could not do."""
        if self.options.play is not None:
            self.source = play_source(self.options.play)
        check_nodes(self.run_settings, self.node_parameters([0, 0, 0]), COMMAND_OPTIONS)
        self.paths.check(self.options.overwrite)
        check_report(None if self.options.report is None else str(self.options.report))

    def __enter__(self) -> HilSession:
        self.check()
        self.paths.create([EVALUATOR, self._sender])
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.probe = StatusProbe(self.signals)
        self.evaluator = start_node(EVALUATOR, self.node_parameters([0, 0, 0])[EVALUATOR],
                                    self.paths.log(EVALUATOR), idle=self.options.recorder_idle)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> List[Optional[int]]:
        """Stop what still runs (emulator first); return the exit codes."""
        codes = stop_nodes([p for p in (self.emulator, self.evaluator) if p is not None])
        self.emulator = self.evaluator = None
        if self.probe is not None:
            self.probe.close()
            self.probe = None
        return codes

    def _sensor_subscribers(self) -> List[int]:
        assert self.probe is not None
        return self.probe.subscribers((topics.IMU_RAW, topics.DELTA_ANGLE, topics.TRUTH))

    def run(self) -> HilReport:
        """
        Run the emulator past the stack; return the judged report (written to ``report``).

        Raises HilFailed when the stack could not be judged at all (no stack came, the
        evaluator did not start); a signal noted in ``signals`` ends the run early with the
        report of what was judged, marked interrupted.
        """
        probe, o = self.probe, self.options
        assert probe is not None and self.evaluator is not None, 'use the session in a with'
        interrupted = ''
        try:
            self._start_emulator(probe, o)
            while self.emulator is not None and self.emulator.poll() is None:
                probe.spin(0.2)
            self._settle()
        except Interrupted as stop:
            interrupted = signal.Signals(stop.signum).name
        except SharedDomain as error:
            return self._failed(f'{error}; stopped')
        last = probe.status.values()
        codes = self.close()
        tacts, faults = self._sent()
        report = report_from_status(self._evaluator_values(last), o.thresholds, tacts, o.clock,
                                    faults)
        report.bag = str(self.paths.bag)
        report.interrupted = interrupted or None
        if any(code != 0 for code in codes):
            reasons = [error_line(self.paths.log(n)) for n in (self._sender, EVALUATOR)]
            report.failures.append(f'a node failed (exit codes {codes}): '
                                   + '; '.join(r for r in reasons if r))
            report.passed = False
        if interrupted:
            report.failures.append(f'interrupted by {interrupted}')
            report.passed = False
        plot = plot_bag(self.paths.bag) if self.paths.bag.exists() else None
        report.plot = str(plot) if plot else None
        self._write(report)
        return report

    def _start_emulator(self, probe: StatusProbe, o: HilOptions) -> None:
        """Wait for the evaluator and the stack, then start the emulator."""
        assert self.evaluator is not None
        if not probe.wait_until(lambda: probe.status.publishers.get(topics.TRUTH, -1) >= 0,
                                NODE_START_TIMEOUT_S, [self.evaluator]):
            reason = error_line(self.paths.log(EVALUATOR)) or 'no status within ' \
                f'{NODE_START_TIMEOUT_S:g} s'
            self._failed(f'the evaluator did not start: {reason}', raise_it=True)
        # The evaluator records imu/data_raw and imu/delta_angle: one subscription on each;
        # the stack under test adds at least one more. The evaluator itself must see the
        # stack's publisher (its status says so), and discovery settle both ways.
        if not probe.wait_until(lambda: probe.status.publishers.get(o.estimate_topic, 0) >= 1
                                and sum(self._sensor_subscribers()[:2])
                                > EVALUATOR_SENSOR_READERS, o.wait_s, [self.evaluator]):
            self._failed(f'no stack within {o.wait_s:g} s: nothing publishes '
                         f'{o.estimate_topic} and subscribes to {topics.IMU_RAW} or '
                         f'{topics.DELTA_ANGLE}', raise_it=True)
        probe.spin(START_SETTLE_S)
        probe.guard_domain([self.evaluator], 'qref hil')
        sender = self._sender
        self.emulator = start_node(sender, self.node_parameters(self._sensor_subscribers())[
            sender], self.paths.log(sender))

    @property
    def _sender(self) -> str:
        """Name the node that sends the stack its samples: the emulator, or the bag player."""
        return EMULATOR if self.source is None else PLAYER

    def _failed(self, reason: str, raise_it: bool = False) -> HilReport:
        """Stop everything; report a run that judged nothing because of ``reason``."""
        self.close()
        report = HilReport(passed=False, failures=[reason],
                           thresholds=dict(self.options.thresholds), tacts=self._sent()[0],
                           bag=str(self.paths.bag))
        self._write(report)
        if raise_it:
            raise HilFailed(report)
        return report

    def _sent(self) -> Tuple[int, Optional[Dict[str, int]]]:
        """Tacts sent, and the timing-fault counts when the sensor had faults."""
        if self.source is not None:
            return played(self.paths.report(PLAYER), self.source)
        published = emulator_report(self.paths.report(EMULATOR))
        if published is None:
            return 0, None
        timed = self.options.timing is not None
        return published.published_tacts, published.timing if timed else None

    def _settle(self) -> None:
        """Let the last estimates arrive: until none came for SETTLE_S (at most a limit)."""
        assert self.probe is not None
        deadline = time.monotonic() + DRAIN_LIMIT_S
        seen, quiet_since = -1, time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - quiet_since < SETTLE_S:
            self.probe.spin(0.2)
            if self.probe.status.estimates != seen:
                seen, quiet_since = self.probe.status.estimates, time.monotonic()

    def _evaluator_values(self, last: Dict[str, Any]) -> Dict[str, Any]:
        """Return the evaluator's closing report, or its last status if it wrote none."""
        try:
            return json.loads(self.paths.report(EVALUATOR).read_text(encoding='utf-8'))
        except (OSError, ValueError):
            return last

    def _write(self, report: HilReport) -> None:
        """Write the JSON report where asked, atomically."""
        if self.options.report is None:
            return
        target = Path(self.options.report)
        temporary = target.with_name(f'.{target.name}.tmp')
        temporary.write_text(report.to_json() + '\n', encoding='utf-8')
        os.replace(temporary, target)

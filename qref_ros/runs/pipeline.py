"""
``qref run``: the three nodes over real DDS in two processes, until the run is recorded.

The emulator in one process, the integrator and the evaluator composed in another
(ros.nodes.consumers; ``compose=False`` starts them apart): two processes for the machine's
two cores, and the integrator-evaluator ping-pong inside one. The consumers poll their readers
(every 10 ms in real time, 5 ms in fast mode) instead of waking per message
(docs/architecture.md, "DDS").

Order: start the consumers; wait until the evaluator reports that it is matched with the
integrator's publishers; start gyro_emulator, which itself waits until its three topics have
their subscribers (and, in fast mode, paces itself by ``drift/error``); wait for it to finish;
wait until the evaluator has recorded every published message; SIGINT both; print the drift
summary of the bag and plot it next to the bag. The processes are started, watched and
stopped by runs.processes, as for ``qref hil``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Dict, List, Mapping, Optional, TYPE_CHECKING

from qref_ros.ros import topics
from qref_ros.ros.environment import SharedDomain
from qref_ros.runs.processes import (check_nodes, COMMAND_OPTIONS, emulator_parameters,
                                     emulator_report, error_line, NODE_START_TIMEOUT_S, plot_bag,
                                     RunPaths, start_node, StatusProbe, stop_nodes)
from qref_ros.runs.settings import RunSettings
from qref_ros.signals import Interrupted, noted
import yaml

if TYPE_CHECKING:
    from qref_ros.imu.timing import TimingConfig

DRAIN_TIMEOUT_S = 60.0
INTERRUPT_DRAIN_TIMEOUT_S = 10.0
REALTIME_POLL_S = 0.01
"""Real time: the consumers take their messages every 10 ms instead of waking per message."""
FAST_POLL_S = 0.005
"""Fast mode: the consumers and the emulator's flow-control reader take their messages every
5 ms. The consumers are CPU-bound and pay a fixed cost per batch; at 2 ms the cost per batch
dominates, at 10 ms the 400-tact window is used up before a drain comes round (figures:
docs/performance.md)."""
FAST_FLOW_WINDOW = 400
"""Fast mode: tacts the emulator may run ahead of drift/error; well inside the history depth
(topics.QOS_DEPTH), so a slow consumer never makes a writer drop what it has not taken."""
FAULTY_FLOW_TIMEOUT_S = 1.0
"""Fast mode with timing faults: the emulator moves on a batch after this long without
drift/error, since the integrator, a stack like any other, may answer few faulty samples."""
CONSUMERS = ('attitude_integrator', 'drift_evaluator')
"""The nodes ros.nodes.consumers composes (upstream first), by their parameter sections."""
EMULATOR = 'gyro_emulator'


@dataclass(frozen=True)
class PipelineOptions:
    """How ``qref run`` runs the pipeline (besides the run settings)."""

    clock: str = 'fast'
    rate_factor: float = 1.0
    bag: Path = Path('out/qref_run')
    overwrite: bool = False
    quiet: bool = False
    emulator_extra: Dict[str, object] = field(default_factory=dict)
    """More gyro_emulator parameters (IMU errors; benchmarks: lateness_file, …)."""
    compose: bool = True
    """The integrator and the evaluator in one process (ros.nodes.consumers), or one each."""
    recorder_idle: bool = False
    """The integrator and the evaluator at SCHED_IDLE (processes.RECORDER_IDLE_HELP)."""
    timing: Optional[TimingConfig] = None
    """The sensor's timing faults (their parameters are in ``emulator_extra``)."""


def expected_records(increments: int, truths: int,
                     faults: Optional[Mapping[str, int]] = None) -> Dict[str, int]:
    """
    Return the recorded counts (bag topic → messages) of a complete bag.

    With timing faults (``faults``: the emulator's counts) the sensor topics and
    imu/time_reference hold the samples sent; what the integrator makes of a faulty stream
    is its own, so its estimates are not counted.
    """
    if faults is not None:
        sent = int(faults.get('samples_sent', 0))
        return {**{topics.absolute(t): sent for t in (topics.DELTA_ANGLE, topics.DELTA_VELOCITY,
                                                      topics.IMU_RAW, topics.TIME_REFERENCE)},
                topics.absolute(topics.TRUTH): truths}
    per_tact = (topics.DELTA_ANGLE, topics.DELTA_VELOCITY, topics.IMU_RAW, topics.ATTITUDE,
                topics.IMU_DATA, topics.DRIFT_ERROR)
    return {**{topics.absolute(t): increments for t in per_tact},
            topics.absolute(topics.TRUTH): truths}


def _expected(paths: RunPaths, options: PipelineOptions, steps: int) -> Dict[str, int]:
    """Return the complete bag's counts: by the tacts, or with timing faults what was sent."""
    if options.timing is None:
        return expected_records(steps, steps + 1)
    published = emulator_report(paths.report(EMULATOR))
    return expected_records(steps, steps + 1, published.timing if published else {})


def sensor_readers(composed: bool) -> List[int]:
    """
    Return the subscriptions the emulator waits for on imu/data_raw, delta_angle and truth.

    The evaluator records imu/data_raw and takes delta_angle and truth, as the integrator
    does; composed in one process, their polled readers share one subscription per topic.
    """
    return [1, 1, 1] if composed else [1, 2, 2]


def node_parameters(run: RunSettings, options: PipelineOptions,
                    paths: RunPaths) -> Dict[str, Dict[str, object]]:
    """Return the parameters ``qref run`` gives each node, by node."""
    fast = options.clock == 'fast'
    poll = FAST_POLL_S if fast else REALTIME_POLL_S
    pacing: Dict[str, object] = ({'flow_control_topic': topics.DRIFT_ERROR, 'poll_period': poll,
                                  'flow_control_window': FAST_FLOW_WINDOW} if fast else {})
    if fast and options.timing is not None:  # the integrator may answer few faulty samples
        pacing['flow_control_timeout'] = FAULTY_FLOW_TIMEOUT_S
    return {
        'drift_evaluator': {'bag': str(paths.bag), 'overwrite': bool(options.overwrite),
                            'frame': run.frame, 'poll_period': poll,
                            'algorithm': run.algorithm.name,
                            'normalize': run.algorithm.normalize,
                            **({'bag_topics': [*topics.DEFAULT_BAG_TOPICS,
                                               topics.TIME_REFERENCE]}
                               if options.timing is not None else {})},
        'attitude_integrator': {'algorithm': run.algorithm.name,
                                'normalize': run.algorithm.normalize, 'poll_period': poll},
        EMULATOR: emulator_parameters(run, options.clock, options.rate_factor,
                                      sensor_readers(options.compose), paths.report(EMULATOR),
                                      {**pacing, **options.emulator_extra})}


def preflight(run: RunSettings, options: PipelineOptions) -> RunPaths:
    """
    Refuse, before anything is started or created, what a node would refuse at its start.

    The nodes' parameters and the stamps (processes.check_nodes), then the bag, its logs
    folder and its plot (RunPaths.check). The refusal names the option as the user gave it.
    """
    paths = RunPaths.of(options.bag)
    check_nodes(run, node_parameters(run, options, paths), COMMAND_OPTIONS)
    paths.check(options.overwrite)
    return paths


def run_pipeline(run: RunSettings, options: PipelineOptions) -> int:
    """Run the pipeline as ``qref run`` describes; return the exit code."""
    paths = preflight(run, options)
    paths.create([EMULATOR, *CONSUMERS])
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    params = node_parameters(run, options, paths)
    with noted() as signals:
        probe = StatusProbe(signals)
        procs: List[subprocess.Popen] = []
        emulator: Optional[subprocess.Popen] = None
        interrupted, shared, complete, wall_s = 0, '', False, 0.0
        try:
            procs = _start_consumers(params, paths, options)
            if not probe.wait_until(lambda: all(probe.status.publishers.get(t, 0) >= 1 for t in (
                    topics.ATTITUDE, topics.IMU_DATA)), NODE_START_TIMEOUT_S, procs):
                print(f'qref run: error: the evaluator and integrator did not connect within '
                      f'{NODE_START_TIMEOUT_S:g} s (logs in {paths.logs})', file=sys.stderr)
                stop_nodes(procs)
                return 1
            probe.guard_domain(procs, 'qref run')
            emulator = start_node(EMULATOR, params[EMULATOR], paths.log(EMULATOR))
            started = time.monotonic()
            wall_s = _follow(emulator, procs, probe, run.steps, options.quiet, started)
            expected = _expected(paths, options, run.steps)
            complete = probe.wait_until(lambda: probe.has_recorded(expected), DRAIN_TIMEOUT_S,
                                        procs)
        except Interrupted as stop:
            interrupted = stop.signum
        except SharedDomain as error:
            shared = (f'{error} (stopped; the bag {paths.bag} holds what was recorded until '
                      'then' + (", and may hold the other pipeline's messages)" if emulator
                                else ')'))
        finally:
            codes: List[Optional[int]] = []
            probe.guard = False  # stopping now: the drain below must not raise
            if emulator is not None:
                codes = stop_nodes([emulator])
            if interrupted:
                complete = _drain_after_interrupt(probe, procs, paths, signals)
            codes = stop_nodes(procs) + codes
            probe.close()
    if shared:
        if emulator is not None and not options.quiet and _is_terminal(sys.stderr):
            print(file=sys.stderr)  # end the progress line
        print(f'qref run: error: {shared}', file=sys.stderr)
        return 1
    return _report(paths, run.steps, codes, complete, interrupted, wall_s,
                   _expected(paths, options, run.steps))


def _start_consumers(params: Dict[str, Dict[str, object]], paths: RunPaths,
                     options: PipelineOptions) -> List[subprocess.Popen]:
    """Start the integrator and the evaluator: composed in one process, or one each."""
    if not options.compose:
        return [start_node(name, params[name], paths.log(name), idle=options.recorder_idle)
                for name in CONSUMERS]
    params_file = paths.logs / 'consumers.yaml'
    params_file.write_text(yaml.safe_dump({name: {'ros__parameters': params[name]}
                                           for name in CONSUMERS}))
    return [start_node('consumers', {}, paths.log('consumers'), params_file,
                       idle=options.recorder_idle)]


def _follow(emulator: subprocess.Popen, procs: List[subprocess.Popen], probe: StatusProbe,
            steps: int, quiet: bool, started: float) -> float:
    """
    Spin until the emulator ends (or a consumer dies); return the wall time it took.

    Unless ``quiet``, the tacts matched are shown on stderr: on a terminal one line redrawn
    in place (carriage return), elsewhere (a log file, CI) a plain line at each tenth of the run.
    """
    consumer_died = False
    terminal = _is_terminal(sys.stderr)
    shown = MatchedLines(steps, terminal)
    while emulator.poll() is None:
        consumer_died = any(p.poll() is not None for p in procs)
        if consumer_died:
            break  # e.g. the recorder's disk is full: no point publishing on
        probe.spin(0.5)
        if not quiet:
            shown(probe.status.matched, sys.stderr)
    if not quiet and terminal:
        print(file=sys.stderr)
    return 0.0 if consumer_died else time.monotonic() - started


def _is_terminal(stream: Any) -> bool:
    """Tell whether ``stream`` is a terminal (a closed or detached stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class MatchedLines:
    """``qref run``'s count of tacts matched: redrawn in place on a terminal, else by tenths."""

    def __init__(self, steps: int, terminal: bool) -> None:
        self.steps = steps
        self.terminal = terminal
        self.tenths = 0

    def __call__(self, matched: int, stream: Any) -> None:
        """Show ``matched`` of the run's tacts on ``stream``."""
        if self.terminal:
            print(f'\rqref run: {matched} / {self.steps} tacts matched', end='', file=stream)
            return
        tenths = int(10 * min(matched / self.steps, 1.0) + 1e-9) if self.steps else 10
        if tenths > self.tenths:
            self.tenths = tenths
            print(f'qref run: {matched} / {self.steps} tacts matched ({10 * tenths} %)',
                  file=stream, flush=True)


def _drain_after_interrupt(probe: StatusProbe, procs: List[subprocess.Popen],
                           paths: RunPaths, signals: List[int]) -> bool:
    """
    After SIGINT/SIGTERM: let the recorder take what the stopped emulator had published.

    The emulator is stopped first and reports how many tacts it published; the evaluator is
    stopped once it has recorded all of them (or after ``INTERRUPT_DRAIN_TIMEOUT_S``, or at
    a second signal), so an interrupted run's bag holds exactly what was published.
    """
    published = emulator_report(paths.report(EMULATOR))
    if published is None:
        return True
    expected = expected_records(published.published_tacts, published.truths,
                                published.timing or None)
    signals.clear()  # the first signal is handled; a second one ends the drain
    try:
        return probe.wait_until(lambda: probe.has_recorded(expected),
                                INTERRUPT_DRAIN_TIMEOUT_S, procs)
    except Interrupted:
        return False


def _report(paths: RunPaths, steps: int, codes: List[Optional[int]], complete: bool,
            interrupted: int, wall_s: float, expected: Dict[str, int]) -> int:
    from qref_ros.bag import BagError, read_bag_info

    bag, logs = paths.bag, paths.logs
    try:
        info = read_bag_info(bag)
    except BagError as error:  # e.g. its file was moved away while it was recorded
        print(f'qref run: error: the bag cannot be read after the run: {error} (logs in '
              f'{logs})', file=sys.stderr)
        return 1
    print(f'bag               {bag} ({info.message_count} messages)')
    for name, topic in info.topics.items():
        print(f'  {name:<24} {topic.message_count}')
    published = emulator_report(paths.report(EMULATOR))
    span_s = published.span_s if published is not None else 0.0
    if wall_s > 0 and span_s:
        print(f'throughput        {steps / span_s:.0f} tacts/s ({steps} tacts in {span_s:.3f} s '
              f'from tact 0 to the last one recorded; {wall_s:.2f} s with start-up)')
    plot = plot_bag(bag)
    if plot is not None:
        print(f'plot              {plot}')
    if any(code != 0 for code in codes):
        reasons = [line for line in (error_line(log) for log in sorted(logs.glob('*.log')))
                   if line]
        print(f'qref run: error: {"; ".join(reasons) or "a node failed"} (node exit codes '
              f'{codes}, logs in {logs})', file=sys.stderr)
        return 1
    if interrupted:
        print(f'qref run: interrupted by {signal.Signals(interrupted).name}; the bag {bag} holds '
              + ('every message published until then' if complete else
                 'what was recorded (the recorder had not taken everything published)'),
              file=sys.stderr)
        return 128 + interrupted
    if not complete:
        print(f'qref run: error: the bag does not hold every published message of the {steps} '
              f'tacts (logs in {logs})', file=sys.stderr)
        return 1
    held = {name: topic.message_count for name, topic in info.topics.items()}
    short = [(topic, held.get(topic, 0), count)
             for topic, count in expected.items()
             if held.get(topic, 0) < count]
    if short:  # the recorder wrote them all: something else changed the bag meanwhile
        topic, found, count = short[0]
        print(f'qref run: error: the bag {bag} ({info.state}) holds {found} of the {count} '
              f'{topic} messages the recorder wrote: it was changed while it was recorded',
              file=sys.stderr)
        return 1
    return 0

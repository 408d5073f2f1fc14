"""
``qref run``: the three nodes over real DDS in two processes, until the run is recorded.

The emulator in one process, the integrator and the evaluator composed in another
(ros.nodes.consumers; ``compose=False`` starts them apart): two processes for the machine's two
cores, and the integrator-evaluator ping-pong inside one. The consumers poll their readers
(every 10 ms in real time, 5 ms in fast mode) instead of waking per message
(docs/architecture.md, "DDS").

Order: start the consumers; wait until the evaluator reports that it
is matched with the integrator's publishers; start gyro_emulator, which itself waits until its
three topics have their subscribers (and, in fast mode, paces itself by ``drift/error``); wait
for it to finish; wait until the evaluator has recorded every published message; SIGINT both;
print the drift summary of the bag and plot it next to the bag. The nodes tell ``qref run``
what they did through typed status (stream.status) on drift/status and the emulator's report
file, never through their printed lines.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Dict, List, Optional

from qref_ros.ros import topics
from qref_ros.ros.environment import (check_domain_id, duplicates, LEASE_WAIT_S,
                                      shared_domain_line, SharedDomain)
from qref_ros.runs.settings import RunSettings
from qref_ros.stream.status import EmulatorStatus, EvaluatorStatus
import yaml

NODE_START_TIMEOUT_S = 60.0
DRAIN_TIMEOUT_S = 60.0
INTERRUPT_DRAIN_TIMEOUT_S = 10.0
REALTIME_POLL_S = 0.01
"""Real time: the consumers take their messages every 10 ms instead of waking per message."""
FAST_POLL_S = 0.005
"""Fast mode: the consumers and the emulator's flow-control reader take their messages every
5 ms. The consumers are CPU-bound and pay a fixed cost per batch: 5 ms drains ran 9,931
tacts/s (median of 5) against 9,243 at 2 ms and 8,761 at 10 ms, where the 400-tact window
is used up before a drain comes round."""
FAST_FLOW_WINDOW = 400
"""Fast mode: tacts the emulator may run ahead of drift/error; well inside the history depth
(ros.topics.QOS_DEPTH), so a slow consumer never makes a writer drop what it has not taken."""
CONSUMERS = ('attitude_integrator', 'drift_evaluator')
"""The nodes ros.nodes.consumers composes (upstream first), by their parameter sections."""
RECORDER_IDLE_HELP = (
    'run the recording nodes at SCHED_IDLE: any other process preempts them at once, so an '
    'outside stack on this machine gets its messages with less delay; they work when a core '
    f'is free and catch up from their queue ({topics.QOS_DEPTH} messages a topic). If the '
    'machine stays busy longer, messages are lost: qref run then exits 1, qref hil counts '
    'them in its report (status missing_truth_tacts, missing_estimate_tacts)')
"""What ``--recorder-idle`` does (qref run, qref hil)."""
REALTIME_PRIORITY = 20
"""SCHED_FIFO priority asked for the emulator's publishing thread in realtime mode; without
the privilege the emulator warns in its log and runs at normal priority."""


def _param(name: str, value: object) -> List[str]:
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, float):
        text = repr(value)
    elif isinstance(value, (list, tuple)):
        text = '[' + ','.join(str(v) for v in value) + ']'
    else:
        text = str(value)
    return ['-p', f'{name}:={text}']


def _die_with_parent() -> None:
    """In the child: SIGTERM when ``qref run`` dies (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def _idle_scheduling() -> None:
    """In the child: SCHED_IDLE, which its threads inherit (lowering needs no privilege)."""
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


def start_node(name: str, params: Dict[str, object], log: Path,
               params_file: Optional[Path] = None, idle: bool = False) -> subprocess.Popen:
    """
    Start one node process in a process group of its own (same session).

    ``idle``: at SCHED_IDLE, so any other process that wakes up preempts it at once (see
    ``RECORDER_IDLE_HELP``).

    Its own process group: a Ctrl-C in the terminal reaches ``qref run`` alone, which then
    stops the nodes in order (emulator first, the recorder after it has drained); the nodes
    still get SIGTERM if ``qref run`` itself is killed. Not a session of its own: with the
    kernel's scheduler autogroups (one per session) the three nodes' message ping-pong ran
    about 5 times slower (1.1k instead of 5.8k tacts/s here).
    """
    args = [sys.executable, '-m', f'qref_ros.ros.nodes.{name}', '--ros-args']
    if params_file is not None:
        args += ['--params-file', str(params_file)]
    for key, value in params.items():
        args += _param(key, value)

    def prepare() -> None:
        _die_with_parent()
        if idle:
            _idle_scheduling()

    return subprocess.Popen(args, stdout=log.open('w'), stderr=subprocess.STDOUT,
                            process_group=0, preexec_fn=prepare)


def emulator_report(path: Path) -> Optional[EmulatorStatus]:
    """Return what the emulator wrote in its report file at exit, None if it wrote none."""
    try:
        return EmulatorStatus.from_dict(json.loads(path.read_text(encoding='utf-8')))
    except (OSError, ValueError):
        return None


def expected_records(increments: int, truths: int) -> Dict[str, int]:
    """Return the recorded counts (bag topic → messages) of a complete bag."""
    per_tact = (topics.DELTA_ANGLE, topics.IMU_RAW, topics.ATTITUDE, topics.IMU_DATA,
                topics.DRIFT_ERROR)
    return {**{topics.absolute(t): increments for t in per_tact},
            topics.absolute(topics.TRUTH): truths}


class StatusProbe:
    """
    Reads drift/status in this process: what the evaluator has matched and recorded.

    Once ``guard`` is set (when tact 0 may go), every spin also looks at the graph, and raises
    SharedDomain when another pipeline's nodes join this one's domain.
    """

    def __init__(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node('qref_run_probe', context=self.context)
        self.status = EvaluatorStatus()
        self.node.create_subscription(DiagnosticArray, topics.DRIFT_STATUS, self._on_status,
                                      topics.STATUS_DEPTH)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.guard = False

    def duplicates(self) -> List[str]:
        """Return the pipeline nodes the graph now holds twice or more (ros_environment)."""
        return duplicates(self.node.get_node_names_and_namespaces())

    def _on_status(self, msg: Any) -> None:
        for status in msg.status:
            if status.name == EvaluatorStatus.NAME:
                self.status = EvaluatorStatus.from_pairs([(kv.key, kv.value)
                                                          for kv in status.values])

    def has_recorded(self, expected: Dict[str, int]) -> bool:
        """Whether the evaluator reported at least ``expected`` messages per bag topic."""
        recorded = self.status.recorded
        return all(recorded.get(topic, -1) >= n for topic, n in expected.items())

    def spin(self, seconds: float) -> None:
        """Process incoming status for about ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))
            if SIGNALS:
                raise Interrupted()
            found = self.duplicates() if self.guard else []
            if found:
                raise SharedDomain(shared_domain_line(found))

    def close(self) -> None:
        """Shut the probe's node and context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def wait_until(probe: StatusProbe, ready: Callable[[], bool], timeout_s: float,
               procs: List[subprocess.Popen]) -> bool:
    """Spin the probe until ``ready()``; False at the deadline or when a process died."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if ready():
            return True
        if any(p.poll() is not None for p in procs):
            return False
        probe.spin(0.2)
    return ready()


def guard_domain(probe: StatusProbe, procs: List[subprocess.Popen], command: str) -> None:
    """
    Before tact 0: wait until no other node has this pipeline's names, then guard the probe.

    Raise SharedDomain if another stays longer than a DDS lease. A duplicate may be a process
    that was killed and has not left the graph yet, so it gets LEASE_WAIT_S to leave; the wait
    is said on stderr, not kept silent.
    """
    found = probe.duplicates()
    if found:
        print(f'{command}: waiting up to {LEASE_WAIT_S:g} s: {shared_domain_line(found)} (a '
              'process that died leaves when its DDS lease ends)', file=sys.stderr)
        if not wait_until(probe, lambda: not probe.duplicates(), LEASE_WAIT_S, procs) \
                and probe.duplicates():
            raise SharedDomain(shared_domain_line(probe.duplicates()))
    probe.guard = True


def stop_nodes(procs: List[subprocess.Popen], timeout_s: float = 20.0) -> List[Optional[int]]:
    """SIGINT each process, wait (kill at the timeout); return their exit codes."""
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    codes: List[Optional[int]] = []
    for proc in procs:
        try:
            codes.append(proc.wait(timeout=timeout_s))
        except subprocess.TimeoutExpired:
            proc.kill()
            codes.append(proc.wait())
    return codes


class Interrupted(Exception):
    """A SIGINT or SIGTERM arrived while the probe was spinning."""


SIGNALS: List[int] = []
"""SIGINT/SIGTERM received by ``qref run``; checked between spins of the probe."""


@dataclass(frozen=True)
class PipelineOptions:
    """How ``qref run`` runs the pipeline (besides the run settings)."""

    clock: str = 'fast'
    rate_factor: float = 1.0
    bag: Path = Path('out/qref_run')
    overwrite: bool = False
    quiet: bool = False
    emulator_extra: Dict[str, object] = field(default_factory=dict)
    """More gyro_emulator parameters (benchmarks: lateness_file, realtime_priority, …)."""
    compose: bool = True
    """The integrator and the evaluator in one process (ros.nodes.consumers), or one each."""
    recorder_idle: bool = False
    """The integrator and the evaluator at SCHED_IDLE (``RECORDER_IDLE_HELP``)."""


OPTIONS_OF = {'rate_factor': '--rate-factor', 'clock': '--clock', 'bag': '--bag',
              'overwrite': '--overwrite'}
"""The ``qref run`` option behind a node parameter that is not a run setting."""


@dataclass(frozen=True)
class RunPaths:
    """Where ``qref run`` writes: the bag, the node logs and the plot beside it."""

    bag: Path
    logs: Path
    plot: Path

    @classmethod
    def of(cls, bag: Path) -> RunPaths:
        """Return the paths of a run recording ``bag`` ('.' and '..' resolved to a name)."""
        if bag.name in ('', '.', '..'):
            bag = Path(os.path.abspath(bag))
        return cls(bag, bag.parent / f'{bag.name}_logs', bag.parent / f'{bag.name}_drift.png')

    @property
    def report(self) -> Path:
        """Return where the emulator writes its closing report."""
        return self.logs / 'gyro_emulator.json'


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
    return {
        'drift_evaluator': {'bag': str(paths.bag), 'overwrite': bool(options.overwrite),
                            'frame': run.frame, 'poll_period': poll},
        'attitude_integrator': {'algorithm': run.algorithm.name,
                                'normalize': run.algorithm.normalize, 'poll_period': poll},
        'gyro_emulator': {
            'model': run.model_name, **run.params, 'dt': run.dt, 'duration': run.duration,
            'clock': options.clock, 'rate_factor': options.rate_factor,
            **({'flow_control_topic': topics.DRIFT_ERROR, 'poll_period': poll,
                'flow_control_window': FAST_FLOW_WINDOW} if fast
               else {'realtime_priority': REALTIME_PRIORITY}),
            'start_on': 'min_subscribers', 'min_subscribers': sensor_readers(options.compose),
            'report_file': str(paths.report),
            **options.emulator_extra}}


def preflight(run: RunSettings, options: PipelineOptions) -> RunPaths:
    """
    Refuse, before anything is started or created, what a node would refuse at its start.

    First the ROS domain (qref_ros.ros.environment). Every node parameter is checked by that
    node's own Spec table (generated from the same registries as the options), then the
    stamps (now + the duration must fit ROS Time), the names and files the nodes would check,
    and the bag: creatable and writable, not something that is not a bag, and its logs folder
    and plot free to be written. ValueError names the option as the user gave it.
    """
    from qref_ros.bag.writer import refusal
    from qref_ros.checks import directory_problem, refuse
    from qref_ros.core.timegrid import check_end, tact_ns
    from qref_ros.ros.nodes import attitude_integrator, drift_evaluator, gyro_emulator
    from qref_ros.ros.nodes.parameters import start_checks

    check_domain_id()
    paths = RunPaths.of(options.bag)
    labels = {**OPTIONS_OF, **run.spelling.options}
    specs = {'drift_evaluator': drift_evaluator.SPECS, 'gyro_emulator': gyro_emulator.SPECS,
             'attitude_integrator': attitude_integrator.SPECS}
    for node, values in node_parameters(run, options, paths).items():
        table = {spec.name: spec for spec in specs[node]}
        for name, value in values.items():
            if name not in table:
                raise ValueError(f'{name} = {value!r} is not a {node} parameter')
            reason = table[name].check(value)
            if reason:
                raise run.spelling.error(reason.named(labels))
        reason = start_checks({k: v for k, v in values.items()
                               if k not in ('bag', 'report_file')})
        if reason:
            raise reason.within(node)
    now = time.time_ns()
    check_end(run.spelling.label('duration'), run.duration, now,
              now + run.steps * tact_ns(run.dt))
    shown = str(options.bag)
    refused = refusal('--bag', options.bag, options.overwrite, '--overwrite')
    if refused:
        raise refused
    if os.path.lexists(paths.logs) and not paths.logs.is_dir():
        raise refuse('--bag', shown, f'the node logs go to {paths.logs}, which exists and is '
                     'not a directory')
    if paths.plot.is_dir() or (os.path.lexists(paths.plot) and not paths.plot.is_file()):
        raise refuse('--bag', shown, f'the drift plot goes to {paths.plot}, which exists and '
                     'is not a file')
    problem = directory_problem(paths.logs)
    if problem:
        raise refuse('--bag', shown, f'the node logs go to {paths.logs}: {problem}')
    return paths


def run_pipeline(run: RunSettings, options: PipelineOptions) -> int:
    """Run the pipeline as ``qref run`` describes; return the exit code."""
    steps = run.steps
    paths = preflight(run, options)
    bag, logs, report = paths.bag, paths.logs, paths.report
    SIGNALS.clear()
    bag.parent.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    logs.mkdir(exist_ok=True)
    report.unlink(missing_ok=True)
    params = node_parameters(run, options, paths)

    def interrupt(signum, frame) -> None:
        # Only note it: raising here could land inside an rclpy (pybind11) call, which turns
        # the exception into a RuntimeError. The probe raises Interrupted between spins.
        SIGNALS.append(signum)

    previous = {s: signal.signal(s, interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    probe = StatusProbe()
    procs: List[subprocess.Popen] = []
    emulator: Optional[subprocess.Popen] = None
    interrupted, shared = 0, ''
    try:
        if options.compose:
            consumers = {name: params[name] for name in CONSUMERS}
            params_file = logs / 'consumers.yaml'
            params_file.write_text(yaml.safe_dump({name: {'ros__parameters': values}
                                                   for name, values in consumers.items()}))
            procs.append(start_node('consumers', {}, logs / 'consumers.log', params_file,
                                    idle=options.recorder_idle))
        else:
            procs += [start_node(name, params[name], logs / f'{name}.log',
                                 idle=options.recorder_idle) for name in CONSUMERS]
        linked = wait_until(probe, lambda: all(probe.status.publishers.get(t, 0) >= 1 for t in (
            topics.ATTITUDE, topics.IMU_DATA)), NODE_START_TIMEOUT_S, procs)
        if not linked:
            print(f'qref run: error: the evaluator and integrator did not connect within '
                  f'{NODE_START_TIMEOUT_S:g} s (logs in {logs})', file=sys.stderr)
            stop_nodes(procs)
            return 1
        guard_domain(probe, procs, 'qref run')
        emulator = start_node('gyro_emulator', params['gyro_emulator'],
                              logs / 'gyro_emulator.log')
        started = time.monotonic()
        consumer_died = False
        while emulator.poll() is None:
            consumer_died = any(p.poll() is not None for p in procs)
            if consumer_died:
                break  # e.g. the recorder's disk is full: no point publishing on
            probe.spin(0.5)
            if not options.quiet:
                print(f'\rqref run: {probe.status.matched} / {steps} tacts matched', end='',
                      file=sys.stderr)
        if not options.quiet:
            print(file=sys.stderr)
        wall_s = 0.0 if consumer_died else time.monotonic() - started
        expected = expected_records(steps, steps + 1)
        complete = wait_until(probe, lambda: probe.has_recorded(expected), DRAIN_TIMEOUT_S,
                              procs)
    except Interrupted:
        interrupted, complete, wall_s = SIGNALS[0], False, 0.0
    except SharedDomain as error:
        shared = (f'{error} (stopped; the bag {bag} holds what was recorded until then'
                  + (", and may hold the other pipeline's messages)" if emulator else ')'))
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        codes = []
        probe.guard = False  # stopping now: the drain below must not raise
        if emulator is not None:
            codes = stop_nodes([emulator])
        if interrupted:
            complete = _drain_after_interrupt(probe, procs, report)
        codes = stop_nodes(procs) + codes
        probe.close()
    if shared:
        if emulator is not None and not options.quiet:
            print(file=sys.stderr)  # end the progress line
        print(f'qref run: error: {shared}', file=sys.stderr)
        return 1
    return _report(bag, steps, codes, complete, interrupted, wall_s, logs)


def _drain_after_interrupt(probe: StatusProbe, procs: List[subprocess.Popen],
                           report: Path) -> bool:
    """
    After SIGINT/SIGTERM: let the recorder take what the stopped emulator had published.

    The emulator is stopped first and reports how many tacts it published; the evaluator is
    stopped once it has recorded all of them (or after ``INTERRUPT_DRAIN_TIMEOUT_S``, or at
    a second signal), so an interrupted run's bag holds exactly what was published.
    """
    published = emulator_report(report)
    if published is None:
        return True
    expected = expected_records(published.published_tacts, published.truths)
    SIGNALS.clear()  # the first signal is handled; a second one ends the drain
    previous = {s: signal.signal(s, lambda signum, frame: SIGNALS.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return wait_until(probe, lambda: probe.has_recorded(expected),
                          INTERRUPT_DRAIN_TIMEOUT_S, procs)
    except Interrupted:
        return False
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _report(bag: Path, steps: int, codes: List[Optional[int]], complete: bool,
            interrupted: int, wall_s: float, logs: Path) -> int:
    from qref_ros.bag import BagError, read_bag_info

    try:
        info = read_bag_info(bag)
    except BagError as error:  # e.g. its file was moved away while it was recorded
        print(f'qref run: error: the bag cannot be read after the run: {error} (logs in '
              f'{logs})', file=sys.stderr)
        return 1
    print(f'bag               {bag} ({info.message_count} messages)')
    for name, topic in info.topics.items():
        print(f'  {name:<24} {topic.message_count}')
    published = emulator_report(logs / 'gyro_emulator.json')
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
             for topic, count in expected_records(steps, steps + 1).items()
             if held.get(topic, 0) < count]
    if short:  # the recorder wrote them all: something else changed the bag meanwhile
        topic, found, count = short[0]
        print(f'qref run: error: the bag {bag} ({info.state}) holds {found} of the {count} '
              f'{topic} messages the recorder wrote: it was changed while it was recorded',
              file=sys.stderr)
        return 1
    return 0


def error_line(log: Path) -> str:
    """Return the last error a node logged, as ``node: message``, or ''."""
    try:
        lines = log.read_text(errors='replace').splitlines()
    except OSError:
        return ''
    for line in reversed(lines):
        found = re.match(r'\[ERROR\] \[[\d.]+\] \[(\w+)\]: (.*)', line)
        if found:
            return f'{found.group(1)}: {found.group(2)}'
        if re.match(r'\w+: error: ', line):
            return line
    return ''


def plot_bag(bag: Path) -> Optional[Path]:
    """Plot the recorded drift error next to the bag and print its summary."""
    from qref_ros.bag.series import bag_error_series
    from qref_ros.core.drift import summarize
    from qref_ros.studies.figures import plot_error_series

    series = bag_error_series(bag)
    if series is None:
        return None
    summary = summarize(series.t, series.errors, steps=series.increments or series.t.size,
                        duration=series.end_s)
    print(f'drift rate        {summary.drift_rate_deg_h:.6e} deg/h '
          f'({", ".join(f"{x:.6e}" for x in summary.drift_rate_rad_s)} rad/s)')
    print(f'max error         {summary.max_error_rad:.6e} rad')
    print(f'harmonic amplitude {summary.harmonic_amplitude_rad:.6e} rad')
    path = bag.parent / f'{bag.name}_drift.png'
    plot_error_series(series.t, series.errors, f'drift error, {bag.name}', path)
    return path

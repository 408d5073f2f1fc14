"""
The node processes of ``qref run`` and ``qref hil``: start, watch, stop; where they write.

Both commands start qref_ros nodes as processes, watch them through one probe node on the
same ROS domain (the evaluator's typed drift/status, the graph), check before anything starts
what the nodes would refuse, and stop them in order. The nodes tell the command what they did
through typed status (stream.status) and their report files, never through printed lines.
"""
from __future__ import annotations

from dataclasses import dataclass
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

from qref_ros.checks import directory_problem, output_file, refuse
from qref_ros.core.timegrid import check_end, tact_ns
from qref_ros.ros import topics
from qref_ros.ros.environment import (check_domain_id, duplicates, LEASE_WAIT_S,
                                      shared_domain_line, SharedDomain)
from qref_ros.runs.settings import RunSettings, Spelling
from qref_ros.signals import Interrupted
from qref_ros.stream.status import EmulatorStatus, EvaluatorStatus

NODE_START_TIMEOUT_S = 60.0
"""How long a node may take to start and link up."""
REALTIME_PRIORITY = 20
"""SCHED_FIFO priority asked for the emulator's publishing thread in realtime mode; without
the privilege the emulator warns in its log and runs at normal priority."""
RECORDER_IDLE_HELP = (
    'run the recording nodes at SCHED_IDLE: any other process preempts them at once, so an '
    'outside stack on this machine gets its messages with less delay; they work when a core '
    f'is free and catch up from their queue ({topics.QOS_DEPTH} messages a topic). If the '
    'machine stays busy longer, messages are lost: qref run then exits 1, qref hil counts '
    'them in its report (status missing_truth_tacts, missing_estimate_tacts)')
"""What ``--recorder-idle`` does (qref run, qref hil)."""
COMMAND_OPTIONS = {'rate_factor': '--rate-factor', 'clock': '--clock', 'bag': '--bag',
                   'overwrite': '--overwrite', 'estimate_topic': '--estimate-topic',
                   'estimate_type': '--estimate-type', 'alignment': '--alignment'}
"""The command option behind a node parameter that is not a run setting."""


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
    """In the child: SIGTERM when the command dies (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def start_node(name: str, params: Mapping[str, object], log: Path,
               params_file: Optional[Path] = None, idle: bool = False) -> subprocess.Popen:
    """
    Start one node process (``python -m qref_ros.ros.nodes.<name>``) in a process group of its own.

    ``idle``: at SCHED_IDLE, so any other process that wakes up preempts it at once (see
    ``RECORDER_IDLE_HELP``). Its own process group: a Ctrl-C in the terminal reaches the
    command alone, which then stops the nodes in order (emulator first, the recorder after it
    has drained); the nodes still get SIGTERM if the command itself is killed. Not a session
    of its own: the kernel's scheduler autogroups (one per session) slow the nodes' message
    ping-pong several times.
    """
    args = [sys.executable, '-m', f'qref_ros.ros.nodes.{name}', '--ros-args']
    if params_file is not None:
        args += ['--params-file', str(params_file)]
    for key, value in params.items():
        args += _param(key, value)

    def prepare() -> None:
        _die_with_parent()
        if idle:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))

    return subprocess.Popen(args, stdout=log.open('w'), stderr=subprocess.STDOUT,
                            process_group=0, preexec_fn=prepare)


def stop_nodes(procs: Sequence[subprocess.Popen], timeout_s: float = 20.0
               ) -> List[Optional[int]]:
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


def emulator_report(path: Path) -> Optional[EmulatorStatus]:
    """Return what the emulator wrote in its report file at exit, None if it wrote none."""
    try:
        return EmulatorStatus.from_dict(json.loads(path.read_text(encoding='utf-8')))
    except (OSError, ValueError):
        return None


def default_bag(name: str, folder: Path = Path('out')) -> Path:
    """Return a bag path of its own for this run: ``out/<name>_<UTC date-time>`` (``_2``, …)."""
    stamp = time.strftime('%Y%m%d-%H%M%S', time.gmtime())
    path = folder / f'{name}_{stamp}'
    number = 2
    while os.path.lexists(path) or os.path.lexists(RunPaths.of(path).logs):
        path = folder / f'{name}_{stamp}_{number}'
        number += 1
    return path


@dataclass(frozen=True)
class RunPaths:
    """Where a live command writes: the bag, the node logs and reports, the plot."""

    bag: Path
    logs: Path
    plot: Path

    @classmethod
    def of(cls, bag: Path) -> RunPaths:
        """Return the paths of a run recording ``bag`` ('.' and '..' resolved to a name)."""
        if bag.name in ('', '.', '..'):
            bag = Path(os.path.abspath(bag))
        return cls(bag, bag.parent / f'{bag.name}_logs', bag.parent / f'{bag.name}_drift.png')

    def log(self, node: str) -> Path:
        """Return the log file of ``node``."""
        return self.logs / f'{node}.log'

    def report(self, node: str) -> Path:
        """Return the JSON report ``node`` writes at exit."""
        return self.logs / f'{node}.json'

    def check(self, overwrite: bool) -> None:
        """
        Refuse (``--bag``) what could not be written, before anything is created.

        The bag: creatable and writable, not something that is not a bag (a bag only with
        ``--overwrite``); beside it the node logs folder and the drift plot.
        """
        from qref_ros.bag.writer import refusal

        refused = refusal('--bag', self.bag, overwrite, '--overwrite')
        if refused:
            raise refused
        shown = str(self.bag)
        if os.path.lexists(self.logs) and not self.logs.is_dir():
            raise refuse('--bag', shown, f'the node logs go to {self.logs}, which exists and '
                         'is not a directory')
        if self.plot.is_dir() or (os.path.lexists(self.plot) and not self.plot.is_file()):
            raise refuse('--bag', shown, f'the drift plot goes to {self.plot}, which exists '
                         'and is not a file')
        problem = directory_problem(self.logs)
        if problem:
            raise refuse('--bag', shown, f'the node logs go to {self.logs}: {problem}')

    def create(self, nodes: Sequence[str]) -> None:
        """Create the bag's parent and the logs folder; remove the reports ``nodes`` write."""
        self.bag.parent.mkdir(parents=True, exist_ok=True)
        self.logs.mkdir(exist_ok=True)
        for node in nodes:
            self.report(node).unlink(missing_ok=True)


def emulator_parameters(run: RunSettings, clock: str, rate_factor: float,
                        min_subscribers: Sequence[int], report: Path,
                        extra: Mapping[str, object]) -> Dict[str, object]:
    """Return gyro_emulator's parameters for ``run`` (extra: IMU errors, pacing, …)."""
    return {'model': run.model_name, **run.params, 'dt': run.dt, 'duration': run.duration,
            'clock': clock, 'rate_factor': rate_factor,
            **({} if clock == 'fast' else {'realtime_priority': REALTIME_PRIORITY}),
            'start_on': 'min_subscribers', 'min_subscribers': list(min_subscribers),
            'report_file': str(report), **extra}


def check_nodes(run: RunSettings, node_params: Mapping[str, Mapping[str, object]],
                labels: Mapping[str, str]) -> None:
    """
    Refuse, before anything starts, what a node would refuse at its start.

    First ROS_DOMAIN_ID (ros.environment). Every node parameter is checked by that node's own
    Spec table (generated from the same registries as the options), then the names and files
    the node checks at start (``*_topic``, ``*_file``), then the stamps (now + the duration
    must fit ROS Time). A refusal names the option or --config key as the user gave it
    (``labels``: node parameter → option).
    """
    from qref_ros.ros.nodes import attitude_integrator, bag_player, drift_evaluator, gyro_emulator
    from qref_ros.ros.nodes.parameters import start_checks

    check_domain_id()
    modules = {'drift_evaluator': drift_evaluator, 'gyro_emulator': gyro_emulator,
               'attitude_integrator': attitude_integrator, 'bag_player': bag_player}
    spelling: Spelling = run.spelling
    names = {**labels, **spelling.options}
    for node, values in node_params.items():
        table = {spec.name: spec for spec in modules[node].SPECS}
        for name, value in values.items():
            if name not in table:
                raise ValueError(f'{name} = {value!r} is not a {node} parameter')
            refused = table[name].check(value)
            if refused:
                raise spelling.error(refused.named(names))
        together = getattr(modules[node], 'check_values', None)
        refused = (start_checks({k: v for k, v in values.items()
                                 if k not in ('bag', 'report_file')})
                   or (together(dict(values)) if together else None))
        if refused:
            raise spelling.error(refused.named(names))
    now = time.time_ns()
    check_end(spelling.label('duration'), run.duration, now,
              now + run.steps * tact_ns(run.dt))


def check_report(path: Optional[str]) -> None:
    """Refuse a ``--report`` file that could not be written (checked before the run)."""
    if path is not None:
        output_file('--report', path)


class StatusProbe:
    """
    Reads drift/status in this process: what the evaluator has matched and recorded.

    ``signals`` is the list a ``signals.noted()`` context fills: every spin checks it and raises
    Interrupted once a signal came. Once ``guard`` is set (when tact 0 may go), every spin
    also looks at the graph, and raises SharedDomain when another pipeline's nodes join this
    one's domain.
    """

    def __init__(self, signals: List[int]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy

        self._rclpy = rclpy
        self.signals = signals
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
        """Return the pipeline nodes the graph now holds twice or more (ros.environment)."""
        return duplicates(self.node.get_node_names_and_namespaces())

    def _on_status(self, msg: Any) -> None:
        for status in msg.status:
            if status.name == EvaluatorStatus.NAME:
                self.status = EvaluatorStatus.from_pairs([(kv.key, kv.value)
                                                          for kv in status.values])

    def has_recorded(self, expected: Mapping[str, int]) -> bool:
        """Whether the evaluator reported at least ``expected`` messages per bag topic."""
        recorded = self.status.recorded
        return all(recorded.get(topic, -1) >= n for topic, n in expected.items())

    def subscribers(self, names: Sequence[str]) -> List[int]:
        """Return how many subscriptions the graph has on each of ``names``."""
        return [self.node.count_subscribers(name) for name in names]

    def spin(self, seconds: float) -> None:
        """Process incoming status for about ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))
            if self.signals:
                raise Interrupted(self.signals[0])
            found = self.duplicates() if self.guard else []
            if found:
                raise SharedDomain(shared_domain_line(found))

    def wait_until(self, ready: Callable[[], bool], timeout_s: float,
                   procs: Sequence[subprocess.Popen]) -> bool:
        """Spin until ``ready()``; False at the deadline or when a process died."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if ready():
                return True
            if any(p.poll() is not None for p in procs):
                return False
            self.spin(0.2)
        return ready()

    def guard_domain(self, procs: Sequence[subprocess.Popen], command: str) -> None:
        """
        Before tact 0: wait until no other node has this pipeline's names, then guard.

        Raise SharedDomain if another stays longer than a DDS lease. A duplicate may be a
        process that was killed and has not left the graph yet, so it gets LEASE_WAIT_S to
        leave; the wait is said on stderr, not kept silent.
        """
        found = self.duplicates()
        if found:
            print(f'{command}: waiting up to {LEASE_WAIT_S:g} s: {shared_domain_line(found)} '
                  '(a process that died leaves when its DDS lease ends)', file=sys.stderr)
            if not self.wait_until(lambda: not self.duplicates(), LEASE_WAIT_S, procs) \
                    and self.duplicates():
                raise SharedDomain(shared_domain_line(self.duplicates()))
        self.guard = True

    def close(self) -> None:
        """Shut the probe's node and context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def plot_bag(bag: Path) -> Optional[Path]:
    """
    Print the exact drift summary of the bag's /drift/error and plot it beside the bag.

    Streamed (bag.series): the memory it takes does not grow with the bag.
    """
    from qref_ros.bag.series import bag_drift
    from qref_ros.studies.figures import plot_error_series

    drift = bag_drift(bag)
    if drift is None:
        return None
    summary = drift.summary
    print(f'drift rate        {summary.drift_rate_deg_h:.6e} deg/h '
          f'({", ".join(f"{x:.6e}" for x in summary.drift_rate_rad_s)} rad/s)')
    print(f'max error         {summary.max_error_rad:.6e} rad')
    print(f'harmonic amplitude {summary.harmonic_amplitude_rad:.6e} rad')
    path = bag.parent / f'{bag.name}_drift.png'
    plot_error_series(drift.t, drift.errors, f'drift error, {bag.name}', path)
    return path

"""
Helpers of the fault, real-time and bad-input tests (no tests here).

Nodes run as real processes (``python -m qref_ros.ros.nodes.<name> --ros-args ...``), each test
on a ROS domain of its own; an in-process probe node on the same domain watches the status
topics and the truth stream, so tests wait for conditions instead of sleeping.
"""
from __future__ import annotations

import itertools
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions

ROOT = Path(__file__).resolve().parents[2]
PYTHON = sys.executable
FIG3 = {'model': 'precession', 'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
_DOMAINS = itertools.count()


def new_domain() -> int:
    """Return a ROS domain for one test: distinct within this run, spread across runs."""
    return 1 + (os.getpid() * 7 + next(_DOMAINS) * 37) % 99


def node_env(domain: int, **extra: str) -> Dict[str, str]:
    """Return the environment of a node process on ``domain``, isolated to this host."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    env.update(extra)
    return env


def ros_value(value: Any) -> str:
    """Return ``value`` as a ``-p name:=value`` text."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(ros_value(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


class NodeProcess:
    """One node process; its stdout and stderr go to one log file."""

    def __init__(self, name: str, params: Dict[str, Any], domain: int, log_dir: Path,
                 extra_args: Optional[List[str]] = None, **popen: Any) -> None:
        self.name = name
        self.log = log_dir / f'{name}-{next(_DOMAINS)}.log'
        args = [PYTHON, '-m', f'qref_ros.ros.nodes.{name}', '--ros-args']
        for key, value in params.items():
            args += ['-p', f'{key}:={ros_value(value)}']
        args += extra_args or []
        self.proc = subprocess.Popen(args, stdout=self.log.open('w'), stderr=subprocess.STDOUT,
                                     env=node_env(domain), cwd=str(log_dir), **popen)

    def signal(self, signum: int) -> None:
        """Send ``signum`` to the node."""
        self.proc.send_signal(signum)

    def wait(self, timeout: float = 20.0) -> int:
        """Wait for the exit code (kill at the timeout and fail)."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f'{self.name} did not exit within {timeout} s:\n'
                                 + self.output())

    def output(self) -> str:
        """Return what the node printed so far."""
        return self.log.read_text()

    def alive(self) -> bool:
        """Tell whether the process still runs."""
        return self.proc.poll() is None

    def stop(self) -> None:
        """Kill the node if it still runs (test clean-up)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait()


class Probe:
    """An rclpy node on the test's domain: last status values per node, truth stamps seen."""

    def __init__(self, domain: int) -> None:
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('fault_probe', context=self.context)
        self.status: Dict[str, Dict[str, str]] = {}
        self.truth_stamps: List[int] = []
        for topic in ('drift/status', 'attitude/status', 'emulator/status'):
            self.node.create_subscription(DiagnosticArray, topic, self._on_status, 50)
        self.node.create_subscription(QuaternionStamped, 'truth/orientation', self._on_truth,
                                      QoSProfile(depth=10000))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.status[status.name] = {kv.key: kv.value for kv in status.values}

    def _on_truth(self, msg: QuaternionStamped) -> None:
        self.truth_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def number(self, node: str, key: str) -> float:
        """Return a numeric status value of ``node`` (-1 when not reported yet)."""
        try:
            return float(self.status[node][key])
        except (KeyError, ValueError):
            return -1.0

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_for(self, condition: Callable[[], bool], timeout: float = 30.0,
                 what: str = 'condition', nodes: List[NodeProcess] = ()) -> None:
        """Spin until ``condition()``; fail at the deadline or when a node died."""
        deadline = time.monotonic() + timeout
        while not condition():
            dead = [n for n in nodes if not n.alive()]
            assert not dead, f'{dead[0].name} exited while waiting for {what}:\n' \
                + dead[0].output()
            assert time.monotonic() < deadline, f'timed out waiting for {what}: {self.status}'
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Destroy the probe node and its context."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def recorded(probe: Probe, topic: str) -> float:
    """Messages the evaluator says it recorded on ``topic`` (absolute name)."""
    return probe.number('drift_evaluator', f'recorded {topic}')


def bag_counts(bag: Path) -> Dict[str, int]:
    """Messages per topic actually in the bag's MCAP (read back, not from metadata)."""
    from qref_ros.bag import iter_messages

    counts: Dict[str, int] = {}
    for topic, _, _, _ in iter_messages(bag):
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def bag_stamps(bag: Path, topic: str) -> List[int]:
    """Log times (header stamps) of ``topic`` in the bag, in file order."""
    from qref_ros.bag import iter_messages

    return [t for _, _, t, _ in iter_messages(bag, [topic])]


def published(output: str) -> Optional[Tuple[int, int]]:
    """(increments, truths) from the emulator's exit line, None when it has not printed it."""
    found = re.findall(r'gyro_emulator: published (\d+) tacts \((\d+) truths\)', output)
    return (int(found[-1][0]), int(found[-1][1])) if found else None


def run_qref(args: List[str], domain: int, timeout: float = 120.0,
             **popen: Any) -> subprocess.CompletedProcess:
    """Run ``python -m qref_ros ARGS`` on ``domain``; capture its output."""
    return subprocess.run([PYTHON, '-m', 'qref_ros', *args], env=node_env(domain),
                          capture_output=True, text=True, timeout=timeout, **popen)

"""
The tests' own rclpy node: in a context of its own, on the test's ROS domain.

It spins its executor until a condition holds (never for a guessed time), failing at a
deadline or as soon as a node process it watches has exited. With ``watch`` it keeps the
last status values of every node (drift/status, attitude/status, emulator/status) and the
stamps of the truth stream. Nodes created in its context (``probe.context``) are handed
to it with ``add`` (they spin with it, or only once started) and destroyed with it.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Dict, List, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions

STATUS_TOPICS = ('drift/status', 'attitude/status', 'emulator/status')
TIMEOUT_S = 30.0


class Probe:
    """An rclpy node of the test's: status values per node, truth stamps seen, waits."""

    def __init__(self, domain: Optional[int] = None, name: str = 'probe', watch: bool = True,
                 args: Optional[List[str]] = None) -> None:
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain, args=args,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.nodes: List[Any] = []
        self.status: Dict[str, Dict[str, str]] = {}
        self.truth_stamps: List[int] = []
        if watch:
            for topic in STATUS_TOPICS:
                self.node.create_subscription(DiagnosticArray, topic, self._on_status, 50)
            self.node.create_subscription(QuaternionStamped, 'truth/orientation',
                                          self._on_truth, QoSProfile(depth=10000))

    def __enter__(self) -> Probe:
        """Return the probe; it is closed at the end of the block."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close the probe."""
        self.close()

    def _on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.status[status.name] = {kv.key: kv.value for kv in status.values}

    def _on_truth(self, msg: QuaternionStamped) -> None:
        self.truth_stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def add(self, node: Any, spin: bool = True) -> Any:
        """
        Take ``node`` (created in ``self.context``) and return it; it is destroyed with the probe.

        It spins with the probe at once, or (``spin=False``) once ``start`` is called.
        """
        self.nodes.append(node)
        if spin:
            self.start(node)
        return node

    def start(self, node: Any) -> None:
        """Let ``node``'s timers and callbacks run in the probe's executor."""
        self.executor.add_node(node)

    def number(self, node: str, key: str) -> float:
        """Return a numeric status value of ``node`` (-1 when not reported yet)."""
        try:
            return float(self.status[node][key])
        except (KeyError, ValueError):
            return -1.0

    def recorded(self, topic: str) -> float:
        """Messages the evaluator says it recorded on ``topic`` (absolute name)."""
        return self.number('drift_evaluator', f'recorded {topic}')

    def spin_for(self, seconds: float, period: float = 0.02) -> None:
        """Process callbacks for ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=period)

    def wait_for(self, condition: Callable[[], bool], timeout: float = TIMEOUT_S,
                 what: str = 'condition', nodes: Sequence[Any] = (),
                 period: float = 0.05) -> None:
        """
        Spin until ``condition()``; fail at the deadline or when one of ``nodes`` exited.

        ``nodes``: NodeProcess objects, or anything with ``poll()`` (a subprocess.Popen).
        """
        deadline = time.monotonic() + timeout
        while not condition():
            dead = [n for n in nodes if n.poll() is not None]
            assert not dead, f'{_name(dead[0])} exited while waiting for {what}:\n' \
                + _output(dead[0])
            assert time.monotonic() < deadline, f'timed out waiting for {what}: {self.status}'
            self.executor.spin_once(timeout_sec=period)

    def close(self) -> None:
        """Destroy the nodes taken, the probe node and its context."""
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _name(node: Any) -> str:
    return getattr(node, 'name', None) or ' '.join(map(str, getattr(node, 'args', ['a node'])))


def _output(node: Any) -> str:
    return node.output() if hasattr(node, 'output') else ''

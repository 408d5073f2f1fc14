"""What the three nodes share: QoS from parameters, batched raw takes, decoding, main()."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import re
import signal
import sys
import tempfile
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from qref_ros.conversions import ns_from_time, payload
from qref_ros.core import cdr
import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""emulator/description: a late subscriber (the evaluator, a recorder) still gets it."""
FLOW_CONTROL_TYPES = ('geometry_msgs/msg/Vector3Stamped', 'geometry_msgs/msg/QuaternionStamped',
                      'sensor_msgs/msg/Imu')
"""Stamped types a node may take its pace from."""


def qos_profile(values: Dict[str, Any], depth: Optional[int] = None) -> QoSProfile:
    """Return the QoS of a pipeline topic from the node's ``qos_reliability`` and ``qos_depth``."""
    reliability = (ReliabilityPolicy.RELIABLE if values['qos_reliability'] == 'reliable'
                   else ReliabilityPolicy.BEST_EFFORT)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, reliability=reliability,
                      depth=int(depth if depth is not None else values['qos_depth']))


def publisher(node: Node, topic: str, qos: Any) -> Any:
    """Create ``node``'s publisher of a pipeline topic (type from topics.PIPELINE_TOPICS)."""
    from qref_ros import topics

    return node.create_publisher(message_class(topics.PIPELINE_TOPICS[topic]), topic, qos)


def message_class(type_name: str) -> type:
    """Return the Python class of ``pkg/msg/Type``."""
    package, _, name = type_name.split('/')
    module = __import__(f'{package}.msg', fromlist=[name])
    return getattr(module, name)


def subscribe_batches(node: Node, msg_type: type, topic: str, handle: Callable[..., None],
                      qos: QoSProfile, with_arrival: bool = False) -> Subscription:
    """
    Subscribe with raw CDR; each executor wake-up hands over every message waiting, in order.

    The rclpy executor costs about 300 µs per wake-up on this machine while a take costs 3 µs,
    so draining the reader queue per wake-up (and decoding the batch with numpy) is what lets a
    node keep up with kHz streams. ``with_arrival``: ``handle(batch, arrivals)`` also gets each
    message's reception time (rmw ``received_timestamp``, wall-clock ns).
    """
    subscription: Optional[Subscription] = None

    def callback(cdr: bytes, info: Dict[str, int]) -> None:
        batch, arrivals = [cdr], [info['received_timestamp']]
        with subscription.handle:
            while True:
                taken = subscription.handle.take_message(msg_type, True)
                if taken is None:
                    break
                batch.append(taken[0])
                arrivals.append(taken[1]['received_timestamp'])
        if with_arrival:
            handle(batch, arrivals)
        else:
            handle(batch)

    subscription = node.create_subscription(msg_type, topic, callback, qos, raw=True)
    return subscription


def decode(messages: List[bytes], type_name: str
           ) -> Tuple[NDArray[np.int64], NDArray[np.float64], List[str]]:
    """
    Decode stamped CDR: stamps (n,) ns, rows of doubles and frame ids.

    Rows follow the cdr.MESSAGES layout, quaternions scalar first. Little-endian CDR is
    decoded with numpy, anything else through rclpy.
    """
    try:
        stamps, rows = cdr.decode(messages, type_name)
        return stamps, rows, [cdr.frame_id(m) for m in messages]
    except ValueError:
        typed = [deserialize_message(m, message_class(type_name)) for m in messages]
        stamps = np.array([ns_from_time(m.header.stamp) for m in typed], dtype=np.int64)
        rows = np.array([payload(m, type_name) for m in typed])
        return stamps, rows.reshape(len(typed), -1), [m.header.frame_id for m in typed]


OUR_NODES = ('gyro_emulator', 'attitude_integrator', 'drift_evaluator')
"""Section names a qref_ros parameter file may hold besides wildcards."""


def foreign_sections(args: List[str]) -> List[str]:
    """
    Return one warning per section of a ``--params-file`` that names no node of ours.

    rcl silently ignores such a section (e.g. ``gyro_emulatr:``), so its parameters would
    quietly not apply. Wildcards (``/**``, ``/*/…``) and any namespace are accepted.
    """
    from qref_ros.params import load_yaml

    lines = []
    files = [args[i + 1] for i, a in enumerate(args[:-1]) if a == '--params-file']
    for path in files:
        try:
            document = load_yaml(path, '--params-file')
        except ValueError:
            continue  # rcl reports an unreadable file itself
        for section in document if isinstance(document, dict) else ():
            name = str(section).rstrip('/').split('/')[-1]
            if '*' not in str(section) and name not in OUR_NODES:
                lines.append(f'--params-file {path}: section {section!r} names no node of '
                             f'qref_ros ({", ".join(OUR_NODES)}); its parameters are ignored')
    return lines


class Throttled:
    """Log a recurring warning at most once per ``period_s`` per key."""

    def __init__(self, logger: Any, period_s: float = 5.0) -> None:
        self.logger, self.period_s = logger, period_s
        self._last: Dict[str, float] = {}

    def warn(self, key: str, line: str) -> None:
        """Warn with ``line`` unless ``key`` was warned about within the period."""
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) >= self.period_s:
            self._last[key] = now
            self.logger.warn(line)


def write_report(path: str, report: Dict[str, Any]) -> None:
    """Write a node's closing report as JSON, atomically (temporary file, then rename)."""
    if not path:
        return
    target = Path(path)
    tmp = target.with_name(f'.{target.name}.tmp')
    tmp.write_text(json.dumps(report, indent=1) + '\n', encoding='utf-8')
    os.replace(tmp, target)


def _init(args: List[str]) -> Optional[str]:
    """
    rclpy.init with ``args``; return why rcl refused them, or None.

    rcl also logs its own "[ERROR] … Failed to parse global arguments" line on stderr: that is
    kept back when the arguments are refused (the caller says it in one line), and passed on
    otherwise.
    """
    sys.stderr.flush()
    with tempfile.TemporaryFile() as held:
        saved = os.dup(2)
        os.dup2(held.fileno(), 2)
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
            refused = None
        except RCLError as error:
            refused = str(error)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        if refused is None:
            held.seek(0)
            logged = held.read()
            if logged:
                sys.stderr.buffer.write(logged)
                sys.stderr.flush()
    return refused


def run_node(name: str, factory: Callable[..., Node], args: Optional[List[str]] = None,
             finished: Callable[[Node], bool] = lambda node: False) -> int:
    """
    Run one node to completion: the Jazzy shutdown idiom, with one-line start errors.

    Exit codes: the node's ``exit_code`` (default 0) after SIGINT/SIGTERM or when
    ``finished(node)`` becomes true; 2 when the node refuses its parameters (one line on
    stderr, no traceback).

    SIGINT and SIGTERM are handled here, not by rclpy: they end the spin loop (within 0.1 s)
    while the context is still valid, so ``close`` can still wait for reliable subscribers to
    acknowledge the last messages and finalise a bag; the context is shut down after it.
    """
    stop: List[int] = []
    refused = _init(args if args is not None else sys.argv)
    if refused is not None:  # e.g. a malformed --params-file or -p rule
        reason = re.sub(r', at /\S+:\d+', '', refused)
        reason = reason.replace('failed to initialize rcl: ', '')
        print(f'{name}: error: the ROS arguments are not allowed: {reason} (--params-file '
              'must be a ROS 2 parameter YAML file, -p must be name:=value)', file=sys.stderr)
        return 2
    previous = {s: signal.signal(s, lambda signum, frame: stop.append(signum))
                for s in (signal.SIGINT, signal.SIGTERM)}
    node: Optional[Node] = None
    try:
        node = factory()
        for line in foreign_sections(list(args if args is not None else sys.argv)):
            node.get_logger().warn(line)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok() and not finished(node):
            executor.spin_once(timeout_sec=0.1)
        return getattr(node, 'exit_code', 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        return getattr(node, 'exit_code', 0)
    except (ValueError, ParameterException, NameValidationException) as error:
        print(f'{name}: error: {str(error).splitlines()[0].rstrip(":")}', file=sys.stderr)
        if node is None:
            # Refused at start: nothing was written, so leave at once. Tearing down a node
            # whose constructor failed hung in DDS shutdown in about 1 of 20 loaded starts.
            sys.stderr.flush()
            sys.stdout.flush()
            os._exit(2)
        return 2
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)

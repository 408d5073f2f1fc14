"""What the three nodes share: QoS from parameters, batched raw takes, decoding, main()."""
from __future__ import annotations

from contextlib import ExitStack
import json
import math
import os
from pathlib import Path
import re
import sys
import tempfile
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray
from qref_ros.config import find_config
from qref_ros.ros.conversions import ns_from_time, payload
from qref_ros.ros.environment import domain_id_problem
from qref_ros.ros.nodes.periodic import forget, periodic, process_work, spin
from qref_ros.signals import noted
from qref_ros.stream import cdr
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
    """Create ``node``'s publisher of a pipeline topic (type from ros.topics.PIPELINE_TOPICS)."""
    from qref_ros.ros import topics

    return node.create_publisher(message_class(topics.PIPELINE_TOPICS[topic]), topic, qos)


def message_class(type_name: str) -> type:
    """Return the Python class of ``pkg/msg/Type``."""
    package, _, name = type_name.split('/')
    module = __import__(f'{package}.msg', fromlist=[name])
    return getattr(module, name)


def subscribe_batches(node: Node, msg_type: type, topic: str, handle: Callable[..., None],
                      qos: QoSProfile, with_arrival: bool = False,
                      poll_period_s: float = 0.0) -> Subscription:
    """
    Subscribe with raw CDR; each executor wake-up hands over every message waiting, in order.

    An rclpy executor wake-up costs far more than a take (it rebuilds its wait set), so
    draining the reader queue per wake-up (and decoding the batch with numpy) is what lets a
    node keep up with kHz streams. ``with_arrival``: ``handle(batch, arrivals)`` also gets each
    message's reception time (rmw ``received_timestamp``, wall-clock ns). ``poll_period_s`` > 0:
    no wake-up per message at all; a periodic job drains the queue that often (the
    subscription belongs to a node the executor does not wait on), which at 1 kHz turns
    thousands of wake-ups a second into tens. Polled readers of one process share one DDS
    reader per topic, type and QoS (composed nodes taking truth/orientation get each message
    once), handing each batch to their handlers in the order they subscribed.
    """
    if poll_period_s > 0.0:
        owner = _polled_readers(node, poll_period_s)
        return owner.reader(msg_type, topic, qos).add(node, handle, with_arrival)
    process_work(node).unpolled = True
    reader = _Reader(node, msg_type, topic, qos)
    reader.add(node, handle, with_arrival)
    return reader.subscription


class _Reader:
    """One raw DDS reader and the handlers its batches go to, in order."""

    def __init__(self, owner: Node, msg_type: type, topic: str, qos: QoSProfile) -> None:
        self.msg_type, self.qos = msg_type, qos
        self.handlers: List[Tuple[Node, Callable[..., None], bool]] = []
        self.subscription = owner.create_subscription(msg_type, topic, self._callback, qos,
                                                      raw=True)

    def add(self, node: Node, handle: Callable[..., None], with_arrival: bool) -> Subscription:
        """Hand this reader's batches to ``handle`` of ``node`` too; return the subscription."""
        self.handlers.append((node, handle, with_arrival))
        return self.subscription

    def serves(self, node: Node) -> bool:
        """Whether one of the handlers is ``node``'s."""
        return any(owner is node for owner, _, _ in self.handlers)

    def drain(self, batch: Optional[List[bytes]] = None,
              arrivals: Optional[List[int]] = None) -> None:
        """Take everything waiting (after ``batch``) and hand it to every handler."""
        batch, arrivals = batch or [], arrivals or []
        subscription = self.subscription
        with subscription.handle:
            while True:
                taken = subscription.handle.take_message(self.msg_type, True)
                if taken is None:
                    break
                batch.append(taken[0])
                arrivals.append(taken[1]['received_timestamp'])
        if not batch:
            return
        for _, handle, with_arrival in self.handlers:
            if with_arrival:
                handle(batch, arrivals)
            else:
                handle(batch)

    def _callback(self, cdr: bytes, info: Dict[str, int]) -> None:
        self.drain([cdr], [info['received_timestamp']])


class _PolledReaders(Node):
    """
    The home of a process's polled readers: a node no executor waits on.

    One periodic job (of the first node that polls) drains every reader of the process in the
    order they were created (truth before the estimate in the evaluator; the integrator before
    the evaluator when composed), so the process wakes once per period, not once per reader or
    message.
    """

    def __init__(self, node: Node, period_s: float) -> None:
        super().__init__(f'_{node.get_name()}_polled', context=node.context,
                         enable_rosout=False, start_parameter_services=False)
        self.readers: List[_Reader] = []
        periodic(node, period_s, self.drain)

    def reader(self, msg_type: type, topic: str, qos: QoSProfile) -> _Reader:
        """Return the process's reader of ``topic`` with this type and QoS, created once."""
        name = self.resolve_topic_name(topic)
        for reader in self.readers:
            if (reader.subscription.topic_name, reader.msg_type, reader.qos) == (name, msg_type,
                                                                                 qos):
                return reader
        self.readers.append(_Reader(self, msg_type, topic, qos))
        return self.readers[-1]

    def drain(self, only: Optional[Node] = None) -> None:
        """Hand over everything waiting, reader by reader (only readers serving ``only``)."""
        for reader in list(self.readers):
            if only is None or reader.serves(only):
                reader.drain()


_POLLED: Dict[int, _PolledReaders] = {}
"""The polled readers of each context (by id): one drain job per process."""


def _polled_readers(node: Node, period_s: float) -> _PolledReaders:
    owner = _POLLED.get(id(node.context))
    if owner is None:
        owner = _POLLED[id(node.context)] = _PolledReaders(node, period_s)
    return owner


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
    from qref_ros.config import load_yaml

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


DDS_PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
"""Where Fast DDS (2.x, 3.x) looks for its XML profiles."""
BUILTIN_TRANSPORTS = 'FASTDDS_BUILTIN_TRANSPORTS'
"""Fast DDS's choice of builtin transports (DEFAULT, UDPv4, SHM, LARGE_DATA, ...)."""


def use_dds_profile() -> None:
    """
    Give Fast DDS the package's profile (config/fastdds.xml: a 10 ms writer heartbeat).

    Unless the user named a profiles file: then theirs is used as it is. Without it, one sample
    dropped by a full transport queue stopped a reliable topic until the next heartbeat, 3 s
    by default (docs/architecture.md, "DDS").
    """
    if any(os.environ.get(name) for name in DDS_PROFILE_VARIABLES):
        return
    profile = find_config('fastdds.xml')
    if profile.is_file():
        for name in DDS_PROFILE_VARIABLES:
            os.environ[name] = str(profile.resolve())


DISCOVERY_RANGE = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
LOCALHOST_PROFILE = 'fastdds_localhost.xml'
"""The loopback-UDP profile of a process that must not use shared memory at LOCALHOST."""


def discovers_at_localhost(environ: Optional[Dict[str, str]] = None) -> bool:
    """Tell whether rcl will discover at LOCALHOST (the range, or the older LOCALHOST_ONLY)."""
    env = os.environ if environ is None else environ
    scope = env.get(DISCOVERY_RANGE, '')
    return scope == 'LOCALHOST' or (not scope and env.get('ROS_LOCALHOST_ONLY') == '1')


def use_udp_only() -> None:
    """
    Give this process UDP only, no shared-memory transport (before rclpy.init).

    Fast DDS 2.14's shared memory can block the first send to a reader's port for
    healthy_check_timeout_ms / 3 (333 ms by default) in the sending thread; how long is set
    by the reader's process, when it opens its port. A node of ours without shared memory
    neither sends through it (the emulator's publishing thread never blocks so) nor offers
    a port of it (an outside stack's sends to the evaluator never block so).

    Unless the user set FASTDDS_BUILTIN_TRANSPORTS or named a profiles file: then theirs is
    used as it is. Otherwise FASTDDS_BUILTIN_TRANSPORTS=UDPv4; and at LOCALHOST, where
    rmw_fastrtps adds shared memory whatever that variable says, the process takes the
    loopback-UDP profile (config/fastdds_localhost.xml: UDP on 127.0.0.1, unicast discovery)
    and SYSTEM_DEFAULT discovery, which keeps LOCALHOST's isolation. With ROS_STATIC_PEERS,
    rmw's LOCALHOST discovery is kept: the peers are its to add.
    """
    if any(os.environ.get(name) for name in (*DDS_PROFILE_VARIABLES, BUILTIN_TRANSPORTS)):
        return
    os.environ[BUILTIN_TRANSPORTS] = 'UDPv4'
    if not discovers_at_localhost() or os.environ.get('ROS_STATIC_PEERS'):
        return
    profile = find_config(LOCALHOST_PROFILE)
    if profile.is_file():
        for name in DDS_PROFILE_VARIABLES:
            os.environ[name] = str(profile.resolve())
        os.environ[DISCOVERY_RANGE] = 'SYSTEM_DEFAULT'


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
             finished: Callable[[Node], bool] = lambda node: False,
             signals: Optional[List[int]] = None) -> int:
    """Run one node to completion (``run_nodes`` with one factory)."""
    return run_nodes(name, [factory], args, lambda nodes: finished(nodes[0]), signals)


def run_nodes(name: str, factories: Sequence[Callable[..., Node]],
              args: Optional[List[str]] = None,
              finished: Callable[[List[Node]], bool] = lambda nodes: False,
              signals: Optional[List[int]] = None) -> int:
    """
    Run nodes in one executor to completion: the Jazzy shutdown idiom, one-line start errors.

    Several factories compose nodes in one process (as ROS composition does; each reads its
    parameters, e.g. its own --params-file section, by its name). Exit codes: the largest
    ``exit_code`` of the nodes (default 0) after SIGINT/SIGTERM or when ``finished(nodes)``
    becomes true; 2 when a node refuses its parameters or ROS_DOMAIN_ID (one line on stderr,
    no traceback).

    SIGINT and SIGTERM are handled here (or noted in the caller's ``signals``, a list its
    ``signals.noted()`` fills), not by rclpy: they end the spin loop (within 0.1 s)
    while the context is still valid, so ``close`` can still wait for reliable subscribers to
    acknowledge the last messages and finalise a bag. The nodes close in the order they were
    created (upstream first: the integrator's last estimates reach a composed evaluator), each
    after its polled readers were drained; the context is shut down after them.
    """
    problem = domain_id_problem()
    if problem is not None:  # Fast DDS would end the process itself, with exit code 1
        print(f'{name}: error: {problem}', file=sys.stderr)
        return 2
    use_udp_only()
    use_dds_profile()
    refused = _init(args if args is not None else sys.argv)
    if refused is not None:  # e.g. a malformed --params-file or -p rule
        reason = re.sub(r', at /\S+:\d+', '', refused)
        reason = reason.replace('failed to initialize rcl: ', '')
        print(f'{name}: error: the ROS arguments are not allowed: {reason} (--params-file '
              'must be a ROS 2 parameter YAML file, -p must be name:=value)', file=sys.stderr)
        return 2
    handlers = ExitStack()
    stop = handlers.enter_context(noted()) if signals is None else signals
    nodes: List[Node] = []

    def code() -> int:
        return max([getattr(n, 'exit_code', 0) for n in nodes] or [0])

    try:
        for factory in factories:
            nodes.append(factory())
        for line in foreign_sections(list(args if args is not None else sys.argv)):
            nodes[0].get_logger().warn(line)
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        spin(executor, nodes[0], lambda: bool(stop) or not rclpy.ok() or finished(nodes))
        return code()
    except (KeyboardInterrupt, ExternalShutdownException):
        return code()
    except (ValueError, ParameterException, NameValidationException) as error:
        print(f'{name}: error: {str(error).splitlines()[0].rstrip(":")}', file=sys.stderr)
        if len(nodes) < len(factories):
            # Refused at start: leave at once (what was built wrote nothing yet that a close
            # must finish). Tearing down a node whose constructor failed can hang in DDS
            # shutdown on a loaded machine.
            for node in reversed(nodes):
                close = getattr(node, 'close', None)
                if close is not None:
                    close()
            sys.stderr.flush()
            sys.stdout.flush()
            os._exit(2)
        return 2
    finally:
        polled = _POLLED.pop(id(nodes[0].context), None) if nodes else None
        for node in nodes:  # upstream first: what a node still holds reaches the next one
            if polled is not None and polled.context.ok():
                polled.drain(only=node)
            close = getattr(node, 'close', None)
            if close is not None:
                close()
        for node in reversed(nodes):
            node.destroy_node()
        if polled is not None:
            polled.destroy_node()
        if nodes:
            forget(nodes[0])
        rclpy.try_shutdown()
        handlers.close()

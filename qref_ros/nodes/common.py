"""What the three nodes share: QoS from parameters, stamps from raw CDR, the main() idiom."""
from __future__ import annotations

import struct
import sys
from typing import Any, Callable, Dict, List, Optional

from qref_ros.conversions import NS_PER_S
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

FLOW_CONTROL_TYPES = ('geometry_msgs/msg/Vector3Stamped', 'geometry_msgs/msg/QuaternionStamped',
                      'sensor_msgs/msg/Imu')
"""Stamped types a node may take its pace from."""


def qos_profile(values: Dict[str, Any], depth: Optional[int] = None) -> QoSProfile:
    """Return the QoS of a pipeline topic from the node's ``qos_reliability`` and ``qos_depth``."""
    reliability = (ReliabilityPolicy.RELIABLE if values['qos_reliability'] == 'reliable'
                   else ReliabilityPolicy.BEST_EFFORT)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, reliability=reliability,
                      depth=int(depth if depth is not None else values['qos_depth']))


_HEADER_STAMP = struct.Struct('<iI')


def stamp_ns_of_cdr(cdr: bytes) -> int:
    """
    Return the stamp (ns) of a serialized message whose first field is a std_msgs/Header.

    CDR starts with a 4-byte encapsulation header; the stamp follows as int32 sec, uint32
    nanosec (little endian, as rmw_fastrtps writes it).
    """
    if cdr[1] != 1:  # CDR_LE
        sec, nanosec = struct.unpack_from('>iI', cdr, 4)
    else:
        sec, nanosec = _HEADER_STAMP.unpack_from(cdr, 4)
    return sec * NS_PER_S + nanosec


def message_class(type_name: str) -> type:
    """Return the Python class of ``pkg/msg/Type``."""
    package, _, name = type_name.split('/')
    module = __import__(f'{package}.msg', fromlist=[name])
    return getattr(module, name)


def subscribe_draining(node: Node, msg_type: type, topic: str, handle: Callable[[bytes], None],
                       qos: QoSProfile,
                       drained: Optional[Callable[[], None]] = None) -> Subscription:
    """
    Subscribe with raw CDR; each executor wake-up hands over every message waiting.

    The rclpy executor costs about 300 µs per wake-up on this machine while a take costs 3 µs,
    so draining the reader queue per wake-up is what lets a node keep up with kHz streams.
    Messages of one topic stay in order. ``drained`` runs after each drain, e.g. to publish
    the outputs of the whole batch at once.
    """
    subscription: Optional[Subscription] = None

    def callback(cdr: bytes) -> None:
        handle(cdr)
        with subscription.handle:
            while True:
                taken = subscription.handle.take_message(msg_type, True)
                if taken is None:
                    break
                handle(taken[0])
        if drained is not None:
            drained()

    subscription = node.create_subscription(msg_type, topic, callback, qos, raw=True)
    return subscription


def make_executor():
    """Return the executor the nodes spin in (QREF_EXECUTOR=events|single, default single)."""
    import os
    if os.environ.get('QREF_EXECUTOR', 'single') == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def run_node(name: str, factory: Callable[..., Node], args: Optional[List[str]] = None,
             finished: Callable[[Node], bool] = lambda node: False) -> int:
    """
    Run one node to completion: the Jazzy shutdown idiom, with one-line start errors.

    Exit codes: the node's ``exit_code`` (default 0) after SIGINT/SIGTERM or when
    ``finished(node)`` becomes true; 2 when the node refuses its parameters (one line on
    stderr, no traceback).
    """
    rclpy.init(args=args if args is not None else sys.argv)
    node: Optional[Node] = None
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok() and not finished(node):
            executor.spin_once(timeout_sec=0.1)
        return getattr(node, 'exit_code', 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        return getattr(node, 'exit_code', 0)
    except (ValueError, ParameterException) as error:
        print(f'{name}: error: {error}', file=sys.stderr)
        return 2
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()

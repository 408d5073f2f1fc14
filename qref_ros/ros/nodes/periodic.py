"""
A process's periodic hot work (polled drains, the fast emulator's tick), off the executor.

The rclpy executor rebuilds its wait set from every entity of its nodes on each wake-up,
whatever the callback then does, so a millisecond drain timer costs a good part of a core
before a message is taken (docs/architecture.md, "DDS"). ``periodic`` registers such work
as an ordinary executor timer, so a node stays usable in any executor (a user's
composition, a test's spin loop); ``spin`` (the loop of our own entry points) runs the
registered work itself, on plain sleeps, and gives the executor a turn every
EXECUTOR_TURN_S for services, status timers and latched topics. It does so only when no
batch subscription of the process waits for the executor (``unpolled``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Callable, Dict, List, Optional

from rclpy.clock import Clock
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.timer import Timer

EXECUTOR_TURN_S = 0.05
"""How often ``spin`` lets the executor run one ready callback while it runs the hot work."""
EXECUTOR_TIMEOUT_S = 0.1
"""The executor's wait when it runs everything itself (a stop is seen within it)."""


@dataclass
class Work:
    """One periodic job: ``work()`` every ``period_s``, as ``timer`` of ``node`` by default."""

    node: Node
    timer: Timer
    period_s: float
    work: Callable[[], None]


@dataclass
class ProcessWork:
    """The periodic jobs of one context, and whether an executor-driven reader needs spins."""

    jobs: List[Work] = field(default_factory=list)
    unpolled: bool = False


_WORK: Dict[int, ProcessWork] = {}
"""By id of the rclpy context."""


def process_work(node: Node) -> ProcessWork:
    """Return the periodic work registry of ``node``'s context."""
    return _WORK.setdefault(id(node.context), ProcessWork())


def periodic(node: Node, period_s: float, work: Callable[[], None],
             clock: Optional[Clock] = None) -> None:
    """
    Run ``work`` every ``period_s``: an executor timer of ``node`` unless ``spin`` takes it.

    ``clock``: the timer's clock (default the node's, which follows use_sim_time).
    """
    process_work(node).jobs.append(Work(node, node.create_timer(period_s, work, clock=clock),
                                        period_s, work))


def forget(node: Node) -> None:
    """Drop the registry of ``node``'s context (when its process loop ends)."""
    _WORK.pop(id(node.context), None)


def spin(executor: Executor, node: Node, stopped: Callable[[], bool]) -> None:
    """
    Spin until ``stopped()``: the hot work on this loop's sleeps when it may, else all in rclpy.

    A job that fell behind runs again as soon as the loop comes round, once, not in a burst
    of the runs it missed.
    """
    registry = _WORK.get(id(node.context))
    if registry is None or not registry.jobs or registry.unpolled:
        while not stopped():
            executor.spin_once(timeout_sec=EXECUTOR_TIMEOUT_S)
        return
    for job in registry.jobs:
        job.node.destroy_timer(job.timer)
    clock = time.monotonic
    due = [clock() + job.period_s for job in registry.jobs]
    turn = clock()
    while not stopped():
        now = clock()
        for i, job in enumerate(registry.jobs):
            if now >= due[i]:
                job.work()
                due[i] = max(due[i] + job.period_s, now)
        if now >= turn:
            executor.spin_once(timeout_sec=0.0)
            turn = now + EXECUTOR_TURN_S
        wait_s = min(min(due), turn) - clock()
        if wait_s > 0.0:
            time.sleep(wait_s)

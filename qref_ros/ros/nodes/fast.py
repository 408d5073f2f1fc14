"""The emulator's fast mode: publish as fast as the consumers take, paced by their output."""
from __future__ import annotations

import time
from typing import Callable, Optional, Sequence

from qref_ros.ros.nodes.common import FLOW_CONTROL_TYPES
from qref_ros.ros.nodes.parameters import Spec
from qref_ros.stream.lateness import LatenessStats
from qref_ros.stream.pacing import flow_room
from qref_ros.stream.processors import EmulatorCore


FAST_SPECS = [
    Spec('flow_control_topic', '', 'fast only: stamped topic whose progress paces publishing'),
    Spec('flow_control_type', FLOW_CONTROL_TYPES[0], 'type of flow_control_topic',
         choices=FLOW_CONTROL_TYPES),
    Spec('flow_control_window', 200, 'fast only: tacts allowed ahead of flow_control_topic',
         low=1, high=100000),
    Spec('flow_control_timeout', 0.0, 'fast only: s without progress on flow_control_topic '
         'after which one batch goes out anyway (0 = wait for it)', low=0.0, high=3600.0),
]
"""The emulator parameters of this mode."""
FAST_TICK_S = 0.005
"""How often FastLoop.tick runs: it starts the loop, or (without flow control) sends a batch."""


class FastLoop:
    """
    The emulator's fast-mode publishing loop.

    Tacts go out in whole batches from a periodic tick (ros.nodes.periodic) and whenever the
    flow-control topic moves: with flow control, at most ``window`` tacts ahead of the last
    stamp seen there (e.g. drift/error, the end of the pipeline), so nothing is lost to a full
    queue; without it, one batch a tick, each waited for until the reliable subscribers
    acknowledged it. With ``timeout_s`` > 0, a flow topic that has not moved for that long
    lets one more batch go (a stack under test that answers only some samples, or none, must
    not hold the run forever); ``timeouts`` counts them.
    """

    def __init__(self, core: EmulatorCore, ready: Callable[[], bool],
                 publish: Callable[[Sequence[Optional[bytes]]], None],
                 publish_initial: Callable[[bytes], None],
                 publish_clock: Callable[[bytes], None], wait_acked: Callable[[], None], *,
                 batch: int, window: int, flow_control: bool, timeout_s: float = 0.0) -> None:
        self.core = core
        self._ready, self._publish, self._publish_initial = ready, publish, publish_initial
        self._publish_clock, self._wait_acked = publish_clock, wait_acked
        self.batch, self.window, self.flow_control = batch, window, flow_control
        self.flow_stamp_ns = -1
        self.next_index = 0
        """Next tact to publish; tact 0 is the truth at t_0 alone."""
        self.started_ns = 0
        self.last_sent = (0, 0)
        """(index, monotonic send time) of the last tact published (stream.health)."""
        self.finished = False
        self.error: Optional[str] = None
        self.scheduling = 'fast'
        self.lateness: Optional[LatenessStats] = None
        self.timeout_ns = round(timeout_s * 1e9)
        self.flow_moved_ns = 0
        self.timeouts = 0

    def tick(self) -> None:
        """Start once the graph is ready; without flow control, one acknowledged batch."""
        if self.finished:
            return
        if self.next_index == 0:
            if not self._ready():
                return
            # /clock first: a node on sim time never holds a message stamped ahead of it.
            self._publish_clock(self.core.clock(self.core.stamp_ns(0)))
            self._publish_initial(self.core.initial_truth())
            self.next_index, self.started_ns = 1, time.monotonic_ns()
            self.last_sent = (0, self.started_ns)
        if not self.flow_control and not self.core.done(self.next_index):
            self._publish_next(self.batch)
            self._wait_acked()
        elif (self.flow_control and self.timeout_ns and not self.core.done(self.next_index)
              and time.monotonic_ns() - max(self.flow_moved_ns, self.started_ns)
              > self.timeout_ns):
            self.timeouts += 1
            self.flow_moved_ns = time.monotonic_ns()
            self._publish_next(min(self.batch, self.core.steps - self.next_index + 1)
                               if self.core.steps is not None else self.batch)
        self.pump()

    def on_flow(self, stamp_ns: int) -> None:
        """Take that the flow-control topic reached ``stamp_ns``."""
        if stamp_ns > self.flow_stamp_ns:
            self.flow_stamp_ns = stamp_ns
            self.flow_moved_ns = time.monotonic_ns()
        self.pump()

    def pump(self) -> None:
        """Publish whole batches (or the tail) as far ahead of the flow stamp as allowed."""
        if self.next_index == 0 or self.finished:
            return
        core, batch = self.core, self.batch
        if self.flow_control:
            room = flow_room(self.flow_stamp_ns, core.stamp_ns(0), core.dt_ns, self.window,
                             self.next_index)
            remaining = core.steps - self.next_index + 1 if core.steps is not None else room
            while not core.done(self.next_index) and room >= min(batch, remaining):
                count = min(batch, room)
                self._publish_next(count)
                room -= count
                remaining -= count
        if core.done(self.next_index):
            self.finished = (not self.flow_control or self.timeout_ns > 0
                             or self.flow_stamp_ns >= core.stamp_ns(self.next_index - 1))

    def _publish_next(self, count: int) -> None:
        events, batch = self.core.events(self.next_index, count)
        taken = len(batch.imu)
        if taken:  # /clock at the batch's last stamp first, as at tact 0
            self._publish_clock(self.core.clock(self.core.stamp_ns(self.next_index + taken - 1)))
        for _, _, rows in events:
            for row in rows:
                self._publish(row)
        self.next_index += taken
        self.last_sent = (self.next_index - 1, time.monotonic_ns())

    def stop(self) -> None:
        """Nothing to stop: the loop runs in the node's process loop."""

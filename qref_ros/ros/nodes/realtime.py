"""The real-time publishing thread: an absolute schedule, computed ahead (emulator, player)."""
from __future__ import annotations

import ctypes
import gc
import os
import threading
import time
from typing import Any, Callable, List, Optional, Protocol, Sequence, Tuple

from qref_ros.ros.nodes.parameters import Spec
from qref_ros.stream.lateness import LatenessStats
from qref_ros.stream.pacing import RealtimeSchedule
from qref_ros.stream.processors import EmulatorCore
from qref_ros.stream.processors.timing import Event

START_LEAD_NS = 3_000_000
"""Tact 0 goes out this long after the subscribers are ready: time to encode ahead."""
LONGEST_SLEEP_S = 0.05
"""The thread sleeps at most this long at a time, so a stop is seen within it."""
PR_SET_TIMERSLACK = 29
"""prctl option (linux/prctl.h): this thread's timer slack, ns."""
Publish = Callable[[Sequence[Optional[bytes]]], None]
"""Publish one row of messages aligned with the emulator's publishers (EmulatorBatch.messages:
imu/data_raw, imu/delta_angle, truth/orientation, imu/mag, imu/delta_velocity[,
imu/time_reference]); None: not that topic."""


REALTIME_SPECS = [
    Spec('rate_factor', 1.0, 'realtime only: model seconds per wall second', read_only=False,
         low=1e-3, high=1e3),
    Spec('spin_before', 0.0, 'realtime only: busy-wait this long before a tact is due '
         'instead of sleeping, s (0 = sleep only, the cheapest)', low=0.0, high=0.01),
    Spec('realtime_priority', 0, 'realtime only: SCHED_FIFO priority of the publishing thread, '
         'one less for the main thread and (without shared memory) the DDS threads (0 = normal; '
         'refused by the system: a warning, normal priority)', low=0, high=99),
    Spec('lateness_file', '', 'realtime only: write the lateness of every tact (int64 ns) here'),
]
"""The emulator parameters of this mode."""


class EventSource(Protocol):
    """What a PacedLoop publishes: timed events, computed ahead by the source."""

    def ready(self) -> bool:
        """Tell whether the first event may go (its subscribers are there)."""

    def prepare(self) -> None:
        """Do what may take long before the first event (reading ahead): before the anchor."""

    def begin(self, stamp_ns: int) -> None:
        """Take that the first event goes out at wall-clock ``stamp_ns``; compute ahead."""

    def next_event(self) -> Optional[Tuple[int, Any]]:
        """Return (model ns after the first event's time, item) of the next event; None: done."""

    def publish(self, item: Any) -> None:
        """Publish an event's messages."""


class PacedLoop:
    """
    Publish each event of a source at its due time from a thread of its own.

    The first event goes out START_LEAD_NS after ``ready()``; each later one at its model-time
    offset over ``rate_factor`` after it, on the monotonic clock. The source computes ahead
    right after an event went out; the thread sleeps until ``spin_before_s`` before the next
    is due and spins for the rest, optionally at SCHED_FIFO ``priority``. The lateness of
    every event after the first is kept (``lateness``, ``lateness_file``); one later than
    ``period_ns`` over the rate factor counts in ``over_limit`` (0: none).
    """

    def __init__(self, source: EventSource, *, rate_factor: float, spin_before_s: float,
                 priority: int, lateness_file: str, warn: Callable[[str], None],
                 period_ns: int = 0) -> None:
        self.source = source
        self.rate_factor = rate_factor
        self.rate_changed = False
        self.spin_ns = round(spin_before_s * 1e9)
        self.priority = priority
        self.period_ns = period_ns
        self.lateness: Optional[LatenessStats] = LatenessStats(
            lateness_file, round(period_ns / rate_factor))
        self.warn = warn
        self.scheduling = 'normal'
        self.started_ns = 0
        self.last_sent = (0, 0)
        """(index, monotonic send time) of the last event published (stream.health)."""
        self.schedule: Optional[RealtimeSchedule] = None
        self.events_sent = 0
        self.error: Optional[str] = None
        self.finished = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop publishing, wait for the thread, write out the lateness file."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.lateness is not None:
            self.lateness.close()

    def _run(self) -> None:
        try:
            while not self.source.ready():
                if self._stop.wait(0.01):
                    return
            _precise_sleeps()
            self._raise_priority()
            self._schedule()
        except Exception as error:  # noqa: B902 - one line in the log, the node exits 1
            if not self._stop.is_set():
                self.error = f'realtime publishing failed: {error!r}'
        finally:
            self.finished = True

    def _raise_priority(self) -> None:
        """SCHED_FIFO for this thread and one less for the others; collect, freeze the heap."""
        if self.priority <= 0:
            return
        # A full collection of everything imported and built so far takes milliseconds, in
        # whichever thread triggers it; frozen objects are not scanned again.
        gc.collect()
        gc.freeze()
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            self.scheduling = f'SCHED_FIFO {self.priority}'
            _raise_other_threads(max(1, self.priority - 1))
        except (OSError, AttributeError) as error:
            self.warn(f'realtime_priority = {self.priority} refused by the system ({error}); '
                      'publishing at normal priority')

    def _schedule(self) -> None:
        """Sleep until ``spin_before`` ahead of each due time, spin, publish, compute ahead."""
        source, stop, clock, lateness = self.source, self._stop, time.monotonic_ns, self.lateness
        source.prepare()
        anchor_ns = clock() + START_LEAD_NS
        source.begin(time.time_ns() + START_LEAD_NS)
        event = source.next_event()
        if event is None:
            return
        schedule = self.schedule = RealtimeSchedule(self.rate_factor, anchor_ns, event[0])
        while clock() < anchor_ns:
            pass
        source.publish(event[1])
        self.started_ns, self.last_sent = anchor_ns, (self.sent_index(), anchor_ns)
        event = source.next_event()
        while not stop.is_set() and event is not None:
            if self.rate_changed:
                self.rate_changed = False
                schedule.change_rate(self.rate_factor, event[0])
                lateness.late_limit_ns = round(self.period_ns / self.rate_factor)
            due_ns = schedule.due_ns(event[0])
            wait_ns = due_ns - clock()
            if wait_ns > self.spin_ns:
                # time.sleep is clock_nanosleep: cheaper and earlier than Event.wait's lock
                time.sleep(min((wait_ns - self.spin_ns) * 1e-9, LONGEST_SLEEP_S))
                continue
            now = clock()
            while now < due_ns:
                now = clock()
            source.publish(event[1])
            lateness.add(now - due_ns)
            self.events_sent += 1
            self.last_sent = (self.sent_index(), now)
            event = source.next_event()

    def sent_index(self) -> int:
        """Index of the last event published (the first is 0)."""
        return self.events_sent


_INITIAL = object()
"""The emulator's first event: tact 0's truth and the description."""


class _EmulatorEvents:
    """The emulator's tacts as events: tact 0's truth, then ``core.events`` batch by batch."""

    def __init__(self, core: EmulatorCore, ready: Callable[[], bool], publish: Publish,
                 publish_initial: Callable[[bytes], None], batch: int) -> None:
        self.core, self.ready, self.batch = core, ready, batch
        self._publish, self._publish_initial = publish, publish_initial
        self.next_index = 0
        """Next truth tact to publish (published tacts: next_index − 1)."""
        self._first = 1
        self._ahead: List[Event] = []
        self._initial: Optional[bytes] = None

    def prepare(self) -> None:
        """Nothing to do before the anchor: a batch is computed within the start's lead."""

    def begin(self, stamp_ns: int) -> None:
        """Stamp tact 0 with ``stamp_ns`` unless the core has a fixed start; compute ahead."""
        if not self.core.started:
            self.core.start(stamp_ns)
        self._initial = self.core.initial_truth()
        self._fill()

    def _fill(self) -> None:
        if not self.core.done(self._first):
            events, batch = self.core.events(self._first, self.batch)
            self._first += len(batch.imu)
            self._ahead = events[::-1]

    def next_event(self) -> Optional[Tuple[int, Any]]:
        """Tact 0, then every event of the core, computed a batch ahead."""
        if self._initial is not None:
            return 0, _INITIAL
        if not self._ahead:
            self._fill()
        if not self._ahead:
            return None
        offset, tact, rows = self._ahead.pop()
        return offset, (tact, rows)

    def publish(self, item: Any) -> None:
        """Publish an event's rows (or tact 0's truth); count the truths out."""
        if item is _INITIAL:
            initial, self._initial = self._initial, None
            self._publish_initial(initial)  # type: ignore[arg-type]
            self.next_index = 1
            return
        tact, rows = item
        for row in rows:
            self._publish(row)
        if tact:
            self.next_index = tact + 1


class RealtimeLoop(PacedLoop):
    """
    The emulator in real time: tact n at start + n·Δt/rate_factor, an absolute schedule.

    The messages of ``batch`` tacts are computed and encoded ahead, right after a tact went
    out. Tact 0 goes out as soon as ``ready()``; unless the core was started with a fixed
    stamp, it is stamped with the wall clock at that moment, so a message's age at a
    subscriber is its transport delay. With timing faults the events are the core's: the
    truth at n·Δt, each sample when it is released. A tact later than Δt/rate_factor counts
    in the lateness's ``over_limit``.
    """

    def __init__(self, core: EmulatorCore, ready: Callable[[], bool], publish: Publish,
                 publish_initial: Callable[[bytes], None], *, rate_factor: float, batch: int,
                 spin_before_s: float, priority: int, lateness_file: str,
                 warn: Callable[[str], None]) -> None:
        self.core = core
        self.events = _EmulatorEvents(core, ready, publish, publish_initial, batch)
        super().__init__(self.events, rate_factor=rate_factor, spin_before_s=spin_before_s,
                         priority=priority, lateness_file=lateness_file, warn=warn,
                         period_ns=core.dt_ns)

    @property
    def next_index(self) -> int:
        """Next truth tact to publish; tact 0 is the truth at t_0 alone."""
        return self.events.next_index

    def sent_index(self) -> int:
        """Return the last truth tact published."""
        return max(0, self.events.next_index - 1)


DDS_THREAD, SHARED_MEMORY_THREAD = 'dds.', 'dds.shm'
"""How Fast DDS (2.14) names its threads, and those of its shared-memory transport."""


def _raise_other_threads(priority: int) -> None:
    """
    SCHED_FIFO ``priority`` for the main thread and, without shared memory, Fast DDS's threads.

    The publishing thread waits for whichever thread holds the GIL or a DDS writer's lock;
    at normal priority a busy machine preempts that thread (priority inversion), which an
    outside subscriber sees as delivery jitter (benchmarks/realtime_accuracy.py,
    docs/performance.md). In a process of the user's (a composition), their main thread is
    raised too: leave realtime_priority at 0 there if it ever spins. With Fast DDS's
    shared-memory transport in the process (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) the DDS
    threads stay at normal priority: raised, they made the port health check's stall of the
    publishing thread more frequent (docs/architecture.md, "DDS"). Other threads (numpy's,
    numba's) are left alone: a worker that spins at SCHED_FIFO would starve the machine.
    """
    own = threading.get_native_id()
    names = {int(t): _thread_name(int(t)) for t in os.listdir('/proc/self/task')
             if int(t) != own}
    shared_memory = any(name.startswith(SHARED_MEMORY_THREAD) for name in names.values())
    main = threading.main_thread().native_id
    for task, name in names.items():
        if task == main or (name.startswith(DDS_THREAD) and not shared_memory):
            try:
                os.sched_setscheduler(task, os.SCHED_FIFO, os.sched_param(priority))
            except OSError:  # the thread ended meanwhile
                pass


def _thread_name(task: int) -> str:
    try:
        with open(f'/proc/self/task/{task}/comm', encoding='utf-8') as comm:
            return comm.read().strip()
    except OSError:
        return ''


def _precise_sleeps() -> None:
    """
    Timer slack of 1 ns for this thread: its sleeps end when due, not up to 50 µs later.

    A SCHED_FIFO thread has no slack anyway; at normal priority this is what keeps wake-ups
    on time without spinning. Where prctl is missing, sleeps stay as precise as they were.
    """
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except (OSError, AttributeError):
        pass

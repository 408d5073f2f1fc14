"""The emulator's real-time publishing thread: an absolute schedule, encoded ahead."""
from __future__ import annotations

import ctypes
import gc
import os
import threading
import time
from typing import Callable, List, Optional, Sequence, Tuple

from qref_ros.ros.nodes.parameters import Spec
from qref_ros.stream.lateness import LatenessStats
from qref_ros.stream.pacing import RealtimeSchedule
from qref_ros.stream.processors import EmulatorCore

START_LEAD_NS = 3_000_000
"""Tact 0 goes out this long after the subscribers are ready: time to encode ahead."""
LONGEST_SLEEP_S = 0.05
"""The thread sleeps at most this long at a time, so a stop is seen within it."""
PR_SET_TIMERSLACK = 29
"""prctl option (linux/prctl.h): this thread's timer slack, ns."""
Publish = Callable[[Sequence[bytes]], None]
"""Publish one tact's messages (EmulatorBatch.messages: imu/data_raw, imu/delta_angle,
truth/orientation, imu/mag, imu/delta_velocity)."""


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


class RealtimeLoop:
    """
    Publish tact n at its due time from a thread of its own.

    The messages of ``batch`` tacts are computed and encoded ahead, right after a tact went
    out; the thread sleeps until ``spin_before_s`` before a tact is due and spins on the
    monotonic clock for the rest, optionally at SCHED_FIFO ``priority``. Tact 0 goes out as
    soon as ``ready()``; unless the core was started with a fixed stamp, it is stamped with
    the wall clock at that moment, so a message's age at a subscriber is its transport delay.
    """

    def __init__(self, core: EmulatorCore, ready: Callable[[], bool], publish: Publish,
                 publish_initial: Callable[[bytes], None], *, rate_factor: float, batch: int,
                 spin_before_s: float, priority: int, lateness_file: str,
                 warn: Callable[[str], None]) -> None:
        self.core = core
        self._ready, self._publish, self._publish_initial = ready, publish, publish_initial
        self.rate_factor = rate_factor
        self.rate_changed = False
        self.batch = batch
        self.spin_ns = round(spin_before_s * 1e9)
        self.priority = priority
        self.lateness: Optional[LatenessStats] = LatenessStats(
            lateness_file, round(core.dt_ns / rate_factor))
        self.warn = warn
        self.scheduling = 'normal'
        self.next_index = 0
        self.started_ns = 0
        self.last_sent = (0, 0)
        """(index, monotonic send time) of the last tact published (stream.health)."""
        self.schedule: Optional[RealtimeSchedule] = None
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
            while not self._ready():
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

    def _encoded(self, first: int) -> List[Tuple[bytes, ...]]:
        """Messages of the ``batch`` tacts from ``first`` on, ready to publish (last first)."""
        return self.core.batch(first, self.batch).messages()[::-1]

    def _schedule(self) -> None:
        """Sleep until ``spin_before`` ahead of each due time, spin, publish, compute ahead."""
        core, stop, clock, lateness = self.core, self._stop, time.monotonic_ns, self.lateness
        anchor_ns = clock() + START_LEAD_NS
        if not core.started:  # tact 0 is stamped when it goes out: START_LEAD_NS from now
            core.start(time.time_ns() + START_LEAD_NS)
        schedule = self.schedule = RealtimeSchedule(core.dt_ns, self.rate_factor, anchor_ns)
        ahead = [] if core.done(1) else self._encoded(1)
        initial = core.initial_truth()
        while clock() < anchor_ns:
            pass
        self._publish_initial(initial)
        self.started_ns, self.next_index, self.last_sent = anchor_ns, 1, (0, anchor_ns)
        while not stop.is_set() and not core.done(self.next_index):
            if self.rate_changed:
                self.rate_changed = False
                schedule.change_rate(self.rate_factor, self.next_index)
                lateness.late_limit_ns = round(core.dt_ns / self.rate_factor)
            due_ns = schedule.due_ns(self.next_index)
            wait_ns = due_ns - clock()
            if wait_ns > self.spin_ns:
                # time.sleep is clock_nanosleep: cheaper and earlier than Event.wait's lock
                time.sleep(min((wait_ns - self.spin_ns) * 1e-9, LONGEST_SLEEP_S))
                continue
            now = clock()
            while now < due_ns:
                now = clock()
            self._publish(ahead.pop())
            lateness.add(now - due_ns)
            self.last_sent = (self.next_index, now)
            self.next_index += 1
            if not ahead and not core.done(self.next_index):
                ahead = self._encoded(self.next_index)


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

"""
The emulator's messages under timing faults: what goes out when, stamped how (imu.timing).

The truth keeps the true timeline: truth/orientation of tact n is due at n·Δt. Each sample
the fault model releases (imu.timing.TimingModel) goes out at its release time with every
sensor message (imu/data_raw, imu/delta_angle, imu/mag, …) restamped with its sensor stamp,
the bytes otherwise those of the exact sample, and with imu/time_reference
(sensor_msgs/TimeReference: header.stamp = that sensor stamp, time_ref = the true instant it
stands for), from which the evaluator judges an estimate at the truth of its stamp
(docs/conventions.md, "Timing faults"). Events are produced batch by batch; one due after the
batch's last tact waits for a later batch (or the end of the stream).
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

from qref_ros.imu.timing import TimingConfig, TimingCounts, TimingModel
from qref_ros.stream import stamping

Row = Tuple[Optional[bytes], ...]
"""One set of messages aligned with the emulator's publishers; None: nothing on that topic."""
Event = Tuple[int, int, List[Row]]
"""(due time, ns from tact 0; the truth tact it carries, 0 for none; its rows, in order)."""
TIME_SOURCE = 'qref_ros true time'
"""TimeReference.source of imu/time_reference."""


def tact_events(offsets_ns: Sequence[int], tacts: Sequence[int],
                messages: Sequence[Row]) -> List[Event]:
    """Events of an unfaulted stream: each tact's messages at its own due time."""
    return [(offset, tact, [row]) for offset, tact, row in zip(offsets_ns, tacts, messages)]


class TimingFaults:
    """
    Turns the emulator's per-tact messages into timed events under ``config``'s faults.

    ``truth_position`` is the truth's place in a tact's messages (it is never faulted);
    every other message is a sensor message of the sample. Rows carry one more place at
    the end: imu/time_reference.
    """

    def __init__(self, config: TimingConfig, dt_ns: int, steps: Optional[int],
                 sensor_frame: str, truth_position: int) -> None:
        self.model = TimingModel(config, dt_ns, steps)
        self.dt_ns = int(dt_ns)
        self.sensor_frame = sensor_frame
        self.truth_position = truth_position
        self._held: Dict[int, Row] = {}
        """Messages of released-later samples, by tact."""
        self._pending: List[Tuple[int, int, int, int, Row]] = []
        """(due ns, order, sequence, truth tact, row) due after the last batch."""
        self._sequence = 0

    @property
    def counts(self) -> TimingCounts:
        """Count what the faults did so far."""
        return self.model.counts

    def events(self, tacts: Sequence[int], messages: Sequence[Row], start_ns: int,
               final: bool) -> List[Event]:
        """
        Return the events due up to the last of ``tacts`` (every event left when ``final``).

        ``tacts`` follow the previous call; ``messages`` are their per-tact messages.
        """
        items = self._pending
        self._pending = []
        truth = self.truth_position
        for tact, row in zip(tacts, messages):
            self._held[tact] = row
            only_truth = tuple(m if i == truth else None for i, m in enumerate(row)) + (None,)
            items.append((tact * self.dt_ns, 1, self._next(), tact, only_truth))
        if tacts:
            release = self.model.plan(int(tacts[0]), len(tacts), start_ns)
            held = [self._held[tact] for tact in release.tacts.tolist()]
            columns = [[None] * len(held) if i == truth else
                       stamping.restamp_many([row[i] for row in held], release.stamp_ns)
                       for i in range(len(held[0]) if held else 0)]
            references = stamping.encode_time_reference(release.stamp_ns, self.sensor_frame,
                                                        release.read_ns, TIME_SOURCE)
            for due, *sample in zip(release.release_ns.tolist(), *columns, references):
                items.append((due, 0, self._next(), 0, tuple(sample)))
            waiting = set(self.model.waiting_tacts)
            self._held = {t: row for t, row in self._held.items() if t in waiting}
        horizon = None if final or not tacts else int(tacts[-1]) * self.dt_ns
        items.sort(key=lambda item: item[:3])
        out: List[Event] = []
        for item in items:
            due, _, _, tact, row = item
            if horizon is not None and due > horizon:
                self._pending.append(item)
                continue
            if out and out[-1][0] == due:
                out[-1][2].append(row)
                if tact:
                    out[-1] = (due, tact, out[-1][2])
            else:
                out.append((due, tact, [row]))
        return out

    def _next(self) -> int:
        self._sequence += 1
        return self._sequence

"""When the emulator publishes: the real-time schedule and the fast-mode flow window."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

from qref_ros.checks import refuse


@dataclass
class RealtimeSchedule:
    """
    What is due at ``offset_ns`` of model time is due at anchor_ns + offset/rate_factor.

    Offsets count from the anchor's model time (tact 0's, the first message's); due times are
    on the monotonic clock. An absolute schedule: a late event goes out late, the next one is
    due on time, so lateness never accumulates. A rate change re-anchors at the next event.
    """

    rate_factor: float
    anchor_ns: int
    anchor_offset_ns: int = 0

    def due_ns(self, offset_ns: int) -> int:
        """Monotonic due time of what is due ``offset_ns`` of model time after the start."""
        return self.anchor_ns + round((offset_ns - self.anchor_offset_ns) / self.rate_factor)

    def change_rate(self, rate_factor: float, next_offset_ns: int) -> None:
        """Continue at ``rate_factor`` from the event at ``next_offset_ns`` (due when it was)."""
        self.anchor_ns = self.due_ns(next_offset_ns)
        self.anchor_offset_ns = next_offset_ns
        self.rate_factor = rate_factor


def flow_room(acked_stamp_ns: int, start_ns: int, dt_ns: int, window: int,
              next_index: int) -> int:
    """
    Return how many tacts the emulator may publish now.

    At most ``window`` ahead of the last stamp seen on the flow-control topic
    (``acked_stamp_ns``; below ``start_ns`` when nothing was seen).
    """
    acked = max(0, (acked_stamp_ns - start_ns) // dt_ns)
    return acked + window - next_index + 1


START_POLICIES = ('subscriber', 'min_subscribers', 'now')
"""When the emulator publishes tact 0: the first subscriber on imu/data_raw or
imu/delta_angle (a standalone sensor read by one stack), ``min_subscribers`` on each of its
three topics (qref run and the launch file wait for their own consumers), or at once."""

SENSOR_TOPICS = ('imu/data_raw', 'imu/delta_angle', 'truth/orientation')
START_SETTLE_S = 0.5


@dataclass(frozen=True)
class StartPolicy:
    """Whether the emulator may start, and what it still waits for, from matched counts."""

    start_on: str = 'subscriber'
    min_subscribers: Tuple[int, ...] = (1, 1, 1)

    @property
    def settle_s(self) -> float:
        """
        Return the seconds from the match to tact 0.

        A reader matched by the writer may not have matched the writer yet, and what it is
        sent meanwhile arrives only with the next heartbeat
        (hundreds of ms late, measured); START_SETTLE_S lets discovery finish both ways.
        """
        return 0.0 if self.start_on == 'now' else START_SETTLE_S

    def __post_init__(self) -> None:
        if self.start_on not in START_POLICIES:
            raise refuse('start_on', self.start_on, f'must be one of {", ".join(START_POLICIES)}')
        need = list(self.min_subscribers)
        if len(need) != 3 or any(n < 0 for n in need):
            raise refuse('min_subscribers', need,
                         f'must be 3 integers >= 0 ({", ".join(SENSOR_TOPICS)})')

    def waiting_for(self, matched: Tuple[int, ...], flow_topic: str = '',
                    flow_publishers: int = 1) -> str:
        """Return what is still missing ('' when tact 0 may go), from (raw, delta, truth)."""
        missing = []
        if self.start_on == 'subscriber' and matched[0] + matched[1] < 1:
            missing.append(f'a subscriber on {SENSOR_TOPICS[0]} or {SENSOR_TOPICS[1]} '
                           f'(matched {matched[0]}, {matched[1]})')
        if self.start_on == 'min_subscribers':
            missing += [f'{topic} {have}/{need}' for topic, have, need in
                        zip(SENSOR_TOPICS, matched, self.min_subscribers) if have < need]
        if flow_topic and flow_publishers < 1:
            missing.append(f'a publisher on {flow_topic} (flow control)')
        return '; '.join(missing)

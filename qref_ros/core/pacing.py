"""When the emulator publishes: the real-time schedule and the fast-mode flow window."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class RealtimeSchedule:
    """
    Tact n is due at anchor_ns + (n − anchor_index)·Δt/rate_factor on the monotonic clock.

    An absolute schedule: a late tact goes out late, the next one is due on time, so lateness
    never accumulates. A rate change re-anchors at the next tact.
    """

    dt_ns: int
    rate_factor: float
    anchor_ns: int
    anchor_index: int = 0

    @property
    def period_ns(self) -> float:
        """Wall nanoseconds per tact."""
        return self.dt_ns / self.rate_factor

    def due_ns(self, index: int) -> int:
        """Monotonic due time of tact ``index``."""
        return self.anchor_ns + round((index - self.anchor_index) * self.period_ns)

    def change_rate(self, rate_factor: float, next_index: int) -> None:
        """Continue at ``rate_factor`` from tact ``next_index`` (due when it was due)."""
        self.anchor_ns = self.due_ns(next_index)
        self.anchor_index = next_index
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

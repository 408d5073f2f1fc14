"""Stamp bookkeeping of a tact stream: next, gap, duplicate, reordered, restart."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Optional

NEXT = 'next'
FIRST = 'first'
GAP = 'gap'
DUPLICATE = 'duplicate'
REORDERED = 'reordered'
RESTART = 'restart'
RESTART_TACTS = 1000
"""A jump of this many tacts or more is a restart whatever ``restart_after_ns`` says."""


@dataclass
class StampTracker:
    """
    Classifies each stamp (integer ns) against the stream seen so far.

    The tact is learnt from the first two stamps unless given. A stamp one tact after the
    last is ``next``; equal a ``duplicate``; a jump back or ahead of at least the restart
    threshold a ``restart`` of the source; a smaller jump back ``reordered`` and a smaller
    jump ahead a ``gap``. The threshold is the larger of ``restart_after_ns`` and
    ``RESTART_TACTS`` tacts, so slow streams (Δt ≥ 1 s) are not mistaken for restarts.
    """

    tact_ns: Optional[int] = None
    restart_after_ns: int = 1_000_000_000
    last_ns: Optional[int] = None
    counts: Dict[str, int] = field(default_factory=lambda: {
        NEXT: 0, FIRST: 0, GAP: 0, DUPLICATE: 0, REORDERED: 0, RESTART: 0})
    missing: int = 0
    """Tacts skipped over by gaps (when the tact is known)."""

    def classify(self, stamp_ns: int) -> str:
        """Classify ``stamp_ns`` and advance the stream when it moves forward."""
        kind = self._kind(stamp_ns)
        self.counts[kind] += 1
        if kind in (NEXT, FIRST, GAP, RESTART):
            if kind == NEXT and self.tact_ns is None and self.last_ns is not None:
                self.tact_ns = stamp_ns - self.last_ns
            if kind == GAP and self.tact_ns:
                self.missing += (stamp_ns - self.last_ns) // self.tact_ns - 1
            self.last_ns = stamp_ns
        return kind

    def restart_threshold_ns(self) -> int:
        """Smallest stamp jump taken as a restart."""
        return max(self.restart_after_ns, RESTART_TACTS * (self.tact_ns or 0))

    def _kind(self, stamp_ns: int) -> str:
        if self.last_ns is None:
            return FIRST
        step = stamp_ns - self.last_ns
        if step == 0:
            return DUPLICATE
        if self.tact_ns is None and step > 0:
            return NEXT
        if abs(step) >= self.restart_threshold_ns():
            return RESTART
        if step < 0:
            return REORDERED
        if self.tact_ns is None or step == self.tact_ns:
            return NEXT
        return GAP

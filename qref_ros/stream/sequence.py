"""Stamp bookkeeping of a tact stream: next, gap, duplicate, reordered, restart."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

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

    The tact is learnt unless given: the smallest forward step seen so far (so a stream that
    loses messages from its start, e.g. under best_effort QoS, still learns Δt once two
    consecutive tacts arrive). A stamp one tact after the last is ``next``; equal a
    ``duplicate``; a jump back or ahead of at least the restart threshold a ``restart`` of the
    source; a smaller jump back ``reordered`` and a smaller jump ahead a ``gap``. The
    threshold is the larger of ``restart_after_ns`` and ``RESTART_TACTS`` tacts, so slow
    streams (Δt ≥ 1 s) are not mistaken for restarts. ``missing`` is worked out from the
    forward steps with the tact as known now, so an early wrong guess is not counted; a step
    taken while the tact is still unknown that is as long as a restart is not counted either
    (a stream whose first messages are lost, or a slow one, whose tact is never learnt).
    """

    tact_ns: Optional[int] = None
    restart_after_ns: int = 1_000_000_000
    last_ns: Optional[int] = None
    counts: Dict[str, int] = field(default_factory=lambda: {
        NEXT: 0, FIRST: 0, GAP: 0, DUPLICATE: 0, REORDERED: 0, RESTART: 0})
    learn_tact: Optional[bool] = None
    """Learn the tact from the stamps; default: when ``tact_ns`` is not given."""
    forward_ns: int = 0
    forward_steps: int = 0
    """Sum and number of the forward steps within segments (next and gap)."""

    def __post_init__(self) -> None:
        if self.learn_tact is None:
            self.learn_tact = self.tact_ns is None

    @property
    def missing(self) -> int:
        """Tacts skipped over by gaps, by the tact as known now (0 while it is unknown)."""
        if not self.tact_ns:
            return 0
        return self.forward_ns // self.tact_ns - self.forward_steps

    def classify(self, stamp_ns: int) -> str:
        """Classify ``stamp_ns`` and advance the stream when it moves forward."""
        if self.learn_tact and self.last_ns is not None:
            step = stamp_ns - self.last_ns
            if 0 < step < (self.tact_ns or step + 1) and step < self.restart_after_ns:
                self.tact_ns = step
        kind = self._kind(stamp_ns)
        self.counts[kind] += 1
        if kind in (NEXT, FIRST, GAP, RESTART):
            if kind in (NEXT, GAP) and (self.tact_ns is not None or
                                        stamp_ns - self.last_ns < self.restart_after_ns):
                self.forward_ns += stamp_ns - self.last_ns
                self.forward_steps += 1
            self.last_ns = stamp_ns
        return kind

    def classify_all(self, stamps_ns: Sequence[int]) -> Optional[List[str]]:
        """
        Classify a batch; None when every stamp is ``next`` (the common case, counted at once).

        Same result as ``classify`` on each stamp in turn.
        """
        tact = self.tact_ns
        if tact and self.last_ns is not None and len(stamps_ns):
            last, n = self.last_ns, len(stamps_ns)
            if stamps_ns[0] == last + tact and stamps_ns[-1] == last + n * tact and all(
                    b - a == tact for a, b in zip(stamps_ns, stamps_ns[1:])):
                self.counts[NEXT] += n
                self.forward_ns += n * tact
                self.forward_steps += n
                self.last_ns = stamps_ns[-1]
                return None
        return [self.classify(stamp) for stamp in stamps_ns]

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

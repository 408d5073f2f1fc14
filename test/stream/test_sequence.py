"""StampTracker: each stamp's kind, the tacts missing, and the batch path equal to one by one."""
from __future__ import annotations

import random
from typing import List

import pytest
from qref_ros.stream.sequence import (DUPLICATE, FIRST, GAP, NEXT, REORDERED, RESTART,
                                      StampTracker)

MS = 1_000_000


def _classified(stamps: List[int], **options) -> StampTracker:
    tracker = StampTracker(**options)
    for stamp in stamps:
        tracker.classify(stamp)
    return tracker


def test_a_hole_in_a_stream_counts_its_tacts():
    stamps = [k * MS for k in range(10)] + [k * MS for k in range(13, 20)]
    tracker = _classified(stamps)
    assert tracker.tact_ns == MS
    assert tracker.counts[GAP] == 1 and tracker.missing == 3
    assert tracker.counts[NEXT] == len(stamps) - 2 and tracker.counts[FIRST] == 1


def test_a_hole_before_the_tact_is_known_counts_by_the_tact_learnt_later():
    """First message, then 4 lost, then the stream: Δt is learnt after, the 4 still count."""
    tracker = _classified([0, 5 * MS, 6 * MS, 7 * MS])
    assert tracker.tact_ns == MS and tracker.missing == 4


def test_a_start_up_hole_as_long_as_a_restart_is_not_counted():
    """A subscriber that caught one early message, then the stream 2 s later: no 2000 lost."""
    stamps = [0] + [2000 * MS + k * MS for k in range(50)]
    tracker = _classified(stamps)
    assert tracker.tact_ns == MS
    assert tracker.missing == 0 and tracker.counts[RESTART] == 0


def test_duplicates_reordering_and_restarts():
    tracker = _classified([0, MS, 2 * MS, 2 * MS, MS, 3 * MS, 4 * MS, 10_000 * MS,
                           10_001 * MS, 5 * MS])
    assert tracker.counts[DUPLICATE] == 1 and tracker.counts[REORDERED] == 1
    assert tracker.counts[RESTART] == 2 and tracker.missing == 0


def test_slow_streams_are_not_restarts():
    """At Δt = 2 s a step is longer than restart_after_ns, shorter than 1000 tacts."""
    tracker = _classified([k * 2000 * MS for k in range(5)], tact_ns=2000 * MS)
    assert tracker.counts[RESTART] == 0 and tracker.counts[NEXT] == 4


@pytest.mark.parametrize('seed', range(20))
def test_batches_classify_as_one_by_one(seed):
    rng = random.Random(seed)
    stamps, now = [], rng.randrange(10 ** 12)
    for _ in range(400):
        event = rng.random()
        if event < 0.03:
            now += rng.randrange(2, 9) * MS
        elif event < 0.05:
            now -= rng.randrange(1, 3) * MS
        elif event < 0.06:
            now += rng.choice([-1, 1]) * 5000 * MS
        elif event < 0.07:
            pass  # the same stamp again
        else:
            now += MS
        stamps.append(now)
    one = _classified(stamps)
    batched = StampTracker()
    at = 0
    while at < len(stamps):
        size = rng.randrange(1, 40)
        kinds = batched.classify_all(stamps[at:at + size])
        assert kinds is None or len(kinds) == len(stamps[at:at + size])
        at += size
    assert batched.counts == one.counts
    assert (batched.missing, batched.tact_ns, batched.last_ns) == (
        one.missing, one.tact_ns, one.last_ns)

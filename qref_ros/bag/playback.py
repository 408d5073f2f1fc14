"""
A bag's messages in playback order, and what a player needs to know of it beforehand.

Messages are read in file order by the bag reader (past damage: what is readable, as
``qref bag-info`` lists it) and handed on in time order through a bounded reordering queue,
as rosbag2's player does (a priority queue of REORDER_WINDOW messages; equal times keep their
file order). The time is the log (receive) time, or with ``sent`` the publish time (rosbag2's
``--message-order received|sent``). Messages of one time form one event.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import heapq
import itertools
import os
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

from qref_ros.bag.errors import BagError
from qref_ros.bag.reader import BagInfo, iter_records, read_bag_info
from qref_ros.checks import Refusal

REORDER_WINDOW = 4096
"""Messages held to put a file's receive order back into time order (rosbag2: 1000)."""
MESSAGE_ORDERS = ('received', 'sent')
"""By the log (receive) time, or by the publish (send) time."""


@dataclass(frozen=True)
class PlayTopic:
    """One topic to play: its absolute name, type, offered QoS and message count."""

    name: str
    msgtype: str
    qos: Dict[str, Any]
    """The first offered QoS profile of the recording ({} when the bag has none)."""
    count: int


@dataclass
class PlayPlan:
    """What a playback of a bag will do, known before it starts."""

    info: BagInfo
    topics: List[PlayTopic]
    skipped: List[str] = field(default_factory=list)
    """What the reader cannot play: the bag's damage as ``qref bag-info`` lists it."""


def absolute(topic: str) -> str:
    """Return a topic name as bags store it (absolute)."""
    return topic if topic.startswith('/') else '/' + topic


def play_plan(path: str | os.PathLike[str], topics: Sequence[str] = ()) -> PlayPlan:
    """
    Check the bag and the topics asked for (all when none); a Refusal names what is wrong.

    A damaged or cut bag is played as far as it is readable; ``skipped`` says what is not.
    """
    try:
        info = read_bag_info(path)
    except BagError as error:
        raise Refusal('bag', os.fspath(path), str(error)) from None
    wanted = [absolute(t) for t in topics]
    unknown = [t for t in wanted if t not in info.topics]
    if unknown:
        raise Refusal('--topics', unknown[0], 'the bag has no such topic; it has '
                      + ', '.join(info.topics))
    chosen = [info.topics[t] for t in (wanted or list(info.topics))]
    plan = PlayPlan(info, [PlayTopic(t.name, t.msgtype, dict(t.offered_qos_profiles[0])
                                     if t.offered_qos_profiles else {}, t.message_count)
                           for t in chosen if t.message_count > 0])
    if not plan.topics:
        raise Refusal('bag', str(path), 'it holds no message on the topics to play')
    if not info.complete:
        plan.skipped = list(info.problems) or [f'the bag is {info.state}']
    return plan


def ordered(path: str | os.PathLike[str], topics: Sequence[str], message_order: str = 'received',
            start_offset_ns: int = 0, window: int = REORDER_WINDOW
            ) -> Iterator[Tuple[int, str, bytes]]:
    """
    Yield (time ns, topic, CDR) of ``topics`` in time order, from ``start_offset_ns`` on.

    The offset counts from the first message's time. A message more than ``window``
    messages out of its place comes when it is read, later than its time (the player
    publishes it at once).
    """
    by_sent = message_order == 'sent'
    heap: List[Tuple[int, int, str, bytes]] = []
    counter = itertools.count()
    first: Optional[int] = None
    for topic, _, log_ns, publish_ns, data in iter_records(path, topics):
        when = publish_ns if by_sent else log_ns
        heapq.heappush(heap, (when, next(counter), topic, bytes(data)))
        if len(heap) > window:
            first = yield from _emit(heap, first, start_offset_ns)
    while heap:
        first = yield from _emit(heap, first, start_offset_ns)


def _emit(heap: List[Tuple[int, int, str, bytes]], first: Optional[int],
          start_offset_ns: int) -> Iterator[Tuple[int, str, bytes]]:
    """Pop the earliest message; yield it unless it lies before the start offset."""
    when, _, topic, data = heapq.heappop(heap)
    first = when if first is None else first
    if when - first >= start_offset_ns:
        yield when, topic, data
    return first


def events(messages: Iterator[Tuple[int, str, bytes]]
           ) -> Iterator[Tuple[int, List[Tuple[str, bytes]]]]:
    """Group time-ordered messages into events: (time ns, [(topic, CDR), …]) of one time."""
    current: Optional[int] = None
    group: List[Tuple[str, bytes]] = []
    for when, topic, data in messages:
        if current is not None and when != current:
            yield current, group
            group = []
        current = when
        group.append((topic, data))
    if current is not None:
        yield current, group

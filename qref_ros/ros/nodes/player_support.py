"""
What only bag_player needs: the bag's events as a PacedLoop source, restamping, QoS.

Each event (the messages of one time, bag.playback) is due at its time after the first
event's, over the rate factor. With ``restamp`` ``now`` every header stamp moves by one offset,
fixed when the first event goes out: the first stamped message then carries the wall clock
of its publication, and every stamp keeps its distance to every other (across topics too).
A TimeReference moves its time_ref alike, /clock its time, and a qref_ros bag's run
description its start stamp, so the truth and the model stay exact against the moved stamps.
With ``loop`` the bag starts again a step after its last event, the offset growing by that
period (``keep`` repeats the stamps, as ``ros2 bag play --loop`` does).
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable, Dict, Iterator, List, Optional, Tuple

from qref_ros.bag.playback import events, ordered, PlayPlan
from qref_ros.bag.qos import offered_profile
from qref_ros.core.description import RunDescription
from qref_ros.stream import cdr, stamping
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

Restamp = Callable[[bytes, int], bytes]
"""Move a serialized message's stamps by an offset (ns)."""


def rclpy_qos(offered: Dict[str, Any]) -> QoSProfile:
    """Return the QoS to publish a recorded topic with: what its recording offered."""
    profile = offered_profile(offered)
    return QoSProfile(
        history={'keep_all': HistoryPolicy.KEEP_ALL, 'system_default':
                 HistoryPolicy.SYSTEM_DEFAULT}.get(profile.history, HistoryPolicy.KEEP_LAST),
        depth=max(1, profile.depth),
        reliability={'best_effort': ReliabilityPolicy.BEST_EFFORT, 'system_default':
                     ReliabilityPolicy.SYSTEM_DEFAULT}.get(profile.reliability,
                                                           ReliabilityPolicy.RELIABLE),
        durability={'transient_local': DurabilityPolicy.TRANSIENT_LOCAL, 'system_default':
                    DurabilityPolicy.SYSTEM_DEFAULT}.get(profile.durability,
                                                         DurabilityPolicy.VOLATILE))


def _header(data: bytes, offset_ns: int) -> bytes:
    return stamping.restamp(data, cdr.header_stamp_ns(data) + offset_ns)


def _kept(data: bytes, offset_ns: int) -> bytes:
    return data


def restamper(msg_type: type) -> Optional[Restamp]:
    """
    Return how a message of ``msg_type`` is restamped; None when it carries no stamp.

    A type whose first field is a std_msgs/Header (its stamp), a TimeReference (also its
    time_ref), a rosgraph_msgs/Clock (its time, where a header's stamp would be).
    """
    fields = list(msg_type.get_fields_and_field_types().items())
    if msg_type.__name__ == 'TimeReference':
        return stamping.shift_time_reference
    if fields and fields[0][1] in ('std_msgs/Header', 'builtin_interfaces/Time'):
        return _header
    return None


class BagEvents:
    """The events of a PlayPlan, published through ``publishers`` (absolute topic → publish)."""

    def __init__(self, path: str, plan: PlayPlan, publishers: Dict[str, Callable[[bytes], None]],
                 restampers: Dict[str, Optional[Restamp]], *, restamp: bool,
                 message_order: str, start_offset_ns: int, loop: bool,
                 ready: Callable[[], bool],
                 publish_clock: Optional[Callable[[bytes], None]] = None,
                 description: Optional[RunDescription] = None,
                 publish_description: Optional[Callable[[str], None]] = None) -> None:
        self.path, self.plan, self.publishers = path, plan, publishers
        self.restampers = {t: r if restamp and r is not None else _kept
                           for t, r in restampers.items()}
        self.restamp = restamp
        self.message_order, self.start_offset_ns, self.loop = message_order, start_offset_ns, loop
        self.ready = ready
        self._publish_clock, self._publish_description = publish_clock, publish_description
        self.description = description
        self.played: Dict[str, int] = dict.fromkeys(publishers, 0)
        self.events = 0
        self.loops = 0
        self.offset_ns = 0
        """The restamp offset of the loop being played, ns (0 with ``keep``)."""
        self._stream: Optional[Iterator[Tuple[int, List[Tuple[str, bytes]]]]] = None
        self._ahead: Optional[Tuple[int, List[Tuple[str, bytes]]]] = None
        self._first_ns = 0
        self._second_ns: Optional[int] = None
        self._last_ns = 0
        self._shift_ns = 0
        """Model ns of the loops played before this one."""

    def _open(self) -> Optional[Tuple[int, List[Tuple[str, bytes]]]]:
        self._stream = events(ordered(self.path, list(self.publishers), self.message_order,
                                      self.start_offset_ns))
        return next(self._stream, None)

    def prepare(self) -> None:
        """Open the bag and read ahead (the reordering queue fills) before the start."""
        self._ahead = self._open()

    def begin(self, stamp_ns: int) -> None:
        """With ``now``, stamp the first stamped message ``stamp_ns``; move the description."""
        if self._ahead is None:
            return
        self._first_ns = self._ahead[0]
        stamped = [data for topic, data in self._ahead[1]
                   if self.restampers[topic] is not _kept]
        first_stamp = cdr.header_stamp_ns(stamped[0]) if stamped else self._first_ns
        self.offset_ns = stamp_ns - first_stamp if self.restamp else 0
        if self.description is not None and self._publish_description is not None:
            moved = replace(self.description, start_ns=self.description.start_ns
                            + self.offset_ns)
            self._publish_description(moved.to_json())

    def next_event(self) -> Optional[Tuple[int, Any]]:
        """Return the next event: (model ns after the first, its messages); None at the end."""
        event = self._ahead if self._ahead is not None else next(self._stream, None) \
            if self._stream is not None else None
        self._ahead = None
        if event is None and self.loop and self._second_ns is not None:
            self.loops += 1
            period = self._last_ns - self._first_ns + (self._second_ns - self._first_ns)
            self._shift_ns += period
            if self.restamp:
                self.offset_ns += period
            event = self._open()
        if event is None:
            return None
        when, messages = event
        if when != self._first_ns and self._second_ns is None:
            self._second_ns = when
        self._last_ns = max(self._last_ns, when)
        return self._shift_ns + when - self._first_ns, (when, messages)

    def publish(self, item: Any) -> None:
        """Publish one event's messages, restamped; /clock first when asked for."""
        when, messages = item
        offset = self.offset_ns
        if self._publish_clock is not None:
            self._publish_clock(cdr.encode_clock(when + offset))
        for topic, data in messages:
            self.publishers[topic](self.restampers[topic](data, offset))
            self.played[topic] += 1
        self.events += 1

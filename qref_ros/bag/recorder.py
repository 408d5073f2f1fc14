"""Recorder: the evaluator's bag of pipeline topics, shared by the node and ``qref record``."""
from __future__ import annotations

from contextlib import contextmanager
import os
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, TYPE_CHECKING

from qref_ros.bag.errors import BagError
from qref_ros.bag.qos import QosProfile
from qref_ros.bag.writer import BagWriter
from qref_ros.checks import refuse

if TYPE_CHECKING:
    from qref_ros.core.description import RunDescription, RunOutcome


class Recorder:
    """
    A BagWriter with one channel per recorded topic (relative name → channel).

    A write that fails (disk full, …) closes the bag with what is complete and keeps the
    reason in ``error``; later writes are dropped and counted in ``dropped``, so the caller
    reports and stops.
    """

    def __init__(self, path: str | os.PathLike[str], topics: Dict[str, str],
                 qos: QosProfile, *, resolve: Callable[[str], str],
                 overwrite: bool = False, compression: str = 'none',
                 flush_period_s: float = 1.0,
                 custom_data: Optional[Dict[str, str]] = None) -> None:
        self.writer: Optional[BagWriter] = BagWriter(
            path, overwrite=overwrite, compression=compression, flush_period_s=flush_period_s,
            custom_data=custom_data)
        self.channels = {topic: self.writer.add_topic(resolve(topic), type_name, qos)
                         for topic, type_name in topics.items()}
        self.error: Optional[str] = None
        self.dropped = 0
        self._custom: Dict[str, str] = dict(custom_data or {})
        self._counts: Dict[str, int] = dict(self.writer.counts)
        self.writer.on_failure = self._failure_outcome

    @classmethod
    def create(cls, path: str | os.PathLike[str], topics: Dict[str, str], qos: QosProfile,
               **options: Any) -> Recorder:
        """Create a Recorder; a bag that cannot be created is a ValueError naming ``bag``."""
        try:
            return cls(path, topics, qos, **options)
        except BagError as error:
            raise refuse('bag', str(path), str(error)) from None

    @property
    def counts(self) -> Dict[str, int]:
        """Messages recorded so far by bag topic name (absolute)."""
        if self.writer is not None:
            self._counts = self.writer.counts
        return dict(self._counts)

    def records(self, topic: str) -> bool:
        """Whether ``topic`` (relative name) goes to the bag."""
        return topic in self.channels

    def write(self, topic: str, stamp_ns: int, data: bytes,
              publish_ns: Optional[int] = None) -> None:
        """Record one message of ``topic`` at its stamp; ``publish_ns`` defaults to it."""
        self.write_many(topic, [stamp_ns], [data], publish_ns)

    def write_many(self, topic: str, stamps_ns: Sequence[int], messages: Sequence[bytes],
                   publish_ns: Optional[int] = None) -> None:
        """Record messages of ``topic`` at their stamps (one publish time for all, if given)."""
        channel = self.channels.get(topic)
        if channel is None:
            return
        if self.writer is None:
            self.dropped += len(messages)
            return
        write = self.writer.write
        try:
            for stamp, data in zip(stamps_ns, messages):
                write(channel, stamp, data, stamp if publish_ns is None else publish_ns)
        except BagError as error:
            self._fail(error)

    @contextmanager
    def guard(self) -> Iterator[Callable[[int, int, bytes, int], None]]:
        """
        Yield the writer's own ``write(channel, stamp_ns, data, publish_ns)`` for a hot loop.

        A failure inside the block closes the bag and sets ``error`` as ``write_many`` does.
        """
        if self.writer is None:
            def dropped(channel: int, stamp_ns: int, data: bytes, publish_ns: int) -> None:
                self.dropped += 1
            yield dropped
            return
        try:
            yield self.writer.write
        except BagError as error:
            self._fail(error)

    def describe(self, description: RunDescription) -> None:
        """
        Store what produced this bag: metadata.yaml ``custom_data`` and an MCAP metadata record.

        Both hold ``{core.description.KEY: description.to_json()}`` (the record is named KEY
        too). Callable at any time before ``close``, e.g. when emulator/description arrives;
        a later call replaces custom_data and adds another record (readers take the last). A
        failure closes the bag and sets ``error`` as a failed write does; after ``close`` the
        call does nothing.
        """
        from qref_ros.core.description import KEY

        self._store(KEY, description.to_json())

    def finish(self, outcome: RunOutcome) -> None:
        """
        Store what was written and why the recording ended, before ``close``.

        As ``describe`` stores the description, under core.description.OUTCOME_KEY.
        """
        from qref_ros.core.description import OUTCOME_KEY

        self._store(OUTCOME_KEY, outcome.to_json())

    def _failure_outcome(self, stored: List[int], full: bool) -> Dict[str, str]:
        """Return a described bag's outcome when a write fails: the increments stored."""
        from qref_ros.core.description import INCREMENT_TOPIC, KEY, OUTCOME_KEY, RunOutcome

        channel = self.channels.get(INCREMENT_TOPIC.lstrip('/'))
        if KEY not in self._custom or channel is None:
            return {}
        ended = 'disk full' if full else 'write failed'
        return {OUTCOME_KEY: RunOutcome(ended, stored[channel]).to_json()}

    def _store(self, key: str, text: str) -> None:
        if self.writer is None:
            return
        self._custom[key] = text
        try:
            self.writer.set_custom_data(dict(self._custom))
            self.writer.add_metadata(key, {key: text})
        except BagError as error:
            self._fail(error)

    def flush(self) -> None:
        """Complete the current chunk (at most ``flush_period_s`` of data is at risk)."""
        if self.writer is not None:
            try:
                self.writer.flush()
            except BagError as error:
                self._fail(error)

    def close(self) -> None:
        """Finalise the bag; idempotent."""
        writer, self.writer = self.writer, None
        if writer is not None:
            self._counts = writer.counts
            try:
                writer.close()
            except BagError as error:
                self.error = self.error or str(error)

    def _fail(self, error: BagError) -> None:
        self.error = str(error)
        self.close()

"""Reading bags written by BagWriter (or rosbag2), including files whose writer died."""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any, BinaryIO, Iterable, Iterator

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, MAGIC_SIZE, StreamReader
import yaml

from . import metadata as meta
from .errors import BagError

MAGIC = b'\x89MCAP0\r\n'


class _ExactReader:
    """A binary stream whose short reads raise EndOfFile, so a cut record is never parsed."""

    def __init__(self, stream: BinaryIO) -> None:
        self._stream = stream

    def read(self, size: int) -> bytes:
        data = self._stream.read(size)
        if len(data) < size:
            raise EndOfFile()
        return data


class McapScan:
    """
    Records of one MCAP file in file order, stopping cleanly where the file is cut.

    After iterating, ``truncated`` tells whether the data section ended early and
    ``error`` holds the reason if a complete record was unreadable (corruption).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: list[Metadata] = []
        self.truncated = False
        self.error: str | None = None

    def records(self) -> Iterator[McapRecord]:
        """Yield Schema, Channel, Message and Metadata records of the data section."""
        with open(self.path, 'rb') as stream:
            reader = StreamReader(_ExactReader(stream), emit_chunks=True)  # type: ignore[arg-type]
            records = reader.records
            while True:
                try:
                    record = next(records)
                    inner = (breakup_chunk(record, validate_crc=True)
                             if isinstance(record, Chunk) else [record])
                except StopIteration:
                    return
                except EndOfFile:
                    self.truncated = True
                    return
                except (McapError, ValueError, RuntimeError) as err:
                    self.error = f'unreadable record at byte {stream.tell()}: {err}'
                    return
                for item in inner:
                    if isinstance(item, Schema):
                        self.schemas[item.id] = item
                    elif isinstance(item, Channel):
                        self.channels[item.id] = item
                    elif isinstance(item, Metadata):
                        self.metadata.append(item)
                    if isinstance(item, (DataEnd, Footer)):
                        return
                    yield item

    def msgtype(self, channel: Channel) -> str:
        """Return the schema name (message type) of a channel, empty if it has none."""
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema else ''

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """Yield (channel, message) for every complete message."""
        for record in self.records():
            if isinstance(record, Message):
                yield self.channels[record.channel_id], record


@dataclass
class TopicInfo:
    """One topic of a bag."""

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_hash: str = ''


@dataclass
class BagInfo:
    """Summary of a bag: topics, counts, time span; ``complete`` is False for a cut file."""

    path: Path
    topics: dict[str, TopicInfo]
    message_count: int
    start_ns: int
    duration_ns: int
    files: list[str]
    complete: bool
    problems: list[str] = field(default_factory=list)

    @property
    def end_ns(self) -> int:
        """Log time of the last message."""
        return self.start_ns + self.duration_ns


def is_complete(mcap_path: Path) -> bool:
    """Whether an MCAP file ends with its closing magic (its writer finished)."""
    try:
        with open(mcap_path, 'rb') as stream:
            if stream.seek(0, os.SEEK_END) < 2 * MAGIC_SIZE:
                return False
            stream.seek(-MAGIC_SIZE, os.SEEK_END)
            return stream.read(MAGIC_SIZE) == MAGIC
    except OSError as err:
        raise BagError(f'cannot read {mcap_path}: {err.strerror}') from None


def mcap_files(path: str | os.PathLike[str]) -> tuple[Path, list[Path]]:
    """Return (bag directory, its MCAP files) for a bag directory or a single .mcap file."""
    path = Path(path)
    if path.is_file():
        return path.parent, [path]
    if not path.is_dir():
        raise BagError(f'no bag at {path}')
    data = meta.read_metadata(path)
    if data is not None:
        files = [path / Path(name).name for name in data.get('relative_file_paths', [])]
    else:
        files = sorted(path.glob('*.mcap'))
    if not files or not all(f.is_file() for f in files):
        raise BagError(f'bag {path} has no MCAP files (or some listed in metadata.yaml are '
                       'missing)')
    return path, files


def iter_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None
                  ) -> Iterator[tuple[str, str, int, bytes]]:
    """
    Yield (topic, msgtype, log_time_ns, cdr_bytes) in file order; a cut file ends early.

    Raises BagError: a complete record is unreadable (corruption, not truncation).
    """
    wanted = None if topics is None else set(topics)
    for file in mcap_files(path)[1]:
        scan = McapScan(file)
        for channel, message in scan.messages():
            if wanted is None or channel.topic in wanted:
                yield channel.topic, scan.msgtype(channel), message.log_time, message.data
        if scan.error:
            raise BagError(f'{file}: {scan.error}')


def _info_from_metadata(bag_dir: Path, data: dict[str, Any], complete: bool) -> BagInfo:
    topics = {}
    for entry in data['topics_with_message_count']:
        tmeta = entry['topic_metadata']
        qos = tmeta.get('offered_qos_profiles') or []
        topics[tmeta['name']] = TopicInfo(
            tmeta['name'], tmeta['type'], entry['message_count'],
            yaml.safe_load(qos) if isinstance(qos, str) else qos,
            tmeta.get('type_description_hash', ''))
    return BagInfo(bag_dir, topics, data['message_count'],
                   data['starting_time']['nanoseconds_since_epoch'],
                   data['duration']['nanoseconds'], list(data['relative_file_paths']),
                   complete)


def _topic_info(scan: McapScan, channel: Channel) -> TopicInfo:
    qos = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '')) or []
    return TopicInfo(channel.topic, scan.msgtype(channel), 0, qos,
                     channel.metadata.get('topic_type_hash', ''))


def scan_info(bag_dir: Path, files: list[Path]) -> BagInfo:
    """Build a BagInfo by reading every complete message of the files."""
    topics: dict[str, TopicInfo] = {}
    t_min, t_max, complete = 2**64, -1, True
    for file in files:
        scan = McapScan(file)
        for channel, message in scan.messages():
            info = topics.get(channel.topic) or topics.setdefault(
                channel.topic, _topic_info(scan, channel))
            info.message_count += 1
            t_min = min(t_min, message.log_time)
            t_max = max(t_max, message.log_time)
        for channel in scan.channels.values():
            topics.setdefault(channel.topic, _topic_info(scan, channel))
        complete = complete and not scan.truncated and not scan.error and is_complete(file)
    count = sum(t.message_count for t in topics.values())
    return BagInfo(bag_dir, topics, count, t_min if count else 0,
                   t_max - t_min if count else 0, [f.name for f in files], complete)


def read_bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Summarise a bag: from metadata.yaml when its MCAP is complete, else by scanning."""
    bag_dir, files = mcap_files(path)
    data = meta.read_metadata(bag_dir)
    if data is not None and Path(path).is_dir() and all(is_complete(f) for f in files):
        try:
            return _info_from_metadata(bag_dir, data, True)
        except (KeyError, TypeError, yaml.YAMLError) as err:
            raise BagError(f'{bag_dir / meta.FILE_NAME} is invalid: {err!r}') from None
    return scan_info(bag_dir, files)

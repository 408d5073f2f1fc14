"""Reading bags written by BagWriter or rosbag2 (MCAP): past damage, up to a cut end."""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Optional

from mcap.records import Channel, Message
from qref_ros.bag import metadata as meta
from qref_ros.bag.errors import BagError, shown
from qref_ros.bag.in_use import being_written
from qref_ros.bag.mcap_format import HEAD_BYTES, HEADER_PROBE_BYTES, MAGIC
from qref_ros.bag.recovery.scan import ByteRange, Damage, FileScan, InvalidRecord, parse_body
import yaml

SQLITE_MAGIC = b'SQLite format 3\x00'
ROS1_MAGIC = b'#ROSBAG V2.0'
SQLITE_ADVICE = ('sqlite3 bags are not supported: convert it to MCAP with `ros2 bag convert` '
                 '(rosbag2_storage_mcap)')
ROS1_ADVICE = 'ROS 1 bags are not supported: convert with `rosbags-convert`'


def check_mcap_file(path: Path, listed: bool = False) -> None:
    """
    Raise BagError, naming the file and what it is, unless it is an MCAP file.

    A file metadata.yaml lists (``listed``) may have lost its first bytes: it is refused
    only when it is empty, tiny, or another bag format.
    """
    try:
        with open(path, 'rb') as stream:
            head = stream.read(HEADER_PROBE_BYTES)
    except OSError as err:
        raise BagError(f'cannot read {shown(path)}: {err.strerror}') from None
    if head.startswith(SQLITE_MAGIC):
        raise BagError(f'{shown(path)}: {SQLITE_ADVICE}')
    if head.startswith(ROS1_MAGIC):
        raise BagError(f'{shown(path)}: {ROS1_ADVICE}')
    if not head:
        raise BagError(f'not an MCAP file: {shown(path)} is empty (0 bytes)')
    if len(head) <= len(MAGIC) + HEAD_BYTES and (listed or MAGIC.startswith(head[:8])):
        raise BagError(f'{shown(path)} holds only {len(head)} bytes, less than an MCAP '
                       'header: there is nothing to read')
    if head[:len(MAGIC)] != MAGIC and not listed and not _header_follows(head):
        raise BagError(f'not an MCAP file: {shown(path)} does not start with the MCAP magic '
                       f'({len(head)}{"+" if len(head) == HEADER_PROBE_BYTES else ""} bytes)')


def _header_follows(head: bytes) -> bool:
    """Tell whether an MCAP header record follows the (damaged) magic."""
    at = len(MAGIC)
    if len(head) < at + HEAD_BYTES or head[at] != 1:
        return False
    end = at + HEAD_BYTES + int.from_bytes(head[at + 1:at + HEAD_BYTES], 'little')
    try:
        parse_body(head, 1, at + HEAD_BYTES, end)
    except InvalidRecord:
        return False
    return end <= len(head)


@dataclass(frozen=True)
class BagFiles:
    """A bag directory, its MCAP files, its metadata.yaml (None if missing or unreadable)."""

    bag_dir: Path
    files: list[Path]
    metadata: Optional[dict[str, Any]]
    metadata_problem: str = ''


def bag_files(path: str | os.PathLike[str]) -> BagFiles:
    """
    Find the MCAP files of a bag directory (or a single .mcap file) and check they are MCAP.

    An unreadable metadata.yaml is reported in ``metadata_problem`` when the directory's
    .mcap files can be read without it; raises BagError naming the path otherwise.
    """
    path = Path(path)
    if path.is_file():
        check_mcap_file(path)
        return BagFiles(path.parent, [path], None)
    if not path.exists():
        raise BagError(f'no bag at {shown(path)}: it does not exist')
    if not path.is_dir():
        raise BagError(f'no bag at {shown(path)}: it is neither a file nor a directory')
    try:
        data = meta.read_metadata(path)
        problem = ''
    except BagError as err:
        data, problem = None, str(err)
    if data is not None:
        files = _listed(path, data)
    else:
        files = sorted(p for p in path.glob('*.mcap') if p.is_file())
        if not files:
            raise BagError(problem or _not_a_bag(path))
    for file in files:
        check_mcap_file(file, listed=data is not None)
    return BagFiles(path, files, data, problem)


def _listed(path: Path, data: dict[str, Any]) -> list[Path]:
    if data.get('storage_identifier') == 'sqlite3':
        raise BagError(f'bag {shown(path)}: {SQLITE_ADVICE}')
    names = meta.listed_files(data, path)
    if not names:
        raise BagError(f'bag {shown(path)}: its metadata.yaml lists no files')
    files = [path / name for name in names]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise BagError(f'bag {shown(path)}: metadata.yaml lists {", ".join(names)}, but '
                       f'{", ".join(missing)} is missing')
    return files


def _not_a_bag(path: Path) -> str:
    if any(path.glob('*.db3')):
        return f'bag {shown(path)} holds .db3 files: {SQLITE_ADVICE}'
    if any(path.glob('*.bag')):
        return f'bag {shown(path)} holds .bag files: {ROS1_ADVICE}'
    return f'no bag at {shown(path)}: it holds neither a metadata.yaml nor an .mcap file'


def mcap_files(path: str | os.PathLike[str]) -> tuple[Path, list[Path]]:
    """Return (bag directory, its MCAP files) for a bag directory or a single .mcap file."""
    found = bag_files(path)
    return found.bag_dir, found.files


def _msgtype(scan: FileScan, channel: Channel) -> str:
    schema = scan.state.schemas.get(channel.schema_id)
    return schema.name if schema else ''


def iter_messages(path: str | os.PathLike[str], topics: Iterable[str] | None = None
                  ) -> Iterator[tuple[str, str, int, bytes]]:
    """
    Yield (topic, msgtype, log_time_ns, cdr_bytes) of every readable message in file order.

    Damaged chunks are skipped and reading goes on after them; a cut file ends early.
    ``read_bag_info`` says what was skipped. Raises BagError when the path is not an MCAP bag.
    """
    wanted = None if topics is None else set(topics)
    found = bag_files(path)
    for file in found.files:
        yield from file_messages(file, found.metadata, wanted)


def file_messages(file: Path, metadata: Optional[dict[str, Any]], wanted: Optional[set]
                  ) -> Iterator[tuple[str, str, int, bytes]]:
    """iter_messages of one file of a bag whose metadata.yaml (or None) is ``metadata``."""
    for topic, msgtype, log_ns, _, data in file_records(file, metadata, wanted):
        yield topic, msgtype, log_ns, data


def iter_records(path: str | os.PathLike[str], topics: Iterable[str] | None = None
                 ) -> Iterator[tuple[str, str, int, int, bytes]]:
    """Yield what ``iter_messages`` yields with each message's publish time after its log time."""
    wanted = None if topics is None else set(topics)
    found = bag_files(path)
    for file in found.files:
        yield from file_records(file, found.metadata, wanted)


def file_records(file: Path, metadata: Optional[dict[str, Any]], wanted: Optional[set]
                 ) -> Iterator[tuple[str, str, int, int, bytes]]:
    """``file_messages`` with each message's publish time after its log time."""
    scan = FileScan(file, meta.known_topics(metadata))
    for channel, message in scan.messages():
        if wanted is None or channel.topic in wanted:
            yield (channel.topic, _msgtype(scan, channel), message.log_time,
                   message.publish_time, message.data)


@dataclass
class TopicInfo:
    """One topic of a bag."""

    name: str
    msgtype: str
    message_count: int
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_hash: str = ''


@dataclass(frozen=True)
class FileLoss:
    """What one damaged or cut MCAP file lost, and how that is known."""

    messages: Optional[int]
    """Messages lost; None when nothing tells how many."""
    chunks: int
    chunks_exact: bool
    """False: ``chunks`` counts only the lost chunks the scan recognised (at least this)."""
    counted_by: str
    """What gave the expected count: 'the summary', 'metadata.yaml', 'the message indexes'
    or 'the scan' (nothing unreadable but the incomplete tail of a cut file); when
    ``messages`` is None, why it is unknown."""
    ranges: list[ByteRange]
    """Data-section byte ranges dropped: unreadable ranges (a damaged header or index drops
    bytes but no messages), and a cut tail when ``counted_by`` shows it held messages."""
    cut_at: Optional[int] = None
    """Where a file without a footer ends, when messages are lost after that point."""


@dataclass
class BagInfo:
    """
    Summary of a bag: topics, counts, time span; ``complete`` is False for a cut or damaged file.

    The loss fields say what could not be read: unreadable byte ranges per file, the
    messages and chunks lost (``messages_lost`` None: unknown), and the incomplete last
    record of a cut file, which its writer never finished and which is not counted as lost
    unless metadata.yaml says it held messages.
    """

    path: Path
    topics: dict[str, TopicInfo]
    message_count: int
    start_ns: int
    duration_ns: int
    files: list[str]
    complete: bool
    problems: list[str] = field(default_factory=list)
    damaged: bool = False
    """Some byte range of a file is unreadable (data, summary or trailing bytes)."""
    lost_ranges: dict[str, list[ByteRange]] = field(default_factory=dict)
    messages_lost: Optional[int] = 0
    chunks_lost: int = 0
    chunks_lost_exact: bool = True
    incomplete_tail: dict[str, ByteRange] = field(default_factory=dict)
    cut_at: dict[str, int] = field(default_factory=dict)
    """Where a cut file ends, when messages are lost after that point."""
    being_written: bool = False
    """A live recorder still writes a file (bag.in_use): it is cut only for now."""

    @property
    def end_ns(self) -> int:
        """Log time of the last message."""
        return self.start_ns + self.duration_ns

    @property
    def state(self) -> str:
        """Return one of 'complete', 'damaged', 'being written' or 'cut'."""
        return 'complete' if self.complete else 'damaged' if self.damaged else \
            'being written' if self.being_written else 'cut'

    @property
    def data_lost(self) -> bool:
        """Messages or chunks are lost, or may be (their number is unknown)."""
        return self.messages_lost is None or self.messages_lost > 0 or self.chunks_lost > 0


def assess_loss(scan: FileScan, recovered: Mapping[int, int], orphans: int,
                listed: Optional[int]) -> FileLoss:
    """
    Return what a scanned file lost and how that is known.

    Messages expected (from the summary, else metadata.yaml's count ``listed``, else the
    message indexes after lost chunks) minus ``recovered`` (messages read, per channel id);
    the ``orphans`` (read, but on a channel whose definition was lost) count as lost.
    """
    st = scan.state
    data = [d for d in st.damage if d.section == 'data']
    ranges = [d.where for d in data]
    got = sum(recovered.values())
    seen_lost = sum(d.chunk for d in data)
    stats = st.summary.statistics if st.summary else None
    if any(d.uncounted for d in data):
        return FileLoss(None, seen_lost, False, 'no count covers records after the end of '
                        'the MCAP', ranges)
    if st.summary is not None and stats is not None:
        expected = {c.chunk_start_offset for c in st.summary.chunk_indexes}
        chunks = len(expected - set(st.chunk_offsets)) if expected else seen_lost
        return FileLoss(max(0, stats.message_count - got), chunks, bool(expected),
                        'the summary', ranges)
    tail = [st.tail.where] if st.tail is not None and st.tail.section == 'data' else []
    if listed is not None and listed > 0 and listed >= got:
        lost = listed - got
        cut = scan.size if lost and not st.closed else None
        return FileLoss(lost, seen_lost + (1 if lost and tail else 0), False, 'metadata.yaml',
                        ranges + (tail if lost else []), cut)
    if not data:
        return FileLoss(orphans, 0, True, 'the scan', ranges)
    if all(d.whole_chunk and d.indexed_messages for d in data):
        lost = orphans + sum(sum(d.indexed_messages.values()) for d in data  # type: ignore
                             )
        return FileLoss(lost, len(data), True, 'the message indexes', ranges)
    return FileLoss(None, seen_lost, False, 'no summary, metadata.yaml count or message '
                    'index tells how many', ranges)


def damage_problems(name: str, scan: FileScan) -> list[str]:
    """One sentence per unreadable range and for the incomplete tail of ``name``."""
    lines = []
    for damage in scan.state.damage:
        lines.append(f'{name}: bytes {damage.where} unreadable ({damage.reason})'
                     + _section_note(damage))
    tail = scan.state.tail
    if tail is not None:
        lines.append(f'{name} is cut: bytes {tail.where} are an incomplete record (its writer '
                     'stopped before finishing it)')
    if scan.state.summary_problem and \
            not any(d.section == 'summary' for d in scan.state.damage):
        lines.append(f'{name}: {scan.state.summary_problem} (bag-repair rebuilds it)')
    return lines


def _section_note(damage: Damage) -> str:
    return ', in the summary section, which bag-repair rebuilds' \
        if damage.section == 'summary' else ''


def loss_sentence(loss: FileLoss) -> str:
    """Put the loss of one file in words: chunks and messages, and how that is known."""
    plural = '' if loss.chunks == 1 else 's'
    chunks = f'{loss.chunks} chunk{plural}' if loss.chunks_exact else \
        f'at least {loss.chunks} chunk{plural}' if loss.chunks else 'an unknown number of chunks'
    if loss.messages is None:
        return f'{chunks} and an unknown number of messages lost ({loss.counted_by})'
    return f'{chunks} and {loss.messages} message{"" if loss.messages == 1 else "s"} lost ' \
           f'(counted by {loss.counted_by})'


def _info_from_metadata(bag_dir: Path, data: dict[str, Any], complete: bool) -> BagInfo:
    topics = {t.name: TopicInfo(t.name, t.msgtype, int(t.message_count or 0),
                                t.offered_qos_profiles, t.type_hash)
              for t in meta.listed_topics(data, bag_dir)}
    try:
        return BagInfo(bag_dir, topics, data['message_count'],
                       data['starting_time']['nanoseconds_since_epoch'],
                       data['duration']['nanoseconds'], list(data['relative_file_paths']),
                       complete)
    except KeyError as err:
        raise BagError(f'{bag_dir / meta.FILE_NAME} is not a valid rosbag2 metadata.yaml: '
                       f'it lacks {err.args[0]}') from None
    except (TypeError, AttributeError, yaml.YAMLError):
        raise BagError(f'{bag_dir / meta.FILE_NAME} is not a valid rosbag2 metadata.yaml: '
                       'a field has the wrong type') from None


def _topic_info(scan: FileScan, channel: Channel) -> TopicInfo:
    try:
        qos = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '')) or []
    except yaml.YAMLError:
        qos = []
    return TopicInfo(channel.topic, _msgtype(scan, channel), 0,
                     qos if isinstance(qos, list) else [],
                     channel.metadata.get('topic_type_hash', ''))


@dataclass
class _Tally:
    """Messages read from a bag's files: per topic, per channel of one file, time span."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    t_min: int = 2**64
    t_max: int = -1

    def add_file(self, scan: FileScan) -> tuple[dict[int, int], int]:
        """Read every message of the file; return (messages per channel id, orphans)."""
        per_channel: dict[int, int] = {}
        orphans = 0
        for record in scan.records():
            if not isinstance(record, Message):
                continue
            channel = scan.state.channels.get(record.channel_id)
            if channel is None:
                orphans += 1
                continue
            per_channel[channel.id] = per_channel.get(channel.id, 0) + 1
            self.t_min = min(self.t_min, record.log_time)
            self.t_max = max(self.t_max, record.log_time)
        for channel in scan.state.channels.values():
            info = self.topics.setdefault(channel.topic, _topic_info(scan, channel))
            info.message_count += per_channel.get(channel.id, 0)
        return per_channel, orphans


def scan_info(found: BagFiles, problems: list[str]) -> BagInfo:
    """Build a BagInfo by reading every readable message of the files."""
    tally = _Tally()
    info = BagInfo(found.bag_dir, tally.topics, 0, 0, 0, [f.name for f in found.files], True,
                   problems)
    known = meta.known_topics(found.metadata)
    for file in found.files:
        scan = FileScan(file, known)
        per_channel, orphans = tally.add_file(scan)
        listed = meta.file_message_count(found.metadata, file.name) if found.metadata else None
        loss = assess_loss(scan, per_channel, orphans, listed)
        _merge(info, file.name, scan, loss)
    count = sum(t.message_count for t in tally.topics.values())
    info.message_count = count
    info.start_ns = tally.t_min if count else 0
    info.duration_ns = tally.t_max - tally.t_min if count else 0
    return info


def _merge(info: BagInfo, name: str, scan: FileScan, loss: FileLoss) -> None:
    """Add one file's damage and loss to the bag's info."""
    st = scan.state
    info.complete = info.complete and scan.intact
    info.damaged = info.damaged or bool(st.damage) or bool(st.summary_problem) or (
        st.closed and st.summary is None)
    info.problems.extend(damage_problems(name, scan))
    if st.closed and st.summary is None and not st.summary_problem:
        info.problems.append(f'{name} has no summary section (bag-repair adds one)')
    if loss.ranges:
        info.lost_ranges[name] = list(loss.ranges)
    if st.tail is not None:
        info.incomplete_tail[name] = st.tail.where
    if loss.cut_at is not None:
        info.cut_at[name] = loss.cut_at
    lost = loss.messages
    info.messages_lost = None if lost is None or info.messages_lost is None \
        else info.messages_lost + lost
    info.chunks_lost += loss.chunks
    info.chunks_lost_exact = info.chunks_lost_exact and loss.chunks_exact
    if lost is None or lost or loss.chunks:
        info.problems.append(f'{name}: {loss_sentence(loss)}')


def read_bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """
    Summarise a bag: from metadata.yaml when its files are intact, else by reading them.

    Every file is checked first (each chunk by its CRC or content); the problems of a
    damaged or cut file are listed in ``problems`` and the loss fields.
    """
    found = bag_files(path)
    problems = [found.metadata_problem] if found.metadata_problem else []
    scans = [FileScan(f, meta.known_topics(found.metadata)).check() for f in found.files]
    data = found.metadata
    if data is not None and Path(path).is_dir() and all(s.intact for s in scans):
        total = sum(s.state.summary.statistics.message_count  # type: ignore[union-attr]
                    for s in scans if s.state.summary.statistics)  # type: ignore[union-attr]
        if data.get('message_count') == total:
            return _info_from_metadata(found.bag_dir, data, True)
        problems.append(f'{found.bag_dir / meta.FILE_NAME} lists {data.get("message_count")} '
                        f'messages, the MCAP files hold {total}')
    info = scan_info(found, problems)
    live = [f.name for f in found.files if being_written(f)]
    if live:
        info.being_written = True
        info.problems.insert(0, f'{live[0]} is being written by a running recorder: what is '
                             'read is what it has written so far')
    return info

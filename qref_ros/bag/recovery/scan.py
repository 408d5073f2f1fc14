"""
Record-by-record scan of one MCAP file that skips damage and resynchronises after it.

A record is opcode (u8) + length (u64) + body. Every record is parsed strictly (the body must
be consumed exactly); a chunk must also decompress to its stated size, match its
``uncompressed_crc`` when that is non-zero, and hold only Schema, Channel and Message records
that tile it exactly. A record that fails is skipped: when it is a chunk whose length lands on
a valid record, exactly that chunk is skipped; otherwise the scan searches forward for the
next offset where a record validates (a chunk by its content, anything else also by the
record that follows it), so every intact chunk before and after the damage is kept.
In a chunked file the search never stops on Schema, Channel or Message records, which also
occur inside chunks: a damaged chunk's inner records are not taken for top-level ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import mmap
import os
from pathlib import Path
import re
import struct
from typing import Any, Callable, Iterator, Optional, Union
import zlib

import lz4.frame
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd,
                          Footer, Header, McapRecord, Message, MessageIndex, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from qref_ros.bag.mcap_format import (CHUNK_FIXED_BYTES, CHUNK_NAME_AT, FOOTER_BODY_BYTES,
                                      FOOTER_RECORD_BYTES, HEAD_BYTES, MAGIC, MAX_CHUNK_BYTES,
                                      MESSAGE_FIXED_BYTES)
import zstandard

CHUNK_INNER = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)
SUMMARY_ONLY = (Opcode.CHUNK_INDEX, Opcode.STATISTICS, Opcode.SUMMARY_OFFSET,
                Opcode.METADATA_INDEX, Opcode.ATTACHMENT_INDEX)
READERS: dict[int, Callable[[ReadDataStream], McapRecord]] = {
    Opcode.ATTACHMENT: Attachment.read, Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read, Opcode.CHUNK_INDEX: ChunkIndex.read,
    Opcode.DATA_END: DataEnd.read, Opcode.FOOTER: Footer.read, Opcode.HEADER: Header.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read, Opcode.METADATA: Metadata.read,
    Opcode.METADATA_INDEX: MetadataIndex.read, Opcode.SCHEMA: Schema.read,
    Opcode.STATISTICS: Statistics.read, Opcode.SUMMARY_OFFSET: SummaryOffset.read,
}
KNOWN_OPCODES = frozenset(READERS) | {Opcode.MESSAGE}
# Resync candidates: an opcode, then a length below 4 GiB (its 4 high bytes zero).
_LENGTH = b'(?=[\\x00-\\xff]{4}\\x00\\x00\\x00\\x00)'
STRICT_CANDIDATES = re.compile(b'[\\x02\\x06-\\x0f]' + _LENGTH, re.DOTALL)
LOOSE_CANDIDATES = re.compile(b'[\\x02-\\x0f]' + _LENGTH, re.DOTALL)
_MESSAGE_HEAD = struct.Struct('<HIQQ')
_INDEX_HEAD = struct.Struct('<HI')
"""A MessageIndex body's channel id and the byte length of its (log time, offset) entries."""
_INDEX_ENTRY = struct.Struct('<QQ')
RELEASE_BYTES = 64 << 20
"""Bytes of the mapped file a scan keeps in memory before releasing what lies behind it."""
_RECORD_HEAD = struct.Struct('<BQ')


class InvalidRecord(ValueError):
    """A record does not parse, or its content fails a check."""


@dataclass(frozen=True)
class ByteRange:
    """Bytes ``start`` up to (not including) ``end`` of a file."""

    start: int
    end: int

    def __str__(self) -> str:
        return f'{self.start}-{self.end}'

    @property
    def size(self) -> int:
        """Return the number of bytes in the range."""
        return self.end - self.start


@dataclass
class Damage:
    """An unreadable range of a file and what it held, as far as the scan can tell."""

    where: ByteRange
    reason: str
    section: str
    """'data' (chunks, messages), 'summary' (indexes, rebuilt on repair) or 'trailing'
    (bytes after the MCAP's closing magic)."""
    chunk: bool = False
    """The range begins with a record that claims to be a chunk."""
    whole_chunk: bool = False
    """The range is exactly one chunk record (its length led to a valid record)."""
    indexed_messages: Optional[dict[int, int]] = None
    """Messages per channel that the MessageIndex records right after a whole lost chunk
    list (never set for a range that may span more than one chunk)."""
    uncounted: bool = False
    """The range holds records no count of the file covers (a second stream appended)."""


@dataclass
class Summary:
    """The records of an intact summary section (its CRC, when set, checked)."""

    start: int
    statistics: Optional[Statistics]
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    chunk_indexes: list[ChunkIndex]
    metadata_indexes: list[MetadataIndex]
    attachment_indexes: list[AttachmentIndex]


@dataclass(frozen=True)
class ChunkRef:
    """A valid chunk: where it is and its decompressed records."""

    offset: int
    chunk: Chunk
    records: bytes


TopRecord = Union[Schema, Channel, Message, Metadata, Attachment, ChunkRef]


class _Body:
    """Exact reads from bytes [start, end) of a buffer: a short read is an InvalidRecord."""

    def __init__(self, buffer: Any, start: int, end: int) -> None:
        self._buffer = buffer
        self._pos = start
        self._end = end

    def read(self, size: int) -> bytes:
        stop = self._pos + size
        if size < 0 or stop > self._end:
            raise InvalidRecord('a field runs past the end of its record')
        data = self._buffer[self._pos:stop]
        self._pos = stop
        return data

    @property
    def left(self) -> int:
        return self._end - self._pos


def parse_body(buffer: Any, opcode: int, start: int, end: int) -> McapRecord:
    """Parse the body [start, end) of a record; raise InvalidRecord unless consumed exactly."""
    if opcode == Opcode.MESSAGE:
        if end - start < MESSAGE_FIXED_BYTES:
            raise InvalidRecord('message record too short')
        channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(buffer, start)
        return Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                       publish_time=publish_time, data=buffer[start + MESSAGE_FIXED_BYTES:end])
    if opcode == Opcode.MESSAGE_INDEX:  # one per channel and chunk: parsed in C, not per entry
        if end - start < _INDEX_HEAD.size:
            raise InvalidRecord('message index record too short')
        channel_id, entries_bytes = _INDEX_HEAD.unpack_from(buffer, start)
        if start + _INDEX_HEAD.size + entries_bytes != end or entries_bytes % _INDEX_ENTRY.size:
            raise InvalidRecord('message index record longer than its fields')
        return MessageIndex(channel_id, list(_INDEX_ENTRY.iter_unpack(
            memoryview(buffer)[start + _INDEX_HEAD.size:end])))
    reader = READERS.get(opcode)
    if reader is None:
        raise InvalidRecord(f'unknown record type 0x{opcode:02x}')
    if opcode == Opcode.CHUNK:
        _check_chunk_fields(buffer, start, end)
    body = _Body(buffer, start, end)
    try:
        record = reader(ReadDataStream(body))  # type: ignore[arg-type]
    except (McapError, ValueError, struct.error) as err:  # UnicodeDecodeError included
        raise InvalidRecord(f'unreadable {Opcode(opcode).name.lower()} record') from err
    if body.left:
        raise InvalidRecord(f'{Opcode(opcode).name.lower()} record longer than its fields')
    return record


def _check_chunk_fields(buffer: Any, start: int, end: int) -> None:
    """Check a chunk's fixed fields add up to its length before its data is copied."""
    if end - start < CHUNK_FIXED_BYTES:
        raise InvalidRecord('chunk record too short')
    (name_bytes,) = struct.unpack_from('<I', buffer, start + CHUNK_NAME_AT)
    data_at = start + CHUNK_NAME_AT + 4 + name_bytes
    if name_bytes > 8 or data_at + 8 > end:
        raise InvalidRecord('chunk compression field is damaged')
    (data_bytes,) = struct.unpack_from('<Q', buffer, data_at)
    if data_at + 8 + data_bytes != end:
        raise InvalidRecord('chunk length does not match its data length')


def _decompress(chunk: Chunk) -> bytes:
    """Return the chunk's records, decompressed and checked; raise InvalidRecord if they fail."""
    size = chunk.uncompressed_size
    if size > MAX_CHUNK_BYTES:
        raise InvalidRecord('chunk claims an absurd uncompressed size')
    try:
        if chunk.compression == '':
            data = chunk.data
        elif chunk.compression == 'zstd':
            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=size)
        elif chunk.compression == 'lz4':
            data = lz4.frame.decompress(chunk.data)
        else:
            raise InvalidRecord(f'chunk compression {chunk.compression!r} is unknown')
    except InvalidRecord:
        raise
    except Exception as err:  # the codecs raise their own types on garbage
        raise InvalidRecord('chunk does not decompress') from err
    if len(data) != size:
        raise InvalidRecord('chunk decompresses to the wrong size')
    if chunk.uncompressed_crc:
        if zlib.crc32(data) != chunk.uncompressed_crc:
            raise InvalidRecord('chunk fails its CRC')
    else:  # no CRC to hold the records to what was written: check them one by one
        _check_tiling(data)
    return data


def _check_tiling(data: bytes) -> None:
    """Raise InvalidRecord unless ``data`` is whole Schema/Channel/Message records, end to end."""
    pos, size = 0, len(data)
    while pos < size:
        if size - pos < HEAD_BYTES:
            raise InvalidRecord('chunk ends inside a record')
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        end = pos + HEAD_BYTES + length
        if opcode not in CHUNK_INNER or end > size:
            raise InvalidRecord('chunk holds a record it cannot hold')
        if opcode != Opcode.MESSAGE:
            parse_body(data, opcode, pos + HEAD_BYTES, end)
        elif length < MESSAGE_FIXED_BYTES:
            raise InvalidRecord('message record too short')
        pos = end


def chunk_records(data: bytes) -> Iterator[Union[Schema, Channel, Message]]:
    """Yield the records of a chunk's data already checked by the scan."""
    pos, size = 0, len(data)
    while pos < size:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        end = pos + HEAD_BYTES + length
        yield parse_body(data, opcode, pos + HEAD_BYTES, end)  # type: ignore[misc]
        pos = end


def read_summary(buffer: Any, footer_at: int) -> tuple[Optional[Summary], str]:
    """
    Return (the summary before the footer record at ``footer_at``, '') or (None, why not).

    An empty reason with None means the file says it has no summary.
    """
    try:
        footer = parse_body(buffer, Opcode.FOOTER, footer_at + HEAD_BYTES,
                            footer_at + FOOTER_RECORD_BYTES)
    except InvalidRecord:
        return None, 'its footer is unreadable'
    assert isinstance(footer, Footer)
    start = footer.summary_start
    if start == 0:
        return None, ''
    if not len(MAGIC) < start <= footer_at:
        return None, 'its footer points outside the file'
    covered = buffer[start:footer_at + HEAD_BYTES + 16]
    if footer.summary_crc and zlib.crc32(covered) != footer.summary_crc:
        return None, 'its summary section fails its CRC'
    summary = Summary(start, None, {}, {}, [], [], [])
    pos = start
    try:
        while pos < footer_at:
            if footer_at - pos < HEAD_BYTES:
                raise InvalidRecord('summary ends inside a record')
            opcode, length = _RECORD_HEAD.unpack_from(buffer, pos)
            end = pos + HEAD_BYTES + length
            if end > footer_at:
                raise InvalidRecord('summary record runs past the footer')
            _add_to_summary(summary, parse_body(buffer, opcode, pos + HEAD_BYTES, end))
            pos = end
    except InvalidRecord:
        return None, 'its summary section is unreadable'
    return summary, ''


def _add_to_summary(summary: Summary, record: McapRecord) -> None:
    if isinstance(record, Schema):
        summary.schemas[record.id] = record
    elif isinstance(record, Channel):
        summary.channels[record.id] = record
    elif isinstance(record, Statistics):
        summary.statistics = record
    elif isinstance(record, ChunkIndex):
        summary.chunk_indexes.append(record)
    elif isinstance(record, MetadataIndex):
        summary.metadata_indexes.append(record)
    elif isinstance(record, AttachmentIndex):
        summary.attachment_indexes.append(record)


@dataclass
class _Found:
    """A record that validated at ``offset`` and ends at ``end``."""

    offset: int
    opcode: int
    end: int
    record: McapRecord
    data: bytes = b''
    """A chunk's decompressed records."""


@dataclass
class ScanState:
    """What a scan has found so far (and, once it has run, in all)."""

    header: Optional[Header] = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    damage: list[Damage] = field(default_factory=list)
    tail: Optional[Damage] = None
    """An incomplete record at the end of a file without a footer: its writer stopped."""
    closed: bool = False
    """The footer and the closing magic were found."""
    summary: Optional[Summary] = None
    summary_problem: str = ''
    chunk_offsets: list[int] = field(default_factory=list)
    """Offsets of the chunks that validated."""
    metadata_offsets: list[int] = field(default_factory=list)
    attachment_offsets: list[int] = field(default_factory=list)


class FileScan:
    """
    One pass over an MCAP file; ``records()`` yields its valid data-section records.

    After the pass, ``state`` holds the damage found, the incomplete tail of a cut file, the
    summary (when intact) and the schemas and channels seen (the summary's first).
    ``known_topics``, when given, are the only topics a Channel record recovered from a
    damaged range may name.
    """

    def __init__(self, path: Path, known_topics: Optional[set[str]] = None) -> None:
        self.path = path
        self.known_topics = known_topics
        self.state = ScanState()
        self._mm: Any = b''
        self._size = 0
        self._chunked = False
        self._section = 'data'
        self._summary_hint = 0
        self._after_lost_chunk: Optional[Damage] = None

    @property
    def size(self) -> int:
        """Return the file's size in bytes, as the last pass found it."""
        return self._size

    @property
    def intact(self) -> bool:
        """Tell whether the file is whole: closed, undamaged, with a readable summary."""
        st = self.state
        return (st.closed and not st.damage and st.tail is None and st.summary is not None
                and st.header is not None)

    def check(self) -> FileScan:
        """Run the pass without looking inside chunks; return self."""
        for _ in self.records(inner=False):
            pass
        return self

    def records(self, inner: bool = True) -> Iterator[TopRecord]:
        """
        Yield Schema, Channel, Message, Metadata and Attachment records in file order.

        With ``inner`` false a valid chunk is yielded as one ChunkRef instead of its records.
        """
        self.state = ScanState()
        with open(self.path, 'rb') as stream:
            self._size = os.fstat(stream.fileno()).st_size
            if self._size <= len(MAGIC):
                return
            with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                self._mm = mm
                try:
                    yield from self._pass(inner)
                finally:
                    self._mm = b''

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """Yield (channel, message) for every readable message whose channel is known."""
        for record in self.records():
            if isinstance(record, Message):
                channel = self.state.channels.get(record.channel_id)
                if channel is not None:
                    yield channel, record

    def _pass(self, inner: bool) -> Iterator[TopRecord]:
        self._start()
        pos = self._header()
        released = 0
        while pos is not None and pos < self._size:
            found = self._read_at(pos)
            if found is None:
                pos = self._skip_damage(pos)
                continue
            pos = found.end
            if pos - released > RELEASE_BYTES:
                released = self._release(pos)
            yield from self._take(found, inner)
            if found.opcode == Opcode.FOOTER:
                self._close(found)
                return

    def _release(self, pos: int) -> int:
        """
        Drop the mapped pages before ``pos`` from this process (they stay in the page cache).

        Everything taken from the mapping is a copy, so the pages behind the scan are not
        needed again: memory stays bounded by RELEASE_BYTES, not by the file's size.
        """
        end = pos - pos % mmap.PAGESIZE
        if end > 0 and hasattr(self._mm, 'madvise'):
            self._mm.madvise(mmap.MADV_DONTNEED, 0, end)
        return end

    def _start(self) -> None:
        """Read the summary through the footer at the end, when there is one."""
        st, mm, size = self.state, self._mm, self._size
        self._chunked = False
        self._section = 'data'
        self._summary_hint = size
        self._after_lost_chunk = None
        at = size - len(MAGIC) - FOOTER_RECORD_BYTES
        if at > len(MAGIC) and mm[size - len(MAGIC):] == MAGIC and \
                _RECORD_HEAD.unpack_from(mm, at) == (Opcode.FOOTER, FOOTER_BODY_BYTES):
            st.summary, st.summary_problem = read_summary(mm, at)
        if st.summary is not None:
            self._adopt_summary(st.summary)

    def _adopt_summary(self, summary: Summary) -> None:
        st = self.state
        st.schemas.update(summary.schemas)
        st.channels.update(summary.channels)
        self._summary_hint = summary.start
        stats = summary.statistics
        self._chunked = bool(summary.chunk_indexes) or bool(stats and stats.chunk_count)

    def _header(self) -> Optional[int]:
        """Offset after the header; damage recorded when the magic or header is broken."""
        mm, st = self._mm, self.state
        if mm[:len(MAGIC)] != MAGIC:
            self._damage(0, len(MAGIC), 'the MCAP magic at the start is damaged')
        found = self._read_at(len(MAGIC))
        if found is not None and isinstance(found.record, Header):
            st.header = found.record
            return found.end
        return self._skip_damage(len(MAGIC), 'the MCAP header is unreadable')

    def _read_at(self, pos: int, after_chunk: bool = False) -> Optional[_Found]:
        """
        Return the record at ``pos`` when it parses (a chunk also by content), else None.

        ``after_chunk``: the record would follow a chunk of a chunked file, so it cannot be
        one of the records chunks hold.
        """
        mm, size = self._mm, self._size
        if size - pos < HEAD_BYTES:
            return None
        opcode, length = _RECORD_HEAD.unpack_from(mm, pos)
        end = pos + HEAD_BYTES + length
        if opcode not in KNOWN_OPCODES or end > size:
            return None
        if (opcode == Opcode.HEADER and pos != len(MAGIC)) or \
                (opcode == Opcode.FOOTER and not self._footer_fits(end)) or \
                (after_chunk and opcode in CHUNK_INNER):
            return None
        try:
            record = parse_body(mm, opcode, pos + HEAD_BYTES, end)
            data = _decompress(record) if isinstance(record, Chunk) else b''
            if isinstance(record, Attachment):
                _check_attachment(mm, pos, end)
        except InvalidRecord:
            return None
        return _Found(pos, opcode, end, record, data)

    def _footer_fits(self, end: int) -> bool:
        """Tell whether a footer ending at ``end`` is followed by the closing magic's place."""
        return end == self._size - len(MAGIC) or self._mm[end:end + len(MAGIC)] == MAGIC

    def _take(self, found: _Found, inner: bool) -> Iterator[TopRecord]:
        """Note what a valid record tells; yield it if it is data."""
        st, record = self.state, found.record
        if found.opcode in SUMMARY_ONLY or found.offset >= self._summary_hint:
            self._section = 'summary'
        lost, self._after_lost_chunk = self._after_lost_chunk, None
        if isinstance(record, MessageIndex) and lost is not None:
            counts = lost.indexed_messages = lost.indexed_messages or {}
            counts[record.channel_id] = counts.get(record.channel_id, 0) + len(record.records)
            self._after_lost_chunk = lost
        if found.opcode == Opcode.DATA_END:
            self._section = 'summary'
        if self._section != 'data':
            return
        if isinstance(record, Chunk):
            self._chunked = True
            st.chunk_offsets.append(found.offset)
            if not inner:
                yield ChunkRef(found.offset, record, found.data)
                return
            for item in chunk_records(found.data):
                self._note(item)
                yield item
        elif isinstance(record, (Schema, Channel, Message, Metadata, Attachment)):
            self._note(record)
            if isinstance(record, Metadata):
                st.metadata_offsets.append(found.offset)
            elif isinstance(record, Attachment):
                st.attachment_offsets.append(found.offset)
            yield record

    def _note(self, record: McapRecord) -> None:
        if isinstance(record, Schema):
            self.state.schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            self.state.channels.setdefault(record.id, record)

    def _close(self, found: _Found) -> None:
        """Note the footer: the summary it points to, and any bytes after the closing magic."""
        st = self.state
        st.closed = True
        end = found.end + len(MAGIC)
        if self._mm[found.end:end] != MAGIC:
            self._damage(found.end, min(end, self._size), 'the closing MCAP magic is damaged',
                         section='summary')
        if st.summary is None and not st.summary_problem:
            st.summary, st.summary_problem = read_summary(self._mm, found.offset)
        if end < self._size:
            self._trailing(end)

    def _trailing(self, start: int) -> None:
        """Bytes after the closing magic: junk, or records of a second stream (not counted)."""
        self._chunked = True
        self._summary_hint = self._size
        holds_records = self._resync(start) is not None
        damage = self._damage(start, self._size, 'bytes after the end of the MCAP hold MCAP '
                              'records (a second writer?)' if holds_records else
                              'bytes after the end of the MCAP (a second writer?)',
                              section='data' if holds_records else 'trailing')
        damage.uncounted = holds_records

    def _skip_damage(self, pos: int, reason: str = '') -> Optional[int]:
        """Record damage from ``pos`` to the next valid record; return that record's offset."""
        claims_chunk = self._mm[pos] == Opcode.CHUNK
        if claims_chunk:
            self._chunked = True
            landing = self._chunk_landing(pos)
            if landing is not None:
                self._lost(pos, landing, reason or self._why(pos), chunk=True, whole=True)
                return landing
        found = self._resync(pos + 1)
        if found is None and not self.state.closed and self._cut_at(pos):
            self.state.tail = Damage(ByteRange(pos, self._size),
                                     'the file ends inside this record: its writer stopped',
                                     self._section_at(pos))
            return None
        self._lost(pos, self._size if found is None else found, reason or self._why(pos),
                   chunk=claims_chunk)
        return found

    def _lost(self, start: int, end: int, reason: str, chunk: bool,
              whole: bool = False) -> None:
        damage = self._damage(start, end, reason, chunk=chunk)
        damage.whole_chunk = whole and damage.where == ByteRange(start, end)
        self._after_lost_chunk = damage if damage.whole_chunk else None
        if damage.section == 'data':
            self._harvest(start, end)

    def _harvest(self, start: int, end: int) -> None:
        """Adopt Schema and Channel records that parse inside a lost range (never messages)."""
        st = self.state
        for match in LOOSE_CANDIDATES.finditer(self._mm, start, end):
            pos = match.start()
            if self._mm[pos] not in (Opcode.SCHEMA, Opcode.CHANNEL):
                continue
            found = self._read_at(pos)
            if found is None or found.end > end or self._read_at(found.end) is None:
                continue
            record = found.record
            if isinstance(record, Schema) and record.id not in st.schemas:
                st.schemas[record.id] = record
            elif isinstance(record, Channel) and record.id not in st.channels and (
                    self.known_topics is None or record.topic in self.known_topics):
                st.channels[record.id] = record

    def _chunk_landing(self, pos: int) -> Optional[int]:
        """End of a damaged chunk whose length can be trusted: a valid record follows it."""
        if self._size - pos < HEAD_BYTES:
            return None
        _, length = _RECORD_HEAD.unpack_from(self._mm, pos)
        end = pos + HEAD_BYTES + length
        if end > self._size:
            return None
        if end == self._size or self._read_at(end, after_chunk=True) is not None:
            return end
        return end if self._cut_at(end) and self._mm[end] not in CHUNK_INNER else None

    def _why(self, pos: int) -> str:
        """Say why the record at ``pos`` is unreadable."""
        mm, size = self._mm, self._size
        if size - pos < HEAD_BYTES:
            return 'the file ends inside a record head'
        opcode, length = _RECORD_HEAD.unpack_from(mm, pos)
        if opcode not in KNOWN_OPCODES:
            return f'unknown record type 0x{opcode:02x}'
        name = Opcode(opcode).name.lower().replace('_', ' ')
        if pos + HEAD_BYTES + length > size:
            return f'{name} record length runs past the end of the file'
        try:
            record = parse_body(mm, opcode, pos + HEAD_BYTES, pos + HEAD_BYTES + length)
            if isinstance(record, Chunk):
                _decompress(record)
        except InvalidRecord as err:
            return str(err)
        return f'misplaced {name} record'

    def _cut_at(self, pos: int) -> bool:
        """Tell whether a record with a known opcode at ``pos`` is cut short by the file's end."""
        mm, size = self._mm, self._size
        if pos >= size or mm[pos] not in KNOWN_OPCODES:
            return False
        if size - pos < HEAD_BYTES:
            return True
        _, length = _RECORD_HEAD.unpack_from(mm, pos)
        return pos + HEAD_BYTES + length > size

    def _resync(self, start: int) -> Optional[int]:
        """Offset of the next record at or after ``start`` that validates, None if none."""
        pattern = STRICT_CANDIDATES if self._chunked else LOOSE_CANDIDATES
        for match in pattern.finditer(self._mm, start):
            if self._confirmed(match.start()):
                return match.start()
        return None

    def _confirmed(self, pos: int) -> bool:
        """Tell whether a record validates at ``pos``, and its successor unless it is a chunk."""
        found = self._read_at(pos)
        if found is None:
            return False
        if found.opcode in (Opcode.CHUNK, Opcode.FOOTER):
            return True
        if isinstance(found.record, Message) and \
                found.record.channel_id not in self.state.channels:
            return False
        following = self._read_at(found.end)
        if following is None:
            return found.end == self._size or self._cut_at(found.end)
        if found.opcode != Opcode.MESSAGE:
            return True
        return following.end == self._size or self._read_at(following.end) is not None

    def _section_at(self, pos: int) -> str:
        return 'summary' if self._section == 'summary' or pos >= self._summary_hint else 'data'

    def _damage(self, start: int, end: int, reason: str, chunk: bool = False,
                section: str = '') -> Damage:
        section = section or self._section_at(start)
        last = self.state.damage[-1] if self.state.damage else None
        if last is not None and last.where.end == start and last.section == section and \
                not chunk:
            last.where = ByteRange(last.where.start, end)
            last.whole_chunk = False
            last.indexed_messages = None
            return last
        damage = Damage(ByteRange(start, end), reason, section, chunk)
        self.state.damage.append(damage)
        return damage


def _check_attachment(buffer: Any, pos: int, end: int) -> None:
    """Check an attachment's CRC (its last 4 bytes, when set) over its record body."""
    (crc,) = struct.unpack_from('<I', buffer, end - 4)
    if crc and zlib.crc32(buffer[pos + HEAD_BYTES:end - 4]) != crc:
        raise InvalidRecord('attachment fails its CRC')

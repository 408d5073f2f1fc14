"""
McapFile: the MCAP records of one file, with messages packed here and the rest by ``mcap``.

The ``mcap`` library's Writer builds a Message object and writes it field by field: at
seven recorded messages per tact that is a large share of the consumers' time
(docs/performance.md, bag writer). Here a message is one ``struct`` pack appended to the
open chunk, and its
chunk's message indexes are packed in one go when the chunk completes. Everything written
once (header, schemas, channels, metadata, attachments, the summary and footer) goes
through ``mcap.records``. The layout is the library's own, record for record: for the same
calls both write the same bytes (test_bag_roundtrip checks it), so readers see no change.
"""
from __future__ import annotations

import struct
from typing import Dict, List, Optional, Protocol
import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd, Header,
                          Metadata, MetadataIndex, Schema, Statistics, SummaryOffset)
import numpy as np
from qref_ros.bag.mcap_format import COMPRESSIONS, FOOTER_BODY_BYTES, MAGIC, MESSAGE_FIXED_BYTES

_MESSAGE_HEAD = struct.Struct('<BQHIQQ')
_INDEX_HEAD = struct.Struct('<BQHI')
_CHUNK_HEAD = struct.Struct('<BQQQQI')
_FOOTER_HEAD = struct.Struct('<BQQQ')


class Sink(Protocol):
    """Where the bytes go: ``write`` all of them, ``tell`` the offset so far."""

    def write(self, data: bytes) -> int: ...

    def tell(self) -> int: ...


def _compress(data: bytes, compression: str) -> bytes:
    if compression == 'zstd':
        import zstandard
        return zstandard.compress(data)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.compress(data)
    return data


def _records(*records: object) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)  # type: ignore[attr-defined]
    return builder.end()


class McapFile:
    """
    Write an MCAP file: header, chunks of schemas, channels and messages, summary, footer.

    Messages collect in the open chunk until ``flush`` completes it (the caller decides
    when); schemas and channels go into the open chunk too, metadata and attachments straight
    to the sink. Times are integer ns; sequence numbers are 0.
    """

    def __init__(self, sink: Sink, compression: str = 'none') -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression {compression!r} is not one of '
                             f'{", ".join(COMPRESSIONS)}')
        self._sink = sink
        self._compression = '' if compression == 'none' else compression
        self._chunk = bytearray()
        self._index: Dict[int, List[int]] = {}
        """Per channel of the open chunk: log time and offset of each message, flattened."""
        self._schemas: Dict[int, Schema] = {}
        self._channels: Dict[int, Channel] = {}
        self._channel_counts: Dict[int, int] = {}
        self._chunk_indexes: List[ChunkIndex] = []
        self._metadata_indexes: List[MetadataIndex] = []
        self._attachment_indexes: List[AttachmentIndex] = []
        self._metadata_count = 0
        self._time_range: Optional[List[int]] = None

    def start(self, profile: str, library: str) -> None:
        """Write the magic and the Header record."""
        self._sink.write(MAGIC + _records(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a Schema record to the open chunk; return its id (1, 2, …)."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas[schema.id] = schema
        self._chunk += _records(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Dict[str, str]) -> int:
        """Add a Channel record to the open chunk; return its id (1, 2, …)."""
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=metadata)
        self._channels[channel.id] = channel
        self._chunk += _records(channel)
        return channel.id

    def add_message(self, channel_id: int, log_time_ns: int, data: bytes,
                    publish_time_ns: int) -> None:
        """Append a Message record to the open chunk (nothing reaches the sink yet)."""
        chunk = self._chunk
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index.append(log_time_ns)
        index.append(len(chunk))
        chunk += _MESSAGE_HEAD.pack(Opcode.MESSAGE, MESSAGE_FIXED_BYTES + len(data), channel_id,
                                    0, log_time_ns, publish_time_ns)
        chunk += data

    @property
    def pending(self) -> bool:
        """Whether the open chunk holds messages."""
        return bool(self._index)

    def flush(self) -> None:
        """Complete the open chunk, if it holds messages: Chunk and MessageIndex records."""
        if not self._index:
            return
        records = bytes(self._chunk)
        times = [min(index[0::2]) for index in self._index.values()]
        ends = [max(index[0::2]) for index in self._index.values()]
        start_ns, end_ns = min(times), max(ends)
        data = _compress(records, self._compression)
        compression = self._compression.encode()
        head = _CHUNK_HEAD.pack(Opcode.CHUNK, 8 * 3 + 4 + 4 + len(compression) + 8 + len(data),
                                start_ns, end_ns, len(records), zlib.crc32(records))
        chunk = b''.join((head, len(compression).to_bytes(4, 'little'), compression,
                          len(data).to_bytes(8, 'little'), data))
        chunk_at = self._sink.tell()
        indexes: List[bytes] = []
        offsets: Dict[int, int] = {}
        at = chunk_at + len(chunk)
        for channel_id, index in self._index.items():
            pairs = np.array(index, dtype='<u8').tobytes()
            offsets[channel_id] = at
            indexes.append(_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + len(pairs),
                                            channel_id, len(pairs)))
            indexes.append(pairs)
            at += _INDEX_HEAD.size + len(pairs)
            self._channel_counts[channel_id] = (self._channel_counts.get(channel_id, 0)
                                                + len(index) // 2)
        tail = b''.join(indexes)
        self._sink.write(chunk + tail)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start_ns, message_end_time=end_ns, chunk_start_offset=chunk_at,
            chunk_length=len(chunk), message_index_offsets=offsets,
            message_index_length=len(tail), compression=self._compression,
            compressed_size=len(data), uncompressed_size=len(records)))
        span = self._time_range
        self._time_range = [start_ns, end_ns] if span is None else [min(span[0], start_ns),
                                                                    max(span[1], end_ns)]
        self._chunk = bytearray()
        self._index = {}

    def add_metadata(self, name: str, data: Dict[str, str]) -> None:
        """Write a Metadata record now (before the open chunk)."""
        record = _records(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=self._sink.tell(),
                                                    length=len(record), name=name))
        self._metadata_count += 1
        self._sink.write(record)

    def add_attachment(self, create_time_ns: int, log_time_ns: int, name: str,
                       media_type: str, data: bytes) -> None:
        """Write an Attachment record now (before the open chunk)."""
        record = _records(Attachment(create_time=create_time_ns, log_time=log_time_ns,
                                     name=name, media_type=media_type, data=data))
        self._attachment_indexes.append(AttachmentIndex(
            offset=self._sink.tell(), length=len(record), create_time=create_time_ns,
            log_time=log_time_ns, data_size=len(data), name=name, media_type=media_type))
        self._sink.write(record)

    def finish(self) -> None:
        """Complete the open chunk; write DataEnd, the summary, its offsets, the footer."""
        self.flush()
        self._sink.write(_records(DataEnd(0)))
        summary_at = self._sink.tell()
        start_ns, end_ns = self._time_range or (0, 0)
        groups = [
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (Opcode.STATISTICS, [Statistics(
                message_count=sum(self._channel_counts.values()),
                schema_count=len(self._schemas), channel_count=len(self._channels),
                attachment_count=len(self._attachment_indexes),
                metadata_count=self._metadata_count, chunk_count=len(self._chunk_indexes),
                message_start_time=start_ns, message_end_time=end_ns,
                channel_message_counts=dict(self._channel_counts))]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        parts: List[bytes] = []
        offsets: List[SummaryOffset] = []
        at = summary_at
        for opcode, records in groups:
            group = _records(*records)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=at,
                                         group_length=len(group)))
            parts.append(group)
            at += len(group)
        offsets_at = at
        summary = b''.join(parts) + _records(*offsets)
        footer = _FOOTER_HEAD.pack(Opcode.FOOTER, FOOTER_BODY_BYTES, summary_at, offsets_at)
        crc = zlib.crc32(footer, zlib.crc32(summary))
        self._sink.write(summary + footer + crc.to_bytes(4, 'little') + MAGIC)

"""
The messages of a few topics of a bag, chunk by chunk, in memory that does not grow with it.

Every reader of a whole series (the drift summary of ``qref run``, ``qref hil`` and
``bag-info``) goes through ``topic_batches``. An MCAP file is read sequentially, one chunk at
a time: each chunk is decompressed and checked against its CRC, and the MessageIndex records
that follow it say where the wanted channels' messages are, so no other message is parsed.
That covers a closed file and one still being written or cut at its end (its unfinished last
chunk has no index yet and is not read, as bag.reader does not read it either). A file with
damage, without message indexes, or with anything unexpected is read by the scanner instead
(bag.reader.iter_messages: every readable record, past damage), in the same order.
"""
from __future__ import annotations

import os
from pathlib import Path
import struct
from typing import BinaryIO, Dict, Iterable, Iterator, List, Optional, Tuple
import zlib

import lz4.frame
from mcap.opcode import Opcode
from qref_ros.bag.mcap_format import HEAD_BYTES, MAGIC, MESSAGE_FIXED_BYTES
from qref_ros.bag.reader import bag_files, BagInfo, file_messages, read_bag_info
import zstandard

Batch = Tuple[str, List[int], List[bytes]]
"""(topic, log times in ns, CDR messages) of one chunk."""
_HEAD = struct.Struct('<BQ')
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_LOG_TIME_AT = 2 + 4
"""Offset of a message's log time in its body (after channel id and sequence)."""
SCANNER_BATCH = 4096
"""Messages per batch on the scanner's path."""


class _Unexpected(Exception):
    """The file is not what the sequential reader handles: let the scanner read it."""


def topic_batches(path: str | os.PathLike[str], topics: Iterable[str],
                  info: Optional[BagInfo] = None) -> Iterator[Batch]:
    """
    Yield the messages of ``topics`` (absolute names) chunk by chunk, in file order.

    The bag's files in their order. A file with damage ranges (bag.read_bag_info) is read by
    the scanner; so is the rest of a file whose layout the sequential reader does not
    follow, skipping what it already yielded (both yield in file order). ``info``: the
    bag's read_bag_info, when the caller has it.
    """
    wanted = set(topics)
    info = info if info is not None else read_bag_info(path)
    found = bag_files(path)
    for file in found.files:
        if info.lost_ranges.get(file.name):
            yield from _scanned(file, found.metadata, wanted, {})
            continue
        done: Dict[str, int] = {}
        try:
            for batch in _sequential(file, wanted):
                done[batch[0]] = done.get(batch[0], 0) + len(batch[2])
                yield batch
        except (_Unexpected, struct.error, UnicodeDecodeError):  # a record the CRC missed
            yield from _scanned(file, found.metadata, wanted, done)


def _scanned(file: Path, metadata: Optional[dict], wanted: set,
             skip: Dict[str, int]) -> Iterator[Batch]:
    """Read by the scanner: readable messages in batches per topic, the first ``skip`` left out."""
    pending: Dict[str, Tuple[List[int], List[bytes]]] = {}
    left = dict(skip)
    for topic, _, log_ns, data in file_messages(file, metadata, wanted):
        if left.get(topic, 0) > 0:
            left[topic] -= 1
            continue
        times, datas = pending.setdefault(topic, ([], []))
        times.append(log_ns)
        datas.append(bytes(data))
        if len(datas) >= SCANNER_BATCH:
            yield topic, times, datas
            del pending[topic]
    for topic, (times, datas) in pending.items():
        yield topic, times, datas


def _read(stream: BinaryIO, size: int) -> Optional[bytes]:
    data = stream.read(size)
    return data if len(data) == size else None


def _sequential(file: Path, wanted: set) -> Iterator[Batch]:
    """Read ``file`` record by record; yield the wanted channels' messages of each chunk."""
    channels: Dict[int, str] = {}
    with open(file, 'rb') as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise _Unexpected('no magic')
        records: Optional[bytes] = None
        indexed = True
        while True:
            head = _read(stream, HEAD_BYTES)
            if head is None:
                return  # the end, or a cut inside a record head
            opcode, length = _HEAD.unpack(head)
            if opcode in (Opcode.FOOTER, Opcode.DATA_END):
                return
            if opcode == Opcode.CHUNK:
                if records is not None and not indexed:
                    raise _Unexpected('a chunk without message indexes')
                body = _read(stream, length)
                if body is None:
                    return  # the unfinished chunk of a file being written
                records = _chunk_records(body)
                _learn_channels(records, channels)
                indexed = False
            elif opcode == Opcode.MESSAGE_INDEX:
                body = _read(stream, length)
                if body is None or records is None:
                    return
                indexed = True
                channel_id = _U16.unpack_from(body, 0)[0]
                topic = channels.get(channel_id)
                if topic is None:
                    raise _Unexpected('a message index of an unknown channel')
                if topic in wanted:
                    yield _indexed_messages(topic, body, records)
            elif opcode == Opcode.CHANNEL:
                body = _read(stream, length)
                if body is None:
                    return
                _learn_channel(body, 0, channels)
            elif opcode == Opcode.MESSAGE:
                raise _Unexpected('a message outside a chunk')
            elif length > 0 and stream.seek(length, os.SEEK_CUR) > os.fstat(
                    stream.fileno()).st_size:
                return


def _chunk_records(body: bytes) -> bytes:
    """Return a chunk body's records, decompressed and checked against its CRC."""
    size = _U64.unpack_from(body, 16)[0]
    crc = _U32.unpack_from(body, 24)[0]
    name_length = _U32.unpack_from(body, 28)[0]
    compression = body[32:32 + name_length].decode()
    at = 32 + name_length
    records_length = _U64.unpack_from(body, at)[0]
    data = body[at + 8:at + 8 + records_length]
    if compression == 'zstd':
        data = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    elif compression == 'lz4':
        data = lz4.frame.decompress(data)
    elif compression != '':
        raise _Unexpected(f'compression {compression!r}')
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        raise _Unexpected('a chunk that fails its size or CRC')
    return data


def _learn_channels(records: bytes, channels: Dict[int, str]) -> None:
    """Take the Channel records at the chunk's start (before its first message)."""
    pos = 0
    while pos + HEAD_BYTES <= len(records):
        opcode, length = _HEAD.unpack_from(records, pos)
        if opcode == Opcode.MESSAGE:
            return
        if opcode == Opcode.CHANNEL:
            _learn_channel(records, pos + HEAD_BYTES, channels)
        pos += HEAD_BYTES + length


def _learn_channel(buffer: bytes, at: int, channels: Dict[int, str]) -> None:
    channel_id = _U16.unpack_from(buffer, at)[0]
    schema_id_end = at + 2 + 2
    length = _U32.unpack_from(buffer, schema_id_end)[0]
    channels[channel_id] = buffer[schema_id_end + 4:schema_id_end + 4 + length].decode()


def _indexed_messages(topic: str, index: bytes, records: bytes) -> Batch:
    """Return the messages a MessageIndex body lists, in file order: (topic, times, data)."""
    channel_id = _U16.unpack_from(index, 0)[0]
    count = _U32.unpack_from(index, 2)[0] // 16
    offsets = sorted(_U64.unpack_from(index, 6 + 16 * i + 8)[0] for i in range(count))
    times, datas = [], []
    for offset in offsets:
        if offset + HEAD_BYTES > len(records):
            raise _Unexpected('a message index pointing past its chunk')
        opcode, length = _HEAD.unpack_from(records, offset)
        if opcode != Opcode.MESSAGE or offset + HEAD_BYTES + length > len(records) \
                or length < MESSAGE_FIXED_BYTES:
            raise _Unexpected('a message index pointing at another record')
        body = offset + HEAD_BYTES
        if _U16.unpack_from(records, body)[0] != channel_id:
            raise _Unexpected('a message index pointing at a message of another channel')
        times.append(_U64.unpack_from(records, body + _LOG_TIME_AT)[0])
        datas.append(records[body + MESSAGE_FIXED_BYTES:body + length])
    return topic, times, datas

"""The MCAP layout constants the writer, the reader and the scanner share (MCAP spec v0)."""
from __future__ import annotations

MAGIC = b'\x89MCAP0\r\n'
"""The 8 bytes at the start and at the end of every MCAP file."""
HEAD_BYTES = 1 + 8
"""Opcode (1 byte) and length (8 bytes) in front of every record body."""
MESSAGE_FIXED_BYTES = 2 + 4 + 8 + 8
"""A Message record's body besides its data: channel id, sequence, log and publish time."""
FOOTER_BODY_BYTES = 8 + 8 + 4
"""A Footer's body: summary start, summary offset start, summary CRC."""
FOOTER_RECORD_BYTES = HEAD_BYTES + FOOTER_BODY_BYTES
CHUNK_NAME_AT = 8 + 8 + 8 + 4
"""Offset of the compression name's length in a chunk body (after times, size, CRC)."""
CHUNK_FIXED_BYTES = CHUNK_NAME_AT + 4 + 8
"""A Chunk body's bytes besides its compression name and records."""
MAX_CHUNK_BYTES = 2 ** 31
"""Largest uncompressed chunk the scanner accepts."""
HEADER_PROBE_BYTES = 4096
"""Bytes read to tell an MCAP file (or one with a damaged magic) from a file of another kind."""
COMPRESSIONS = ('none', 'zstd', 'lz4')
"""Chunk compressions written and read."""

"""Bags read back and damaged: chunk layout (by the mcap library), hashes, counts, stamps."""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
import io
import os
from pathlib import Path
import shutil
from typing import Dict, List, Optional, Sequence, Set, Tuple

from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk, StreamReader
from qref_ros.cli import main as cli
from rosbags.highlevel import AnyReader

TIME_FIELDS = (9, 25)
"""Bytes of a chunk record (from its opcode) holding its message start and end times: the
only ones no check covers (they index the chunk; the repaired file recomputes them)."""
MessageKey = Tuple[str, int, bytes]


@dataclass(frozen=True)
class ChunkSpan:
    """One chunk record of the original file and the messages it holds."""

    start: int
    end: int
    messages: Tuple[MessageKey, ...]


@dataclass(frozen=True)
class Layout:
    """Where the chunks of an intact MCAP file are, read with the mcap library alone."""

    size: int
    header_end: int
    chunks: Tuple[ChunkSpan, ...]

    @property
    def total(self) -> int:
        """Return the number of messages in the file."""
        return sum(len(c.messages) for c in self.chunks)

    def changed_chunks(self, original: bytes, damaged: bytes) -> Set[int]:
        """Indexes of the chunks whose bytes differ, time fields aside."""
        lost = set()
        for i, chunk in enumerate(self.chunks):
            a, b = original[chunk.start:chunk.end], damaged[chunk.start:chunk.end]
            if a[:TIME_FIELDS[0]] + a[TIME_FIELDS[1]:] != b[:TIME_FIELDS[0]] + b[TIME_FIELDS[1]:]:
                lost.add(i)
        return lost

    def whole_before(self, cut: int) -> Set[int]:
        """Indexes of the chunks that end at or before byte ``cut``."""
        return {i for i, c in enumerate(self.chunks) if c.end <= cut}

    def messages(self, chunks: Set[int]) -> List[MessageKey]:
        """Return the messages of the given chunks, sorted."""
        return sorted(m for i in chunks for m in self.chunks[i].messages)

    def count(self, chunks: Set[int]) -> int:
        """Count the messages in the given chunks."""
        return sum(len(self.chunks[i].messages) for i in chunks)


def layout(mcap_path: Path) -> Layout:
    """Chunk spans and messages of an intact file, from its summary and chunk records."""
    data = mcap_path.read_bytes()
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    topics = {cid: c.topic for cid, c in summary.channels.items()}
    spans = []
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        start, end = index.chunk_start_offset, index.chunk_start_offset + index.chunk_length
        chunk = next(iter(StreamReader(io.BytesIO(data[start:end]), skip_magic=True,
                                       emit_chunks=True).records))
        assert isinstance(chunk, Chunk)
        messages = tuple((topics[m.channel_id], m.log_time, m.data)
                         for m in breakup_chunk(chunk) if isinstance(m, Message))
        spans.append(ChunkSpan(start, end, messages))
    header_end = 8 + 9 + int.from_bytes(data[9:17], 'little')
    return Layout(len(data), header_end, tuple(spans))


def rosbags_messages(bag: Path) -> List[MessageKey]:
    """Every message of a bag as the independent reader rosbags sees it, sorted."""
    with AnyReader([bag]) as reader:
        return sorted((c.topic, t, bytes(raw)) for c, t, raw in reader.messages())


def tree_hashes(root: Path) -> Dict[str, str]:
    """SHA-256 of every file under ``root`` (symbolic links by their target), by path."""
    hashes = {}
    for path in sorted(root.rglob('*')):
        key = str(path.relative_to(root))
        if path.is_symlink():
            hashes[key] = 'link:' + os.readlink(path)
        elif path.is_file():
            hashes[key] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            hashes[key] = 'dir'
    return hashes


def changed_paths(before: Dict[str, str], after: Dict[str, str]) -> Set[str]:
    """Paths added, removed or changed between two tree_hashes."""
    return {k for k in set(before) | set(after) if before.get(k) != after.get(k)}


def damaged_copy(src: Path, dst: Path, data: bytes, name: Optional[str] = None) -> Path:
    """Copy the bag directory ``src`` to ``dst`` with its MCAP replaced by ``data``."""
    shutil.copytree(src, dst)
    mcap = dst / (name or f'{src.name}_0.mcap')
    mcap.write_bytes(data)
    return mcap


def run_cli(capsys, args: Sequence[object]) -> Tuple[int, str, str]:
    """Run ``qref ARGS`` in this process; return (exit code, stdout, stderr)."""
    capsys.readouterr()
    try:
        code = cli.main([str(a) for a in args])
    except SystemExit as stop:  # argparse usage errors
        code = int(stop.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line(err: str, code: int) -> str:
    """Exit 0 prints nothing on stderr; 1 and 2 print exactly one line, no traceback."""
    assert 'Traceback' not in err, err
    if code == 0:
        assert err == '', err
        return ''
    assert err.count('\n') == 1 and err.endswith('\n'), err
    return err.strip()


def bag_counts(bag: Path) -> Dict[str, int]:
    """Messages per topic actually in the bag's MCAP (read back, not from metadata)."""
    from qref_ros.bag import iter_messages

    counts: Dict[str, int] = {}
    for topic, _, _, _ in iter_messages(bag):
        counts[topic] = counts.get(topic, 0) + 1
    return counts


def bag_stamps(bag: Path, topic: str) -> List[int]:
    """Log times (header stamps) of ``topic`` in the bag, in file order."""
    from qref_ros.bag import iter_messages

    return [t for _, _, t, _ in iter_messages(bag, [topic])]

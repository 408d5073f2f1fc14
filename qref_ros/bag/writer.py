"""BagWriter: a rosbag2 (Jazzy) bag directory with one chunked MCAP file, crash tolerant."""

from __future__ import annotations

import errno
import operator
import os
from pathlib import Path
import re
import time
from types import TracebackType
from typing import Any, Sequence

from mcap.opcode import Opcode
from mcap.records import Header
from qref_ros import __version__
from qref_ros.bag import metadata as meta
from qref_ros.bag.errors import BagError, BagWriteFailed, shown
from qref_ros.bag.in_use import being_written, hold_while_writing
from qref_ros.bag.mcap_file import McapFile
from qref_ros.bag.mcap_format import (COMPRESSIONS, HEAD_BYTES, HEADER_PROBE_BYTES, MAGIC,
                                      MESSAGE_FIXED_BYTES)
from qref_ros.bag.msgdef import message_definition, normalize_type, type_hash
from qref_ros.bag.qos import qos_yaml, QosProfile
from qref_ros.bag.recovery.scan import InvalidRecord, parse_body
from qref_ros.checks import directory_problem, Refusal, refuse

LIBRARY_NAME = 'qref_ros'
LIBRARY = f'{LIBRARY_NAME}/{__version__}'
MESSAGE_OVERHEAD = 1 + 8 + MESSAGE_FIXED_BYTES
"""Bytes of an MCAP message record besides its data (opcode, length, the fixed fields)."""
BAG_STORAGE_SUFFIXES = ('.mcap', '.db3', '.mcap.zstd', '.db3.zstd')
"""Endings of the storage files a metadata.yaml may list."""
OWN_LEFTOVERS = ('.metadata.yaml.tmp', '.write_probe')
"""Files BagWriter itself may leave in a bag directory."""
REPAIR_LEFTOVER_PREFIX = '.repair-'
DAMAGED_NAME = re.compile(r'(.+)\.damaged(?:\.[0-9]+)?')
"""How bag-repair names the originals it keeps: <file>.damaged, <file>.damaged.1, ..."""
NAMES_SHOWN = 5
FULL_ERRNOS = {errno.ENOSPC: 'the disk is full', errno.EDQUOT: 'the disk quota is exceeded',
               errno.EFBIG: 'the file size limit is reached'}


class _FileSink:
    """Unbuffered file output for McapFile: every write goes to the kernel at once."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        hold_while_writing(self.fd)
        self.offset = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self.fd, view)
            self.offset += written
            view = view[written:]
        return len(data)

    def tell(self) -> int:
        return self.offset

    def flush(self) -> None:
        pass

    def truncate(self, offset: int) -> None:
        os.ftruncate(self.fd, offset)
        self.offset = offset

    def close(self, fsync: bool) -> None:
        try:
            if fsync:
                os.fsync(self.fd)
        finally:
            os.close(self.fd)


def _listed_names(path: Path) -> set[str] | None:
    """Storage files a valid metadata.yaml in ``path`` lists, None when there is none."""
    try:
        data = meta.read_metadata(path)
        names = meta.listed_files(data, path) if data is not None else None
    except BagError:
        return None
    if names is None or not all(n.endswith(BAG_STORAGE_SUFFIXES) and '/' not in n
                                for n in names):
        return None
    return set(names)


def _written_here(path: Path) -> bool:
    """Tell whether an MCAP file's header record names this package as its writer."""
    try:
        with open(path, 'rb') as stream:
            head = stream.read(HEADER_PROBE_BYTES)
    except OSError:
        return False
    start = len(MAGIC) + HEAD_BYTES
    if not head.startswith(MAGIC) or len(head) < start or head[len(MAGIC)] != Opcode.HEADER:
        return False
    try:
        header = parse_body(head, Opcode.HEADER, start,
                            start + int.from_bytes(head[len(MAGIC) + 1:start], 'little'))
    except InvalidRecord:
        return False
    return isinstance(header, Header) and header.library.startswith(LIBRARY_NAME + '/')


def _is_bag_file(entry: os.DirEntry, listed: set[str]) -> bool:
    """Tell whether a regular file is part of a bag (listed storage, ours, our leftovers)."""
    name = entry.name
    if not entry.is_file(follow_symlinks=False):
        return False
    if name == meta.FILE_NAME or name in OWN_LEFTOVERS or name in listed:
        return True
    kept = DAMAGED_NAME.fullmatch(name)
    if kept is not None and (kept.group(1) in listed or kept.group(1).endswith('.mcap')):
        return True
    return name.endswith('.mcap') and _written_here(Path(entry.path))


def _is_repair_leftover(entry: os.DirEntry) -> bool:
    """Tell whether a directory is an interrupted bag-repair's (holding bag files only)."""
    if not entry.name.startswith(REPAIR_LEFTOVER_PREFIX) or \
            not entry.is_dir(follow_symlinks=False):
        return False
    with os.scandir(entry.path) as inner:
        return all(e.is_file(follow_symlinks=False) and (
            _is_bag_file(e, set()) or e.name.endswith('.mcap')) for e in inner)


def _entries(path: Path) -> list[os.DirEntry]:
    with os.scandir(path) as it:
        return sorted(it, key=lambda e: e.name)


def _foreign_entries(path: Path) -> str | None:
    """
    Say what in ``path`` is not part of a rosbag2 bag (so it may not go), or None.

    A bag is a directory with a valid metadata.yaml whose listed files, plus metadata.yaml,
    are all that is there, or one holding only MCAP files this package wrote; our own
    leftovers (``.metadata.yaml.tmp``, ``<file>.damaged``, an interrupted repair's
    temporary directory) are tolerated. Symbolic links are never followed.
    """
    listed = _listed_names(path)
    entries = _entries(path)
    foreign = [e for e in entries if not (_is_bag_file(e, listed or set())
                                          or _is_repair_leftover(e))]
    ours = listed is not None or any(
        e.name.endswith('.mcap') and _written_here(Path(e.path)) for e in entries
        if e.is_file(follow_symlinks=False))
    if not foreign and (not entries or ours):
        return None
    names = [e.name + ('/' if e.is_dir(follow_symlinks=False) else '')
             for e in (foreign or entries)]
    more = f' and {len(names) - NAMES_SHOWN} more' if len(names) > NAMES_SHOWN else ''
    return (f'exists and is not a bag directory (it holds {", ".join(names[:NAMES_SHOWN])}'
            f'{more}, which {"are" if len(names) > 1 else "is"} not part of a bag); not '
            'deleting it')


def _clear(path: Path, entries: list[os.DirEntry]) -> None:
    """Delete the checked entries of a bag directory, keeping the directory itself."""
    try:
        for entry in entries:
            if entry.is_dir(follow_symlinks=False):
                with os.scandir(entry.path) as inner:
                    for item in inner:
                        os.unlink(item.path)
                os.rmdir(entry.path)
            else:
                os.unlink(entry.path)
    except OSError as err:
        raise BagError(f'{shown(path)} cannot be replaced: {err.strerror} '
                       f'({err.filename})') from None


def directory_reason(path: Path, overwrite: bool,
                     overwrite_hint: str = 'overwrite=True') -> str | None:
    """
    Say why a bag directory cannot be written at ``path`` (``<path> <reason>``), or None.

    ``overwrite_hint`` is how the caller's user allows replacing a bag (``--overwrite``,
    ``-p overwrite:=true``). Nothing is created or deleted.
    """
    if path.exists() or path.is_symlink():
        if not overwrite:
            return (f'already exists; choose another directory or pass {overwrite_hint} to '
                    'replace a bag there')
        if path.is_symlink():
            return 'is a symbolic link; not replacing it (give the directory itself)'
        if not path.is_dir():
            return 'exists and is a file, not a bag directory; not deleting it'
        foreign = _foreign_entries(path)
        if foreign:
            return foreign
        problem = directory_problem(path)
        if problem:
            return f'cannot be replaced: {problem}'
        live = [e.name for e in _entries(path) if e.is_file(follow_symlinks=False)
                and being_written(Path(e.path))]
        if live:
            return (f'cannot be replaced: {live[0]} is being written by a running recorder; '
                    'not deleting it')
        return None
    problem = directory_problem(path)
    if problem:
        return f'cannot be created: {problem.removeprefix("it cannot be created: ")}'
    return None


def check_directory(path: Path, overwrite: bool) -> list[os.DirEntry]:
    """
    Raise BagError when ``prepare_directory`` would refuse ``path``; create or delete nothing.

    Return the entries an overwrite would delete (none for a new directory).
    """
    reason = directory_reason(path, overwrite)
    if reason:
        raise BagError(f'{shown(path)} {reason}')
    return _entries(path) if path.is_dir() and not path.is_symlink() else []


def refusal(option: str, path: str | os.PathLike[str], overwrite: bool,
            overwrite_hint: str) -> Refusal | None:
    """Return the refusal of a bag directory at ``path`` as ``option``, or None when it may go."""
    path = Path(path)
    reason = directory_reason(path, overwrite, overwrite_hint)
    if reason is None:
        return None
    named = shown(path)
    extra = named[len(str(path)):] if named != str(path) else ''
    return refuse(option, os.fspath(path), f'it {reason}',
                  shown=repr(os.fspath(path)) + extra)


def prepare_directory(path: Path, overwrite: bool) -> None:
    """
    Create an empty bag directory; with ``overwrite``, reuse an empty one or clear a bag.

    Only a rosbag2 bag is ever cleared (see _foreign_entries); anything else is refused with a
    BagError that names what is in the way. Everything is checked (check_directory) before
    anything is deleted or created.
    """
    entries = check_directory(path, overwrite)
    if entries:
        _clear(path, entries)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / '.write_probe'
        probe.touch()
        probe.unlink()
    except OSError as err:
        raise BagError(f'{shown(path)} cannot be created: {err.strerror}') from None


class BagWriter:
    """
    Write a rosbag2 bag directory ``<path>/<name>_0.mcap`` + ``metadata.yaml`` (v9).

    Messages are already-serialized CDR bytes. The MCAP is chunked; each completed chunk is
    handed to the kernel at once, and a chunk is completed when it reaches ``chunk_size``
    bytes or spans ``flush_period_s`` of stamp time or of wall time, so a killed process
    loses at most about that much; ``repair_bag`` completes such a file.
    """

    def __init__(self, path: str | os.PathLike[str], *, overwrite: bool = False,
                 compression: str = 'none', chunk_size: int = 1024 * 1024,
                 flush_period_s: float = 1.0, file_name: str | None = None,
                 custom_data: dict[str, str] | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f'compression {compression!r} is not one of '
                           f'{", ".join(COMPRESSIONS)}')
        if chunk_size <= 0 or not flush_period_s > 0:
            raise BagError(f'chunk_size {chunk_size} and flush_period_s {flush_period_s} '
                           'must be > 0')
        self.path = Path(path)
        prepare_directory(self.path, overwrite)
        self.file_name = file_name or f'{Path(os.path.abspath(self.path)).name}_0.mcap'
        self.mcap_path = self.path / self.file_name
        self._custom_data = custom_data
        self._chunk_size = chunk_size
        self._period_ns = int(flush_period_s * 1e9)
        self._period_s = flush_period_s
        self._sink = _FileSink(self.mcap_path)
        self._mcap = McapFile(self._sink, compression)
        self._ids: dict[str | int, int] = {}
        self._topics: list[meta.TopicMeta] = []
        self._schemas: dict[tuple[str, str], int] = {}
        self._counts = [0]
        self._t_min = 2**64
        self._t_max = -1
        self._pending = 0
        self._chunk_bytes = 0
        self._chunk_stamp0 = 0
        self._chunk_wall0 = 0.0
        self._durable: tuple[list[int], int, int] = ([0], 2**64, -1)
        self._closed = False
        self._good_offset = 0
        self._guard(lambda: self._mcap.start('ros2', LIBRARY))
        self._good_offset = self._sink.offset
        self._write_metadata(final=False)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    @property
    def counts(self) -> dict[str, int]:
        """Messages accepted so far, per topic."""
        return {t.name: self._counts[i + 1] for i, t in enumerate(self._topics)}

    @property
    def message_count(self) -> int:
        """Messages accepted so far, all topics."""
        return sum(self._counts)

    def add_topic(self, topic: str, msgtype: str,
                  qos: QosProfile | Sequence[QosProfile] | str = QosProfile(), *,
                  definition: str | None = None, encoding: str = 'ros2msg',
                  topic_type_hash: str | None = None) -> int:
        """
        Register a topic; return its channel id, usable in place of the name in write().

        ``qos`` is one or more offered profiles, or their YAML text. ``definition`` and
        ``topic_type_hash`` default to what the installed ``.msg``/``.json`` files give.
        """
        self._check_open()
        if not topic or topic in self._ids:
            raise BagError(f'topic {topic!r} is empty or already added to bag '
                           f'{shown(self.path)}')
        msgtype = normalize_type(msgtype)
        text = message_definition(msgtype) if definition is None else definition
        thash = type_hash(msgtype) if topic_type_hash is None else topic_type_hash
        qtext = qos if isinstance(qos, str) else qos_yaml(
            [qos] if isinstance(qos, QosProfile) else list(qos))
        schema_id = self._schemas.get((msgtype, text))
        if schema_id is None:
            schema_id = self._mcap.register_schema(msgtype, encoding, text.encode())
            self._schemas[(msgtype, text)] = schema_id
        channel_id = self._mcap.register_channel(
            topic, 'cdr', schema_id,
            {'offered_qos_profiles': qtext, 'topic_type_hash': thash})
        self._ids[topic] = self._ids[channel_id] = channel_id
        self._topics.append(meta.TopicMeta(topic, msgtype, qtext, thash))
        self._counts.append(0)
        self._durable[0].append(0)
        self._write_metadata(final=False)
        return channel_id

    def write(self, topic: str | int, stamp_ns: int, data: bytes,
              publish_time_ns: int | None = None) -> None:
        """Append one message: CDR bytes received at ``stamp_ns`` (log time, integer ns)."""
        try:
            channel_id = self._ids[topic]
        except KeyError:
            self._check_open()
            raise BagError(f'topic {topic!r} was not added to bag {shown(self.path)}') from None
        stamp_ns = operator.index(stamp_ns)
        publish = stamp_ns if publish_time_ns is None else operator.index(publish_time_ns)
        if stamp_ns < 0 or publish < 0:
            raise BagError(f'negative stamp {stamp_ns} / {publish} ns on {topic!r}')
        if self._pending and (stamp_ns - self._chunk_stamp0 >= self._period_ns
                              or time.monotonic() - self._chunk_wall0 >= self._period_s):
            self.flush()
        self._mcap.add_message(channel_id, stamp_ns, data, publish)
        self._counts[channel_id] += 1
        if stamp_ns < self._t_min:
            self._t_min = stamp_ns
        if stamp_ns > self._t_max:
            self._t_max = stamp_ns
        if not self._pending:
            self._chunk_stamp0 = stamp_ns
            self._chunk_wall0 = time.monotonic()
        self._pending += 1
        self._chunk_bytes += len(data) + MESSAGE_OVERHEAD
        if self._chunk_bytes >= self._chunk_size:
            self.flush()

    def flush(self) -> None:
        """Complete the current chunk now and hand it to the kernel (not fsync)."""
        self._check_open()
        if self._pending:
            self._guard(self._mcap.flush)
            self._good_offset = self._sink.offset
            self._durable = (list(self._counts), self._t_min, self._t_max)
            self._pending = 0
            self._chunk_bytes = 0

    def close(self) -> None:
        """Write the last chunk, the summary and the final metadata.yaml; idempotent."""
        if self._closed:
            return
        self.flush()
        data = meta.dump(self._metadata(final=True), root=False)
        self._guard(lambda: self._mcap.add_metadata('rosbag2', {'serialized_metadata': data}))
        self._guard(self._mcap.finish)
        self._closed = True
        self._ids = {}
        self._sink.close(fsync=True)
        self._write_metadata(final=True)

    def set_custom_data(self, data: dict[str, str]) -> None:
        """Replace metadata.yaml's ``custom_data`` (string pairs) now and in the final one."""
        self._check_open()
        self._custom_data = dict(data)
        self._write_metadata(final=False)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (a name and string pairs) into the file."""
        self._check_open()
        self._guard(lambda: self._mcap.add_metadata(name, data))

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int,
                       create_time_ns: int = 0) -> None:
        """Write an Attachment record (a named file of ``media_type``) into the file."""
        self._check_open()
        self._guard(lambda: self._mcap.add_attachment(create_time_ns, log_time_ns, name,
                                                      media_type, data))

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {shown(self.path)} is closed')

    def _metadata(self, final: bool) -> dict[str, Any]:
        counts, t_min, t_max = (self._counts, self._t_min, self._t_max) if final \
            else self._durable
        return meta.bag_metadata(self.file_name, self._topics, counts[1:], t_min, t_max,
                                 self._custom_data)

    def _write_metadata(self, final: bool) -> None:
        try:
            meta.write_metadata(self.path, self._metadata(final), fsync=final)
        except OSError as err:
            self._fail(err)

    def _guard(self, action: Any) -> None:
        try:
            action()
        except OSError as err:
            self._fail(err)

    def _fail(self, err: OSError) -> None:
        """Keep what is complete, leave a repairable bag, raise a BagWriteFailed saying so."""
        if self._closed:
            raise BagWriteFailed(f'bag {shown(self.path)}: {err.strerror}') from err
        self._closed = True
        self._ids = {}
        stored = sum(self._durable[0])
        try:
            self._sink.truncate(self._good_offset)
            self._sink.close(fsync=True)
        except OSError:
            pass
        try:
            meta.write_metadata(self.path, self._metadata(final=False), fsync=True)
        except OSError:
            pass
        reason = FULL_ERRNOS.get(err.errno or 0, f'writing failed ({err.strerror})')
        raise BagWriteFailed(
            f'{reason} while writing {self.mcap_path}: {stored} of {self.message_count} '
            f'messages are stored in complete chunks, the rest is lost; the bag is closed '
            f'and readable; with free space, run `qref bag-repair {shown(self.path)}` '
            '(qref_ros.bag.repair_bag) to complete its index') from err

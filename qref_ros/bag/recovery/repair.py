"""
Repair a damaged or cut bag: rebuild a complete MCAP and metadata.yaml from what is readable.

The file is scanned record by record (qref_ros.bag.recovery.scan): an unreadable record or chunk is
skipped and the scan resynchronises on the next valid record, so every intact chunk before
and after the damage is kept. The repaired MCAP is written into a temporary directory inside
the bag and renamed over the original name; the original bytes stay in the bag directory as
``<file>.damaged`` (``.damaged.1``, ... if that name is taken) unless ``keep_original`` is
false. metadata.yaml is rewritten atomically. A bag whose MCAP is intact and whose
metadata.yaml agrees with it is left exactly as it is.

How the loss is known: the summary's Statistics and ChunkIndex records when the summary is
intact, else the message count metadata.yaml gives for the file, else the MessageIndex
records that follow each lost chunk, else it is unknown. The incomplete last record of a cut
file (a writer killed mid-chunk) is not counted as lost: metadata.yaml as BagWriter leaves
it counts only complete chunks, so a cut file whose complete chunks are all recovered has
lost nothing that was ever stored. Only when metadata.yaml lists more messages than were
recovered (a finished bag cut later, say) is the tail reported among the lost ranges.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import itertools
import os
from pathlib import Path
import shutil
import tempfile
from typing import Any, Optional

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from qref_ros.bag import metadata as meta
from qref_ros.bag.errors import BagError, BagWriteFailed, shown
from qref_ros.bag.in_use import being_written
from qref_ros.bag.reader import (assess_loss, bag_files, BagInfo, damage_problems, FileLoss,
                                 loss_sentence, read_bag_info)
from qref_ros.bag.recovery.scan import FileScan
from qref_ros.bag.writer import BagWriter
from qref_ros.core.description import KEY, OUTCOME_KEY, RunOutcome
import yaml

HOUR_S = 3600.0
INCREMENT_TOPIC = '/imu/delta_angle'
"""The topic whose messages count the tacts a qref_ros bag holds."""
DAMAGED_SUFFIX = '.damaged'
"""The original of a repaired file is kept as ``<file>.damaged`` in the bag directory."""
TMP_PREFIX = '.repair-'
"""Prefix of the temporary directory, inside the bag, the repaired files are written to."""
ROSBAG2_METADATA = 'rosbag2'
"""The Metadata record BagWriter writes itself at close (so it is not copied)."""
RANGES_SHOWN = 4


@dataclass
class RepairReport(BagInfo):
    """
    The repaired bag's info, and what the repair found and did.

    ``message_count`` and ``topics`` describe the bag after repair (the messages
    recovered); the loss fields (``lost_ranges``, ``messages_lost``, ``chunks_lost``,
    ``incomplete_tail``, ``damaged``) describe the file before it.
    """

    changed: bool = False
    """Files were rewritten (False: the bag was already complete, nothing was touched)."""
    original: Optional[Path] = None
    """Where the original MCAP's bytes are kept, when it was replaced and kept."""
    file: str = ''
    """The MCAP file repaired."""
    counted_by: str = ''
    """How ``messages_lost`` is known (see reader.FileLoss)."""

    @property
    def messages_recovered(self) -> int:
        """Messages in the repaired bag."""
        return self.message_count

    def loss_line(self) -> str:
        """Say what was lost in one line: byte ranges, chunks, messages; and what was kept."""
        ranges = [str(r) for r in self.lost_ranges.get(self.file, [])]
        if len(ranges) > RANGES_SHOWN:
            ranges = ranges[:RANGES_SHOWN] + [f'{len(ranges) - RANGES_SHOWN} more ranges']
        where = f'bytes {", ".join(ranges)} of {self.file} unreadable; ' if ranges else ''
        cut = self.cut_at.get(self.file)
        where += f'{self.file} is cut at byte {cut}; ' if cut is not None else ''
        loss = FileLoss(self.messages_lost, self.chunks_lost, self.chunks_lost_exact,
                        self.counted_by, [])
        kept = f'; the original is kept as {self.original.name}' if self.original else ''
        return (f'data lost in bag {shown(self.path)}: {where}{loss_sentence(loss)}; '
                f'{self.message_count} messages recovered{kept}')


def repair_bag(path: str | os.PathLike[str], keep_original: bool = True) -> RepairReport:
    """
    Rebuild a bag directory from every readable message of its (damaged or cut) MCAP.

    Raises BagError, before anything is written, when the path is not a bag directory of
    one MCAP file or the bag is read-only. ``keep_original`` false deletes the original
    (by replacing it) instead of keeping it as ``<file>.damaged``.
    """
    bag_dir = Path(path)
    if bag_dir.is_file():
        raise BagError(f'bag-repair takes a bag directory: {shown(bag_dir)} is a file (give '
                       'the directory holding it and its metadata.yaml)')
    found = bag_files(bag_dir)
    if len(found.files) != 1:
        raise BagError(f'bag {shown(bag_dir)} has {len(found.files)} MCAP files; repair '
                       'handles a bag of one file')
    src = found.files[0]
    if being_written(src):
        raise BagError(f'bag {shown(bag_dir)} is being written: {src.name} is held by a '
                       'running recorder; repair it after that process has ended (a recorder '
                       'that was killed holds nothing)')
    _check_in_place(bag_dir, src)
    _check_writable(bag_dir, src)
    old = found.metadata
    scan = FileScan(src, meta.known_topics(old)).check()
    if scan.intact and _metadata_agrees(old, scan, src.name):
        return _report(read_bag_info(bag_dir), src.name, changed=False)
    try:
        loss, kept = _rebuild(bag_dir, src, scan, old, keep_original)
    except OSError as err:
        raise BagWriteFailed(f'cannot repair bag {shown(bag_dir)}: {err.strerror}; the '
                             'original is unchanged') from None
    report = _report(read_bag_info(bag_dir), src.name, changed=True, original=kept)
    _add_loss(report, scan, loss, found.metadata_problem)
    if scan.intact:  # only metadata.yaml was rewritten
        report.problems.append(f'{meta.FILE_NAME} was missing or did not match {src.name}: '
                               'rewritten from it')
    return report


def _rebuild(bag_dir: Path, src: Path, scan: FileScan, old: Optional[dict[str, Any]],
             keep_original: bool) -> tuple[FileLoss, Optional[Path]]:
    """Write the repaired bag into a temporary directory, then move it into place."""
    tmp = Path(tempfile.mkdtemp(prefix=TMP_PREFIX, dir=bag_dir))
    try:
        with BagWriter(tmp, overwrite=True, file_name=src.name, flush_period_s=HOUR_S,
                       custom_data=_custom_data(old)) as out:
            recovered, orphans = _Rewrite(out, scan, old).run()
            _add_listed_topics(out, old)
            if not scan.intact:
                _add_outcome(out, _custom_data(old) or {})
        listed = meta.file_message_count(old, src.name) if old else None
        loss = assess_loss(scan, recovered, orphans, listed)
        return loss, _swap(bag_dir, src, tmp, not scan.intact, keep_original)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _add_outcome(out: BagWriter, custom: dict[str, str]) -> None:
    """
    Say, in a repaired qref_ros bag that does not say it yet, that its recording was cut.

    Its writer was killed (or it stopped) before it could record why it ended; the tacts
    it holds are the /imu/delta_angle messages recovered.
    """
    tacts = out.counts.get(INCREMENT_TOPIC)
    if KEY not in custom or OUTCOME_KEY in custom or tacts is None:
        return
    text = RunOutcome('cut, repaired', tacts).to_json()
    out.set_custom_data({**custom, OUTCOME_KEY: text})
    out.add_metadata(OUTCOME_KEY, {OUTCOME_KEY: text})


def _check_in_place(bag_dir: Path, src: Path) -> None:
    """Refuse an MCAP that is a symbolic link or lies outside the bag directory."""
    if src.is_symlink() or src.resolve().parent != bag_dir.resolve():
        raise BagError(f'bag {shown(bag_dir)}: {src.name} is a symbolic link or lies outside '
                       'the bag directory; repair the bag that holds the file itself')


def _report(info: BagInfo, file: str, changed: bool,
            original: Optional[Path] = None) -> RepairReport:
    values = {f.name: getattr(info, f.name) for f in fields(BagInfo)}
    return RepairReport(**values, changed=changed, original=original, file=file)


def _add_loss(report: RepairReport, scan: FileScan, loss: FileLoss,
              metadata_problem: str) -> None:
    """Describe the original file's damage and loss in the report."""
    st = scan.state
    report.problems = ([metadata_problem] if metadata_problem else []) + \
        damage_problems(report.file, scan)
    report.damaged = bool(st.damage) or bool(st.summary_problem)
    report.lost_ranges = {report.file: list(loss.ranges)} if loss.ranges else {}
    report.messages_lost = loss.messages
    report.chunks_lost = loss.chunks
    report.chunks_lost_exact = loss.chunks_exact
    report.counted_by = loss.counted_by
    report.incomplete_tail = {report.file: st.tail.where} if st.tail else {}
    report.cut_at = {report.file: loss.cut_at} if loss.cut_at is not None else {}
    if report.data_lost:
        report.problems.append(f'{report.file}: {loss_sentence(loss)}')
    elif st.tail is not None:
        report.problems.append(f'{report.file} was cut; every complete chunk was recovered '
                               f'({report.message_count} messages, nothing lost by '
                               f'{loss.counted_by})')
    if report.original is not None:
        report.problems.append(f'the original is kept as {report.original.name}')


def _check_writable(bag_dir: Path, src: Path) -> None:
    """Refuse a read-only bag (no write permission on the directory or its files)."""
    for target in (bag_dir, src, bag_dir / meta.FILE_NAME):
        if not target.exists():
            continue
        if not os.access(target, os.W_OK) or not target.stat().st_mode & 0o222:
            what = 'the directory' if target == bag_dir else target.name
            raise BagError(f'bag {shown(bag_dir)} is read-only ({what} has no write '
                           'permission): bag-repair writes the repaired file beside the '
                           'original; make the bag writable (chmod -R u+w) or repair a copy')


def _metadata_agrees(old: Optional[dict[str, Any]], scan: FileScan, name: str) -> bool:
    stats = scan.state.summary.statistics if scan.state.summary else None
    return (old is not None and stats is not None
            and old.get('relative_file_paths') == [name]
            and old.get('message_count') == stats.message_count)


def _custom_data(old: Optional[dict[str, Any]]) -> Optional[dict[str, str]]:
    data = (old or {}).get('custom_data')
    if isinstance(data, dict) and all(isinstance(v, str) for v in data.values()):
        return {str(k): v for k, v in data.items()}
    return None


class _Rewrite:
    """Copy every readable message (and metadata, attachments) into a new bag."""

    def __init__(self, out: BagWriter, scan: FileScan, old: Optional[dict[str, Any]]) -> None:
        self.out = out
        self.scan = scan
        self.types = _listed_types(old)
        self.ids: dict[int, Optional[int]] = {}
        self.by_topic: dict[str, int] = {}
        self.recovered: dict[int, int] = {}
        self.orphans = 0

    def run(self) -> tuple[dict[int, int], int]:
        """Copy; return (messages recovered per original channel id, messages orphaned)."""
        first = True
        for record in self.scan.records():
            if first:
                for channel_id in sorted(self.scan.state.channels):
                    self._channel(channel_id)
                first = False
            if isinstance(record, Message):
                self._message(record)
            elif isinstance(record, Channel):
                self._channel(record.id)
            elif isinstance(record, Metadata) and record.name != ROSBAG2_METADATA:
                self.out.add_metadata(record.name, record.metadata)
            elif isinstance(record, Attachment):
                self.out.add_attachment(record.name, record.media_type, record.data,
                                        record.log_time, record.create_time)
        for channel_id in sorted(self.scan.state.channels):
            self._channel(channel_id)
        return self.recovered, self.orphans

    def _message(self, record: Message) -> None:
        out_id = self._channel(record.channel_id)
        if out_id is None:
            self.orphans += 1
            return
        self.out.write(out_id, record.log_time, record.data, record.publish_time)
        self.recovered[record.channel_id] = self.recovered.get(record.channel_id, 0) + 1

    def _channel(self, channel_id: int) -> Optional[int]:
        """Return the new bag's channel for an original channel id; None when it is unknown."""
        if channel_id in self.ids:
            return self.ids[channel_id]
        channel = self.scan.state.channels.get(channel_id)
        if channel is None:
            return None
        out_id = self.by_topic.get(channel.topic)
        if out_id is None:
            out_id = self._add(channel, self.scan.state.schemas.get(channel.schema_id))
        if out_id is not None:
            self.by_topic[channel.topic] = out_id
        self.ids[channel_id] = out_id
        return out_id

    def _add(self, channel: Channel, schema: Optional[Schema]) -> Optional[int]:
        qos = channel.metadata.get('offered_qos_profiles', '')
        thash = channel.metadata.get('topic_type_hash', '')
        try:
            if schema is not None and schema.name:
                return self.out.add_topic(channel.topic, schema.name, qos,
                                          definition=schema.data.decode(errors='replace'),
                                          encoding=schema.encoding, topic_type_hash=thash)
            msgtype = self.types.get(channel.topic)
            if msgtype is None:
                return None
            return self.out.add_topic(channel.topic, msgtype, qos, topic_type_hash=thash)
        except BagError:
            return None


def _listed_types(old: Optional[dict[str, Any]]) -> dict[str, str]:
    """Topic name → type, as metadata.yaml lists them."""
    return {topic.name: topic.msgtype for topic in meta.listed_topics(old)}


def _add_listed_topics(out: BagWriter, old: Optional[dict[str, Any]]) -> None:
    """Topics that metadata.yaml lists but the file never declared (no complete chunk)."""
    for topic in meta.listed_topics(old):
        if topic.name in out.counts:
            continue
        try:
            out.add_topic(topic.name, topic.msgtype,
                          yaml.safe_dump(topic.offered_qos_profiles, sort_keys=False),
                          topic_type_hash=topic.type_hash)
        except BagError:
            continue


def _swap(bag_dir: Path, src: Path, tmp: Path, replace_mcap: bool,
          keep_original: bool) -> Optional[Path]:
    """Move the repaired files into place; return where the original is kept, if it is."""
    kept = None
    if replace_mcap:
        if keep_original:
            kept = _keep(src)
        os.replace(tmp / src.name, src)
    os.replace(tmp / meta.FILE_NAME, bag_dir / meta.FILE_NAME)
    _fsync_directory(bag_dir)
    return kept


def _keep(src: Path) -> Path:
    """Give the original file a second name ``<file>.damaged[.N]`` (a hard link when possible)."""
    names = (src.with_name(src.name + DAMAGED_SUFFIX + (f'.{n}' if n else ''))
             for n in itertools.count())
    kept = next(name for name in names if not name.exists())
    try:
        os.link(src, kept)
    except OSError:  # no hard links here: move it (the bytes keep a name throughout)
        os.rename(src, kept)
    return kept


def _fsync_directory(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)

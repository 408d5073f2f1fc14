"""Repair a bag whose writer died: rebuild a complete MCAP and metadata.yaml from what is there."""

from __future__ import annotations

import os
from pathlib import Path
import shutil

from mcap.records import Channel, Message
import yaml

from . import metadata as meta
from .errors import BagError
from .reader import BagInfo, mcap_files, McapScan, read_bag_info
from .writer import BagWriter

HOUR_S = 3600.0


def _add_channel(out: BagWriter, scan: McapScan, channel: Channel) -> int:
    schema = scan.schemas.get(channel.schema_id)
    if schema is None:
        raise BagError(f'{scan.path}: channel {channel.topic!r} has no schema; cannot repair')
    return out.add_topic(
        channel.topic, schema.name, channel.metadata.get('offered_qos_profiles', ''),
        definition=schema.data.decode(), encoding=schema.encoding,
        topic_type_hash=channel.metadata.get('topic_type_hash', ''))


def _add_listed_topics(out: BagWriter, old: dict | None) -> None:
    """Topics that metadata.yaml lists but the cut file never declared (no complete chunk)."""
    for entry in (old or {}).get('topics_with_message_count', []):
        topic = entry.get('topic_metadata', {})
        if topic.get('name') in out.counts:
            continue
        qos = topic.get('offered_qos_profiles') or []
        try:
            out.add_topic(topic['name'], topic['type'],
                          qos if isinstance(qos, str) else yaml.safe_dump(qos, sort_keys=False),
                          topic_type_hash=topic.get('type_description_hash', ''))
        except (BagError, KeyError, TypeError):
            continue


def _rewrite(out: BagWriter, scan: McapScan) -> None:
    ids: dict[int, int] = {}
    by_topic: dict[str, int] = {}
    for record in scan.records():
        if isinstance(record, Channel) and record.id not in ids:
            if record.topic not in by_topic:
                by_topic[record.topic] = _add_channel(out, scan, record)
            ids[record.id] = by_topic[record.topic]
        elif isinstance(record, Message):
            if record.channel_id not in ids:
                raise BagError(f'{scan.path}: message on undeclared channel {record.channel_id}')
            out.write(ids[record.channel_id], record.log_time, record.data,
                      record.publish_time)


def repair_bag(path: str | os.PathLike[str]) -> BagInfo:
    """
    Rebuild a bag directory from every complete message of its (possibly cut) MCAP.

    A fresh, complete MCAP with the same schemas and channels (with their metadata) is
    written beside the old one and renamed over it, then metadata.yaml is rewritten.
    Returns the repaired bag's info; its ``message_count`` is the number of messages
    recovered and ``problems`` says what was wrong with the old file.
    """
    bag_dir = Path(path)
    if not bag_dir.is_dir():
        raise BagError(f'{bag_dir} is not a bag directory')
    files = mcap_files(bag_dir)[1]
    if len(files) != 1:
        raise BagError(f'bag {bag_dir} has {len(files)} MCAP files; repair handles one')
    src = files[0]
    try:
        old = meta.read_metadata(bag_dir)
    except BagError:
        old = None
    tmp_dir = bag_dir.with_name(f'.{bag_dir.name}.repair-{os.getpid()}')
    scan = McapScan(src)
    try:
        with BagWriter(tmp_dir, overwrite=True, file_name=src.name, flush_period_s=HOUR_S,
                       custom_data=(old or {}).get('custom_data')) as out:
            _rewrite(out, scan)
            _add_listed_topics(out, old)
        os.replace(tmp_dir / src.name, src)
        os.replace(tmp_dir / meta.FILE_NAME, bag_dir / meta.FILE_NAME)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    info = read_bag_info(bag_dir)
    if scan.truncated:
        info.problems.append(f'{src.name} was cut; {info.message_count} complete messages kept')
    if scan.error:
        info.problems.append(f'{src.name}: {scan.error}; later data dropped')
    return info

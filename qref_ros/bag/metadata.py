"""The metadata.yaml of a rosbag2 bag directory, version 9 (Jazzy), written atomically."""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
from typing import Any, Sequence

import yaml

from .errors import BagError

VERSION = 9
FILE_NAME = 'metadata.yaml'
ROOT_KEY = 'rosbag2_bagfile_information'


@dataclass(frozen=True)
class TopicMeta:
    """What a bag records about one topic."""

    name: str
    msgtype: str
    qos_yaml: str
    type_hash: str
    serialization_format: str = 'cdr'


def bag_metadata(file_name: str, topics: Sequence[TopicMeta], counts: Sequence[int],
                 start_ns: int, end_ns: int,
                 custom_data: dict[str, str] | None = None) -> dict[str, Any]:
    """Return the BagMetadata mapping (the part under ``rosbag2_bagfile_information``)."""
    total = sum(counts)
    start = start_ns if total else 0
    duration = max(0, end_ns - start_ns) if total else 0
    return {
        'version': VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': topic.name,
                    'type': topic.msgtype,
                    'serialization_format': topic.serialization_format,
                    'offered_qos_profiles': yaml.safe_load(topic.qos_yaml) or [],
                    'type_description_hash': topic.type_hash,
                },
                'message_count': count,
            }
            for topic, count in zip(topics, counts)
        ],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [{
            'path': file_name,
            'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration},
            'message_count': total,
        }],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': 'jazzy',
    }


def dump(metadata: dict[str, Any], root: bool = True) -> str:
    """Return YAML text of the mapping, under the root key for metadata.yaml."""
    data = {ROOT_KEY: metadata} if root else metadata
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)


def write_metadata(bag_dir: Path, metadata: dict[str, Any], fsync: bool = True) -> None:
    """Write ``bag_dir/metadata.yaml`` atomically (temporary file, then rename)."""
    path = bag_dir / FILE_NAME
    tmp = bag_dir / f'.{FILE_NAME}.tmp'
    try:
        with open(tmp, 'w', encoding='utf-8') as stream:
            stream.write(dump(metadata))
            stream.flush()
            if fsync:
                os.fsync(stream.fileno())
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


def read_metadata(bag_dir: Path) -> dict[str, Any] | None:
    """Return the BagMetadata mapping of ``bag_dir/metadata.yaml``, or None if there is none."""
    path = bag_dir / FILE_NAME
    if not path.is_file():
        return None
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
        return data[ROOT_KEY]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        raise BagError(f'cannot read {path}: {err}') from None

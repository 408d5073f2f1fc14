"""The metadata.yaml of a rosbag2 bag directory, version 9 (Jazzy), written atomically."""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
from typing import Any, Sequence

from qref_ros.bag.errors import BagError
import yaml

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
    """
    Return the BagMetadata mapping of ``bag_dir/metadata.yaml``, or None if there is none.

    Raises BagError in one line naming the file when it is unreadable or not a rosbag2
    metadata.yaml.
    """
    path = bag_dir / FILE_NAME
    if not path.is_file():
        return None
    try:
        text = path.read_text(encoding='utf-8')
    except UnicodeDecodeError:
        raise BagError(f'{path} is not UTF-8 text, so not a rosbag2 metadata.yaml') from None
    except OSError as err:
        raise BagError(f'cannot read {path}: {err.strerror}') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise BagError(f'{path} is not valid YAML: {_yaml_problem(err)}') from None
    except RecursionError:
        raise BagError(f'{path} is not a rosbag2 metadata.yaml: it is nested too deeply') \
            from None
    if not isinstance(data, dict) or not isinstance(data.get(ROOT_KEY), dict):
        raise BagError(f'{path} is not a rosbag2 metadata.yaml: it has no {ROOT_KEY} '
                       'mapping')
    return data[ROOT_KEY]


def _yaml_problem(err: yaml.YAMLError) -> str:
    """Say what the YAML error is and where, in one line."""
    problem = getattr(err, 'problem', None) or 'unreadable'
    mark = getattr(err, 'problem_mark', None)
    return f'{problem} at line {mark.line + 1}' if mark is not None else str(problem)


@dataclass(frozen=True)
class ListedTopic:
    """One entry of ``topics_with_message_count``."""

    name: str
    msgtype: str
    message_count: int | None
    offered_qos_profiles: list[Any]
    type_hash: str


def listed_topics(metadata: dict[str, Any] | None, path: Path | None = None
                  ) -> list[ListedTopic]:
    """
    Return the topics metadata.yaml lists: the one parser of ``topics_with_message_count``.

    With ``path`` (reading a bag) an entry that lacks a field or has one of the wrong type is
    refused with a BagError naming the file; without it (recovering a damaged bag) such an
    entry is skipped and the rest is kept.
    """
    if path is not None and 'topics_with_message_count' not in (metadata or {}):
        raise BagError(f'{path / FILE_NAME} is not a valid rosbag2 metadata.yaml: it lacks '
                       'topics_with_message_count')
    topics = []
    for entry in (metadata or {}).get('topics_with_message_count') or []:
        try:
            topic = entry['topic_metadata']
            qos = topic.get('offered_qos_profiles') or []
            qos = yaml.safe_load(qos) or [] if isinstance(qos, str) else qos
            count = entry['message_count'] if path is not None else entry.get('message_count')
            if not isinstance(topic['name'], str) or not isinstance(topic['type'], str) \
                    or not isinstance(qos, list) or not isinstance(count, (int, type(None))):
                raise TypeError(topic)
            topics.append(ListedTopic(topic['name'], topic['type'], count, qos,
                                      str(topic.get('type_description_hash', ''))))
        except KeyError as err:
            if path is not None:
                raise BagError(f'{path / FILE_NAME} is not a valid rosbag2 metadata.yaml: '
                               f'it lacks {err.args[0]}') from None
        except (TypeError, AttributeError, yaml.YAMLError):
            if path is not None:
                raise BagError(f'{path / FILE_NAME} is not a valid rosbag2 metadata.yaml: '
                               'a field has the wrong type') from None
    return topics


def known_topics(metadata: dict[str, Any] | None) -> set[str] | None:
    """Return the topic names metadata.yaml lists, None when it lists none."""
    return {topic.name for topic in listed_topics(metadata)} or None


def listed_files(metadata: dict[str, Any], path: Path) -> list[str]:
    """Return the file names ``relative_file_paths`` lists; raise BagError if it is not a list."""
    names = metadata.get('relative_file_paths')
    if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
        raise BagError(f'{path / FILE_NAME} is not a valid rosbag2 metadata.yaml: '
                       'relative_file_paths must be a list of file names')
    return names


def file_message_count(metadata: dict[str, Any], file_name: str) -> int | None:
    """Messages metadata.yaml says ``file_name`` holds, None when it does not say."""
    for entry in metadata.get('files') or []:
        if isinstance(entry, dict) and entry.get('path') == file_name:
            count = entry.get('message_count')
            return count if isinstance(count, int) else None
    names = metadata.get('relative_file_paths')
    count = metadata.get('message_count')
    if names == [file_name] and isinstance(count, int):
        return count
    return None

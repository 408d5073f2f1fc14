"""Message definitions (``ros2msg`` schema text) and type hashes, as Jazzy rosbag2 makes them."""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path
import re
import sys

from qref_ros.bag.errors import BagError

DELIMITER = '=' * 80 + '\n'
MAX_DEPTH = 50
PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string',
})
# The field-type regex of rosbag2_cpp's local_message_definition_source.cpp.
FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+', re.ASCII)
_NAME = '[a-zA-Z][a-zA-Z0-9_]*'
TYPE_NAME_RE = re.compile(f'^({_NAME})/(?:({_NAME})/)?({_NAME})$')


def split_type(msgtype: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into (package, namespace, type)."""
    match = TYPE_NAME_RE.match(msgtype)
    if match is None:
        raise BagError(f'message type {msgtype!r} is not of the form pkg/msg/Type')
    pkg, namespace, name = match.groups()
    return pkg, namespace or 'msg', name


def normalize_type(msgtype: str) -> str:
    """Return the ``pkg/msg/Type`` spelling of a type name."""
    return '/'.join(split_type(msgtype))


def _share_dirs(pkg: str) -> list[Path]:
    """Candidate share directories of a package: the ament index first, then sys.prefix."""
    dirs = []
    if os.environ.get('AMENT_PREFIX_PATH'):
        try:
            from ament_index_python.packages import get_package_share_directory
            dirs.append(Path(get_package_share_directory(pkg)))
        except (ImportError, LookupError, ValueError):
            pass
    dirs.append(Path(sys.prefix) / 'share' / pkg)
    return dirs


def find_definition_file(msgtype: str, suffix: str = '.msg') -> Path:
    """
    Return the installed ``.msg`` (or other suffix) file of a type.

    Raises BagError: no installed file; the message names the type and the places looked in.
    """
    pkg, namespace, name = split_type(msgtype)
    tried = []
    for share in _share_dirs(pkg):
        path = share / namespace / f'{name}{suffix}'
        if path.is_file():
            return path
        tried.append(str(path))
    raise BagError(
        f'no {suffix} definition of {msgtype!r} found (looked in {", ".join(tried)}); '
        f'install the package {pkg!r} or set AMENT_PREFIX_PATH')


def _dependencies(text: str, pkg: str) -> list[str]:
    """Field types that are not primitive, spelled as written (bare names get ``pkg/``), sorted."""
    deps = set()
    for match in FIELD_TYPE_RE.finditer(text):
        name = match.group(1)
        if name in PRIMITIVE_TYPES:
            continue
        deps.add(name if '/' in name else f'{pkg}/{name}')
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def _msg_text(msgtype: str) -> str:
    return find_definition_file(msgtype).read_text(encoding='utf-8')


@functools.lru_cache(maxsize=None)
def message_definition(msgtype: str) -> str:
    """
    Return the full ``ros2msg`` text of a type, byte for byte as Jazzy rosbag2 writes it.

    The type's ``.msg`` text verbatim, then each dependency once, depth first in sorted order,
    after a line of 80 ``=`` and ``MSG: <name as written in the field>``.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'definition of {msgtype!r} nests deeper than {MAX_DEPTH} levels')
        text = _msg_text(name)
        parts = [text]
        for dep in _dependencies(text, split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                parts.append(f'\n{DELIMITER}MSG: {dep}\n')
                parts.append(append(dep, depth - 1))
        return ''.join(parts)

    return append(msgtype, MAX_DEPTH)


@functools.lru_cache(maxsize=None)
def type_hash(msgtype: str) -> str:
    """
    Return the ``RIHS01_...`` hash of a type from the ``.json`` beside its ``.msg``.

    Returns an empty string (what rosbag2 records when it does not know) if there is no
    ``.json`` file; raises BagError if the file exists but has no entry for the type.
    """
    full = normalize_type(msgtype)
    try:
        path = find_definition_file(full, '.json')
    except BagError:
        return ''
    try:
        hashes = json.loads(path.read_text(encoding='utf-8'))['type_hashes']
        return next(h['hash_string'] for h in hashes if h['type_name'] == full)
    except (ValueError, KeyError, TypeError, StopIteration):
        raise BagError(f'{path} has no type hash for {full!r}') from None

"""The run description a bag carries (core.description): read from metadata.yaml or the MCAP."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Optional

from qref_ros.bag import metadata as meta
from qref_ros.bag.errors import BagError, shown
from qref_ros.bag.reader import bag_files
from qref_ros.core.description import KEY, OUTCOME_KEY, RunDescription, RunOutcome


def description_text(path: str | os.PathLike[str], key: str = KEY) -> Optional[str]:
    """
    Return the JSON text a bag stores under ``key`` (its run description), None without it.

    metadata.yaml's ``custom_data`` first; when that is missing (a bag cut before its
    metadata.yaml was rewritten, or copied without it), the last MCAP metadata record named
    ``key``.
    """
    found = bag_files(path)
    custom = (found.metadata or {}).get('custom_data') if found.metadata else None
    if isinstance(custom, dict) and isinstance(custom.get(key), str):
        return str(custom[key])
    from mcap.reader import make_reader

    text = None
    for file in found.files:
        try:
            with open(file, 'rb') as stream:
                for record in make_reader(stream).iter_metadata():
                    if record.name == key and isinstance(record.metadata.get(key), str):
                        text = record.metadata[key]
        except Exception:  # noqa: B902 - a damaged file: nothing from it
            continue
    return text


def bag_outcome(path: str | os.PathLike[str]) -> Optional[RunOutcome]:
    """Return what a bag's recording wrote and why it ended; None when it does not say."""
    text = description_text(path, OUTCOME_KEY)
    if text is None:
        return None
    try:
        return RunOutcome.from_json(text)
    except ValueError:
        return None


def bag_description(path: str | os.PathLike[str]) -> Optional[RunDescription]:
    """Return a bag's run description, None when it has none; BagError when it is invalid."""
    text = description_text(path)
    if text is None:
        return None
    try:
        return RunDescription.from_json(text)
    except (ValueError, TypeError) as error:
        raise BagError(f'bag {shown(Path(path))}: its run description ({meta.FILE_NAME} '
                       f'custom_data {KEY}) is not valid: {error}') from None


def description_mapping(path: str | os.PathLike[str]) -> Optional[Any]:
    """Return the description as decoded JSON (what ``qref bag-info --json`` shows)."""
    text = description_text(path)
    return None if text is None else json.loads(text)

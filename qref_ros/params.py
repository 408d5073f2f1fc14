"""ROS 2 parameter files (``/**: ros__parameters: …``) read without ROS, for the CLI."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Dict

import yaml

PAPER_CONFIG_DIR = Path(__file__).resolve().parents[1] / 'config'
"""The paper parameter files of a source checkout (installed under share/qref_ros/config)."""


def load_parameter_file(path: str | Path) -> Dict[str, Any]:
    """
    Return the parameters of a ROS 2 parameter file, wildcard section first.

    Sections for named nodes are merged after ``/**`` in file order. Raises ValueError naming
    the file and what is wrong with it.
    """
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as error:
        raise ValueError(f'config = {str(path)!r} cannot be read: {error.strerror}') from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        reason = str(error).splitlines()[0]
        raise ValueError(f'config = {str(path)!r} is not valid YAML: {reason}') from None
    if not isinstance(document, dict) or not document:
        raise ValueError(f'config = {str(path)!r} is not allowed: must map node names to '
                         "'ros__parameters' (a ROS 2 parameter file)")
    merged: Dict[str, Any] = {}
    for node in sorted(document, key=lambda name: name != '/**'):
        section = document[node]
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
            raise ValueError(f'config = {str(path)!r} is not allowed: section {node!r} has no '
                             "'ros__parameters' mapping")
        merged.update(section['ros__parameters'])
    return merged

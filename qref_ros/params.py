"""
ROS 2 parameter files (``/**: ros__parameters: …``) read without ROS, by ROS's number rules.

One YAML rule everywhere: a plain scalar that C's strtod reads whole is a double, as
rcl_yaml_param_parser reads it, so ``1e3`` is 1000.0 here too (PyYAML's YAML 1.1 rules alone
would make it the string '1e3').
"""
from __future__ import annotations

from pathlib import Path
import re
from typing import Any, Dict

import yaml

PAPER_CONFIG_DIR = Path(__file__).resolve().parents[1] / 'config'
"""The paper parameter files of a source checkout (installed under share/qref_ros/config)."""


class RosYamlLoader(yaml.SafeLoader):
    """SafeLoader that also reads exponent-only floats (``1e3``, ``-2E-4``) as numbers."""


RosYamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$'),
    list('-+0123456789.'))


def load_yaml(path: str | Path, what: str = 'config') -> Any:
    """
    Return the YAML document of a file, read by ROS's rules; ValueError naming the file.

    ``what`` is the option or parameter the user gave the file as (in the error line).
    """
    name = str(path)
    try:
        text = Path(path).read_bytes().decode('utf-8')
    except UnicodeDecodeError as error:
        raise ValueError(f'{what} = {name!r} is not allowed: not UTF-8 text (byte '
                         f'{error.start})') from None
    except IsADirectoryError:
        raise ValueError(f'{what} = {name!r} is not allowed: it is a directory, not a YAML '
                         'file') from None
    except OSError as error:
        raise ValueError(f'{what} = {name!r} cannot be read: {error.strerror}') from None
    try:
        return yaml.load(text, Loader=RosYamlLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as error:
        reason = str(error).splitlines()[0]
        raise ValueError(f'{what} = {name!r} is not valid YAML: {reason}') from None
    except RecursionError:
        raise ValueError(f'{what} = {name!r} is not allowed: nested too deeply to be a '
                         'parameter file') from None


def load_parameter_file(path: str | Path) -> Dict[str, Any]:
    """
    Return the parameters of a ROS 2 parameter file, wildcard section first.

    Sections for named nodes are merged after ``/**`` in file order. Raises ValueError naming
    the file and what is wrong with it.
    """
    document = load_yaml(path)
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

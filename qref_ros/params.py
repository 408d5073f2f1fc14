"""
YAML files read by ROS's rules: ROS 2 parameter files (``/**: ros__parameters: …``) and others.

One YAML rule everywhere, ROS's (rcl_yaml_param_parser): a plain scalar is a bool (true/false,
yes/no, on/off, y/n in their capitalisations), else an integer (C strtoll, base 0: 0x1f, 017
octal), else a double (C strtod: 1e-3, .5, inf, nan; out of range stays a string), else a
string; quoted scalars are strings; an empty value is null; a duplicate key is refused.
PyYAML's safe_load (YAML 1.1) differs: it reads ``1e-3`` as the string '1e-3'.
"""
from __future__ import annotations

import math
from pathlib import Path
import re
import sys
from typing import Any, Dict, Optional

import yaml

PAPER_CONFIG_DIR = Path(__file__).resolve().parents[1] / 'config'
"""The paper parameter files of a source checkout (installed under share/qref_ros/config)."""
SHARE_CONFIG_DIR = Path(sys.prefix) / 'share' / 'qref_ros' / 'config'
"""Where an install (and `make venv`) puts them."""


def find_config(name: str | Path) -> Path:
    """
    Find the parameter file ``name``: a path, or the name of an installed one (paper_fig3).

    A path that exists wins; else ``name`` or ``name.yaml`` in the checkout's config/ or the
    installed share/qref_ros/config; else ``name`` itself (the reader then says it is not
    there).
    """
    path = Path(name)
    if path.exists():
        return path
    for folder in (PAPER_CONFIG_DIR, SHARE_CONFIG_DIR):
        for candidate in (folder / path, folder / f'{path}.yaml'):
            if path.parent == Path('.') and candidate.is_file():
                return candidate
    return path


_TRUE = frozenset('y Y yes Yes YES true True TRUE on On ON'.split())
_FALSE = frozenset('n N no No NO false False FALSE off Off OFF'.split())
_INTEGER = re.compile(r'[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_DECIMAL = re.compile(r'[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|inf(inity)?|nan)',
                      re.IGNORECASE)
_HEX_FLOAT = re.compile(r'[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                        r'([pP][+-]?\d+)?')
_YAML_INF = re.compile(r'[+-]?\.(inf|Inf|INF)')
_YAML_NAN = re.compile(r'\.(nan|NaN|NAN)')
_INT64 = 2 ** 63
_SMALLEST_NORMAL = sys.float_info.min


def ros_scalar(text: str) -> Any:
    """
    Type of an unquoted YAML scalar as ROS 2's parameter parser gives it.

    rcl_yaml_param_parser tries bool words, then strtoll (base 0, whole text), then YAML's
    .inf/.nan spellings, then strtod (whole text, refused on ERANGE: overflow and underflow),
    and else keeps the string.
    """
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    if _INTEGER.fullmatch(text):
        digits = text.lstrip('+-')
        base = 16 if digits[:2] in ('0x', '0X') else 8 if digits.startswith('0') else 10
        value = int(digits, base) * (-1 if text.startswith('-') else 1)
        if -_INT64 <= value < _INT64:
            return value
    number: Optional[float] = None
    if _YAML_INF.fullmatch(text):
        return -math.inf if text.startswith('-') else math.inf
    if _YAML_NAN.fullmatch(text):
        return math.nan
    if _DECIMAL.fullmatch(text):
        number = float(text)
        mantissa = re.sub(r'[eE].*', '', text).strip('+-.0')
        if math.isinf(number) and 'inf' not in text.lower():
            return text  # strtod overflow (ERANGE)
        if mantissa and 'n' not in text.lower() and abs(number) < _SMALLEST_NORMAL:
            return text  # strtod underflow (ERANGE)
    elif _HEX_FLOAT.fullmatch(text):
        number = float.fromhex(text)
    return text if number is None else number


class RosYamlLoader(yaml.SafeLoader):
    """PyYAML loader whose plain scalars follow ``ros_scalar``; duplicate keys are refused."""


RosYamlLoader.yaml_implicit_resolvers = {}


def _construct_scalar(loader: RosYamlLoader, node: yaml.ScalarNode) -> Any:
    value = loader.construct_scalar(node)
    if node.style is not None:
        return value  # quoted: a string, as in ROS
    return None if value == '' else ros_scalar(value)


def _construct_mapping(loader: RosYamlLoader, node: yaml.MappingNode) -> Dict[Any, Any]:
    loader.flatten_mapping(node)
    out: Dict[Any, Any] = {}
    for key_node, value_node in node.value:
        # Keys are names, never typed (a key ``y`` stays 'y').
        key = (key_node.value if isinstance(key_node, yaml.ScalarNode)
               else loader.construct_object(key_node, deep=True))
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f'duplicate key {key!r}', key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=True)
    return out


RosYamlLoader.add_constructor('tag:yaml.org,2002:str', _construct_scalar)
RosYamlLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def parse_yaml(text: str, source: str) -> Any:
    """Parse ``text`` with the ROS scalar rule; raise ValueError naming ``source``."""
    try:
        return yaml.load(text, Loader=RosYamlLoader)
    except yaml.YAMLError as error:
        reason = ' '.join(str(error).split())
        raise ValueError(f'{source} is not valid YAML: {reason}') from None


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
        return parse_yaml(text, f'{what} = {name!r}')
    except RecursionError:
        raise ValueError(f'{what} = {name!r} is not allowed: nested too deeply to be a '
                         'parameter file') from None


def load_parameter_file(path: str | Path) -> Dict[str, Any]:
    """
    Return the parameters of a ROS 2 parameter file, wildcard section first.

    Sections for named nodes are merged after ``/**`` in file order. Raises ValueError naming
    the file and what is wrong with it.
    """
    document = load_yaml(find_config(path))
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

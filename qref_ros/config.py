"""
YAML files read by ROS's rules: ROS 2 parameter files (``/**: ros__parameters: …``) and others.

One YAML rule everywhere: a plain (unquoted) scalar is typed as rcl_yaml_param_parser types
it, and so as the nodes read the same file with ``--params-file``: ``y``/``yes``/``on``/``true``
(and their capitalised forms) are booleans; what C's strtol reads whole without overflow is an
integer (``0x10`` is 16, ``010`` is 8); what strtod reads whole without overflow or underflow
is a double (``1e3`` is 1000.0; ``.nan`` and ``.inf`` too); anything else, ``~``, ``null``,
``1_000``, ``1e400`` and dates included, is a string. Quoted scalars are strings. An empty
value is an error, as rcl makes it. PyYAML's YAML 1.1 rules alone would differ on most of
these (``1e3`` would be a string, ``~`` null, ``1_000`` an integer).
"""
from __future__ import annotations

import math
from pathlib import Path
import re
import sys
from typing import Any, Dict, Hashable, List, Optional, Union

from qref_ros.checks import refuse
import yaml

PACKAGE = 'qref_ros'
SOURCE_CONFIG_DIR = Path(__file__).resolve().parents[1] / 'config'
"""config/ of a source checkout (what an editable install, ``make venv``, runs from)."""


def config_dirs() -> List[Path]:
    """
    Return where the package's config files are, in the order they are looked for.

    The source checkout's config/ when there is one, then the installed
    ``share/qref_ros/config``: the ament index's (a colcon install, AMENT_PREFIX_PATH), else
    this Python's prefix (a pip install, the venv).
    """
    dirs = [SOURCE_CONFIG_DIR]
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory(PACKAGE)) / 'config')
    except (ImportError, LookupError, OSError, ValueError):
        pass  # not on the ament index (no AMENT_PREFIX_PATH, or not installed there)
    dirs.append(Path(sys.prefix) / 'share' / PACKAGE / 'config')
    return [d for i, d in enumerate(dirs) if d.is_dir() and d not in dirs[:i]]


def find_config(name: str | Path, folder: str = '') -> Path:
    """
    Find the config file ``name``: a path, or the name of one the package ships (paper_fig3).

    A path that exists wins; else ``name`` or ``name.yaml`` in ``folder`` (e.g. ``imu``) of
    the first of ``config_dirs()`` that has it; else ``name`` itself (the reader then says
    it is not there).
    """
    path = Path(name)
    if path.exists() or path.parent != Path('.'):
        return path
    for directory in config_dirs():
        for candidate in (directory / folder / path, directory / folder / f'{path}.yaml'):
            if candidate.is_file():
                return candidate
    return path


TRUE_WORDS = frozenset('Y y yes Yes YES true True TRUE on On ON'.split())
FALSE_WORDS = frozenset('N n no No NO false False FALSE off Off OFF'.split())
SPECIAL_DOUBLES = {f'{sign}.{word}': float(f'{"-" if sign == "-" else ""}{value}')
                   for sign in ('', '+', '-') for word, value in (
                       ('inf', 'inf'), ('Inf', 'inf'), ('INF', 'inf'))}
SPECIAL_DOUBLES.update({'.nan': math.nan, '.NaN': math.nan, '.NAN': math.nan})
_STRTOL = re.compile(r'([+-]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_STRTOD_DECIMAL = re.compile(r'[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?')
_STRTOD_HEX = re.compile(r'[+-]?0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                         r'(?:[pP][+-]?[0-9]+)?')
_STRTOD_WORD = re.compile(r'[+-]?(?:inf|infinity|nan)', re.IGNORECASE)
INT64 = (-2 ** 63, 2 ** 63 - 1)
TAGS = {bool: '!ros/bool', int: '!ros/integer', float: '!ros/double'}


def ros_integer(text: str) -> Optional[int]:
    """Return ``text`` as C's ``strtol(text, &end, 0)`` reads it whole; None if it does not."""
    found = _STRTOL.fullmatch(text)
    if found is None:
        return None
    sign, digits = found.groups()
    if digits[:2] in ('0x', '0X'):
        value = int(digits, 16)
    elif len(digits) > 1 and digits[0] == '0':
        value = int(digits, 8)
    else:
        value = int(digits)
    value = -value if sign == '-' else value
    return value if INT64[0] <= value <= INT64[1] else None  # ERANGE: not an integer


def ros_double(text: str) -> Optional[float]:
    """Return ``text`` read as C's ``strtod`` reads it whole without ERANGE, None otherwise."""
    if text in SPECIAL_DOUBLES:
        return SPECIAL_DOUBLES[text]
    if _STRTOD_WORD.fullmatch(text):
        return float(text)
    if _STRTOD_DECIMAL.fullmatch(text):
        value = float(text)
        mantissa = text.lstrip('+-').split('e')[0].split('E')[0]
    elif _STRTOD_HEX.fullmatch(text):
        sign = '-' if text[0] == '-' else ''
        body = text.lstrip('+-')
        body = body if re.search('[pP]', body) else body + 'p0'
        try:
            value = float.fromhex(sign + body)
        except OverflowError:
            return None
        mantissa = re.split('[pP]', body[2:])[0]
    else:
        return None
    if math.isinf(value):
        return None  # overflow: ERANGE
    if abs(value) < sys.float_info.min and mantissa.strip('0.') != '':
        return None  # underflow to a subnormal or zero: ERANGE
    return value


def ros_scalar(text: str) -> Union[bool, int, float, str]:
    """Return the value of a plain scalar as ROS types it (module docstring)."""
    if text in TRUE_WORDS or text in FALSE_WORDS:
        return text in TRUE_WORDS
    for read in (ros_integer, ros_double):
        value = read(text)
        if value is not None:
            return value
    return text


class _NoValue(yaml.YAMLError):
    """An empty plain scalar: rcl refuses the file ("No value at line N")."""


class RosYamlLoader(yaml.SafeLoader):
    """SafeLoader that types plain scalars as rcl does and keeps mapping keys as text."""

    def resolve(self, kind: Any, value: Any, implicit: Any) -> str:
        """Tag a plain scalar by ROS's rules; everything else as YAML does."""
        if kind is yaml.ScalarNode and implicit[0]:
            if value == '':
                return '!ros/empty'
            return TAGS.get(type(ros_scalar(value)), 'tag:yaml.org,2002:str')
        return super().resolve(kind, value, implicit)

    def construct_mapping(self, node: Any, deep: bool = False) -> Dict[Hashable, Any]:
        """Build a mapping whose keys are the text written (rcl's names are strings)."""
        if isinstance(node, yaml.MappingNode):
            for key_node, _ in node.value:
                if isinstance(key_node, yaml.ScalarNode):
                    key_node.tag = 'tag:yaml.org,2002:str'
        return super().construct_mapping(node, deep=deep)


def _construct_ros(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> Any:
    return ros_scalar(loader.construct_scalar(node))


def _construct_empty(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> Any:
    raise _NoValue(f'no value at line {node.start_mark.line + 1}')


for _tag in TAGS.values():
    RosYamlLoader.add_constructor(_tag, _construct_ros)
RosYamlLoader.add_constructor('!ros/empty', _construct_empty)


def _decode(data: bytes) -> str:
    """Decode as libyaml does: UTF-8 (a BOM allowed), or UTF-16 with its BOM."""
    if data.startswith((b'\xff\xfe', b'\xfe\xff')):
        return data.decode('utf-16')
    return data.decode('utf-8-sig')


class _DataLoader(RosYamlLoader):
    """The same scalars for data files of our own (IMU error files): empty is null, no twins."""

    def construct_mapping(self, node: Any, deep: bool = False) -> Dict[Hashable, Any]:
        """Build the mapping; a key given twice is refused (a parameter file keeps the last)."""
        if isinstance(node, yaml.MappingNode):
            keys = [k.value for k, _ in node.value if isinstance(k, yaml.ScalarNode)]
            twice = next((k for i, k in enumerate(keys) if k in keys[:i]), None)
            if twice is not None:
                raise yaml.constructor.ConstructorError(
                    None, None, f'duplicate key {twice!r}', node.start_mark)
        return super().construct_mapping(node, deep=deep)


_DataLoader.add_constructor('!ros/empty', lambda loader, node: None)


def parse_yaml(text: str, source: str) -> Any:
    """
    Parse a data file's ``text`` by the same scalar rule; raise ValueError naming ``source``.

    Unlike a parameter file, an empty value is allowed there and means null (``accelerometer:``
    in an IMU error file: no errors for that sensor), and a key given twice is refused.
    """
    try:
        return yaml.load(text, Loader=_DataLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as error:
        reason = ' '.join(str(error).split())
        raise ValueError(f'{source} is not valid YAML: {reason}') from None


def load_yaml(path: str | Path, what: str = '--config') -> Any:
    """
    Return the YAML document of a file, read by ROS's rules; ValueError naming the file.

    ``what`` is the option or parameter the user gave the file as (in the error line).
    """
    name = str(path)
    try:
        text = _decode(Path(path).read_bytes())
    except UnicodeDecodeError as error:
        raise refuse(what, name, f'not UTF-8 text (byte {error.start})') from None
    except IsADirectoryError:
        raise refuse(what, name, 'it is a directory, not a YAML file') from None
    except OSError as error:
        raise ValueError(f'{what} = {name!r} cannot be read: {error.strerror}') from None
    try:
        return yaml.load(text, Loader=RosYamlLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as error:
        reason = str(error).splitlines()[0]
        raise ValueError(f'{what} = {name!r} is not valid YAML: {reason}') from None
    except RecursionError:
        raise refuse(what, name, 'nested too deeply to be a parameter file') from None


def load_parameter_file(path: str | Path, what: str = '--config') -> Dict[str, Any]:
    """
    Return the parameters of a ROS 2 parameter file, wildcard section first.

    Sections for named nodes are merged after ``/**`` in file order. Raises ValueError naming
    the file and what is wrong with it.
    """
    document = load_yaml(find_config(path), what)
    if not isinstance(document, dict) or not document:
        raise refuse(what, str(path),
                     "must map node names to 'ros__parameters' (a ROS 2 parameter file)")
    merged: Dict[str, Any] = {}
    for node in sorted(document, key=lambda name: name != '/**'):
        section = document[node]
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
            raise refuse(what, str(path), f"section {node!r} has no 'ros__parameters' mapping")
        merged.update(section['ros__parameters'])
    return merged

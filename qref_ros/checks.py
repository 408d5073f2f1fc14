"""Checks of user-given values: one ValueError naming the parameter, the value and the rule."""
from __future__ import annotations

import array
import math
import numbers
import os
from pathlib import Path
import re
from typing import Mapping, Optional

import numpy as np


def show(value: object) -> str:
    """Show a value as a user wrote it: plain numbers (no ``np.float64(…)``), quoted text."""
    if isinstance(value, (bool, np.bool_)) or value is None:
        return repr(bool(value)) if value is not None else repr(value)
    if isinstance(value, numbers.Integral):
        return repr(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        return '[' + ', '.join(show(v) for v in list(value)) + ']'
    if isinstance(value, os.PathLike):
        return repr(os.fspath(value))
    return repr(value)


def refuse(name: str, value: object, rule: str) -> ValueError:
    """Return the error ``name = value is not allowed: rule``."""
    return ValueError(f'{name} = {show(value)} is not allowed: {rule}')


def relabel(error: ValueError, labels: Mapping[str, str]) -> ValueError:
    """
    Return ``error`` with each ``name = `` it starts with spelled as the user gave it.

    Refusals read ``name = value is not allowed: …`` (``refuse``); a refusal of two values
    joins them with ``, ``. Only those places are renamed, so a name inside the rule
    (``… steps of dt = 0.1 s``) stays as it is. ``labels`` maps a name to its spelling,
    e.g. ``{'dt': '--dt'}``.
    """
    names = [re.escape(name) for name in sorted(labels, key=len, reverse=True)
             if labels[name] != name]
    if not names:
        return error
    pattern = re.compile(r'(^|, )(' + '|'.join(names) + r') = ')
    text = pattern.sub(lambda m: f'{m.group(1)}{labels[m.group(2)]} = ', str(error))
    return ValueError(text)


def finite_real(name: str, value: object) -> float:
    """Return ``value`` as float, or raise ValueError naming the parameter and the rule."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise refuse(name, value, 'must be a finite real number')
    try:
        result = float(value)
    except OverflowError:  # an integer beyond a double's range
        raise refuse(name, value, 'must be a finite real number') from None
    if not math.isfinite(result):
        raise refuse(name, value, 'must be a finite real number')
    return result


def positive(name: str, value: object, unit: str = 's') -> float:
    """Return ``value`` as a finite float > 0, or raise ValueError naming the parameter."""
    result = finite_real(name, value)
    if result <= 0.0:
        raise refuse(name, value, f'must be > 0 {unit}'.rstrip())
    return result


def count(name: str, value: object, low: int = 0) -> int:
    """Return ``value`` as an int >= ``low``, or raise ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise refuse(name, value, f'must be an integer >= {low}')
    return int(value)


def _writable(path: Path) -> bool:
    return os.access(path, os.W_OK | os.X_OK, effective_ids=os.access in os.supports_effective_ids)


def _nearest_existing(path: Path) -> Path:
    """
    Return ``path`` or its nearest ancestor that exists.

    Not normalised: in ``a_file/../x`` the ancestor found is ``a_file``, as the kernel sees it.
    """
    for candidate in (path, *path.parents):
        if os.path.lexists(candidate):
            return candidate
    return Path(os.curdir)


def _shown(path: Path) -> str:
    """Return a path as given, resolved when that names nothing ('.', '..')."""
    return f'{path} ({path.resolve()})' if path.name in ('', '.', '..') else str(path)


def directory_problem(path: Path) -> Optional[str]:
    """
    Tell why a directory could not be created or written at ``path``; None when it could.

    Nothing is created: an existing ``path`` must be a writable directory; otherwise its
    nearest existing ancestor must be one (every missing level is then created in it).
    """
    if os.path.lexists(path):
        if not path.is_dir():
            return 'it exists and is not a directory'
        return None if _writable(path) else 'it is a directory that is not writable'
    ancestor = _nearest_existing(path)
    if not ancestor.is_dir():
        return f'it cannot be created: {_shown(ancestor)} is not a directory'
    if not _writable(ancestor):
        return f'it cannot be created: {_shown(ancestor)} is not writable'
    return None


def output_directory(name: str, path: os.PathLike[str] | str) -> Path:
    """Return ``path`` when a directory can be created or written there; else ValueError."""
    problem = directory_problem(Path(path))
    if problem:
        raise refuse(name, os.fspath(path), problem)
    return Path(path)


def output_file(name: str, path: os.PathLike[str] | str) -> Path:
    """
    Return ``path`` when a file can be written there (its directory exists and is writable).

    An existing regular file may be replaced; a directory, a missing or unwritable folder is
    refused. Nothing is created.
    """
    target = Path(path)
    if target.is_dir() or (os.path.lexists(target) and not target.is_file()):
        raise refuse(name, os.fspath(path), 'it exists and is not a regular file')
    folder = target.parent
    if os.path.lexists(folder) and not folder.is_dir():
        raise refuse(name, os.fspath(path), f'{_shown(folder)} is not a directory')
    if not folder.is_dir():
        raise refuse(name, os.fspath(path), f'its directory {_shown(folder)} does not exist')
    if not _writable(folder):
        raise refuse(name, os.fspath(path), f'its directory {_shown(folder)} is not writable')
    return target

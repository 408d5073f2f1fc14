"""
Checks of user-given values, and the one way a value is refused (``Refusal``).

Every check of the package raises a Refusal: the name as the user gave it, the value, and what
is allowed, formatted in one place (``name = value is not allowed: rule``). A front end that
spells a name otherwise (``dt`` is ``--dt`` on the command line, or a key of a --config file)
renames the refusal (``named``, ``within``); no message is ever parsed or rewritten.
"""
from __future__ import annotations

import array
import math
import numbers
import os
from pathlib import Path
import tempfile
from typing import Any, Mapping, Optional, Tuple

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


NO_VALUE = object()
"""A refusal that names no value: ``name is not allowed: rule`` (e.g. an option with another)."""


class Refusal(ValueError):
    """
    A value that is not allowed: ``name = value is not allowed: rule``.

    A ValueError, so code that catches ValueError still catches it. ``shown`` replaces the
    value's text where the user's own text is exact (a number as typed); ``source`` says where
    the name lives (``--config 'fig.yaml'``, a file read as an IMU description); ``also``
    holds the other values of a refusal of several together (``xi = 0.5, eta = 0.8 is not
    allowed: …``).
    """

    def __init__(self, name: str, value: object = NO_VALUE, rule: str = '', *,
                 shown: Optional[str] = None, source: str = '',
                 also: Tuple[Tuple[str, object], ...] = ()) -> None:
        super().__init__(name, rule)
        self.name, self.value, self.rule = name, value, rule
        self.shown, self.source, self.also = shown, source, tuple(also)

    def __str__(self) -> str:
        """Return the refusal as one line."""
        if self.shown is not None:
            head = f'{self.name} = {self.shown}'
        elif self.value is NO_VALUE:
            head = self.name
        else:
            head = f'{self.name} = {show(self.value)}'
        head += ''.join(f', {name} = {show(value)}' for name, value in self.also)
        line = f'{head} is not allowed: {self.rule}'
        return f'{self.source}: {line}' if self.source else line

    def __reduce__(self) -> Tuple[Any, ...]:
        """Pickle every field (a refusal may cross a process pool)."""
        return _rebuild, (self.name, self.value, self.rule, self.shown, self.source,
                          self.also)

    def named(self, labels: Mapping[str, str]) -> Refusal:
        """Return this refusal with its names as ``labels`` spell them (``dt`` → ``--dt``)."""
        return _rebuild(labels.get(self.name, self.name), self.value, self.rule, self.shown,
                        self.source, tuple((labels.get(n, n), v) for n, v in self.also))

    def within(self, source: str) -> Refusal:
        """Return this refusal said of ``source`` (a file and the key in it)."""
        return _rebuild(self.name, self.value, self.rule, self.shown, source, self.also)


def _rebuild(name: str, value: object, rule: str, shown: Optional[str], source: str,
             also: Tuple[Tuple[str, object], ...] = ()) -> Refusal:
    return Refusal(name, value, rule, shown=shown, source=source, also=also)


def refuse(name: str, value: object, rule: str, shown: Optional[str] = None) -> Refusal:
    """Return the refusal ``name = value is not allowed: rule``."""
    return Refusal(name, value, rule, shown=shown)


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
    """
    Tell whether entries can be created in the directory ``path``.

    Permissions first; then, because they do not tell for root, a read-only mount or a
    pseudo file system (/proc, /sys), a directory is made there and removed at once, and the
    directory's access and modification times are put back as they were.
    """
    if not os.access(path, os.W_OK | os.X_OK,
                     effective_ids=os.access in os.supports_effective_ids):
        return False
    try:
        times = os.stat(path)
        os.rmdir(tempfile.mkdtemp(prefix='.qref-write-probe-', dir=path))
    except OSError:
        return False
    try:
        os.utime(path, ns=(times.st_atime_ns, times.st_mtime_ns))
    except OSError:
        pass  # the probe is gone; only its timestamp stays
    return True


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

    An existing ``path`` must be a writable directory; otherwise its nearest existing
    ancestor must be one (every missing level is then created in it). Nothing is left behind
    (``_writable`` makes and removes a probe directory).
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


def named_path(name: str, text: str) -> Path:
    """Return the path the user named as ``name``; an empty or blank one is refused."""
    if not str(text).strip():
        raise refuse(name, text, 'must name a path (it is empty)')
    return Path(text)


def output_directory(name: str, path: os.PathLike[str] | str) -> Path:
    """Return ``path`` when a directory can be created or written there; else ValueError."""
    problem = directory_problem(named_path(name, os.fspath(path)))
    if problem:
        raise refuse(name, os.fspath(path), problem)
    return Path(path)


def output_file(name: str, path: os.PathLike[str] | str) -> Path:
    """
    Return ``path`` when a file can be written there (its directory exists and is writable).

    An existing regular file may be replaced; a directory, a missing or unwritable folder is
    refused. Nothing is created.
    """
    target = named_path(name, os.fspath(path))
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

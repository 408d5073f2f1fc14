"""The one exception type of the bag package, and how its messages name paths."""

from __future__ import annotations

import os
from pathlib import Path


class BagError(ValueError):
    """A bag cannot be written, read or repaired; the message says why and what to do."""


def shown(path: str | os.PathLike[str]) -> str:
    """Return a path as the user gave it, resolved when that names nothing ('.', '..')."""
    path = Path(path)
    if path.name in ('', '.', '..'):
        return f'{path} ({path.resolve()})'
    return str(path)

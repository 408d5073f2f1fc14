"""The one exception type of the bag package, and how its messages name paths."""

from __future__ import annotations

import os
from pathlib import Path


class BagError(ValueError):
    """A bag cannot be written, read or repaired; the message says why and what to do."""


class BagWriteFailed(BagError):
    """
    Writing a bag failed after it was accepted (a full disk, an I/O error): not bad input.

    The message says what is kept: a bag being recorded is closed with what is complete
    (the rest is lost; ``repair_bag`` completes its index), a repair leaves the original as it
    was.
    """


def shown(path: str | os.PathLike[str]) -> str:
    """Return a path as the user gave it, resolved when that names nothing ('.', '..')."""
    path = Path(path)
    if path.name in ('', '.', '..'):
        return f'{path} ({path.resolve()})'
    return str(path)

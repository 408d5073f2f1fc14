"""The one exception type of the bag package."""

from __future__ import annotations


class BagError(ValueError):
    """A bag cannot be written, read or repaired; the message says why and what to do."""

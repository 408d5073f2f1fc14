"""
A bag being written: its writer holds an flock on the MCAP file until it closes it or dies.

So a repair or an ``--overwrite`` in another process cannot move or delete a file that a
live recorder still writes (a repair would otherwise rename it to ``.damaged`` while the
recorder goes on writing into it). A recorder that was killed holds nothing: the kernel drops its
lock, and its cut bag can be repaired at once. Writers other than qref_ros take no such
lock, so their live bags are not recognised.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path


def hold_while_writing(fd: int) -> None:
    """Take the writer's lock on ``fd`` (best effort: where locks fail, recording goes on)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        pass


def being_written(path: Path) -> bool:
    """Whether a live writer holds ``path`` (False where it cannot be opened or locked)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)
    return False

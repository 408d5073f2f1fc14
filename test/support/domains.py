"""
ROS domains for tests: each test that starts nodes gets one no other running test has.

A domain is claimed by an exclusive lock on a file of its own in the system's temporary
directory, held by the test process while the test runs, so two suite runs on one machine
(or tests run side by side) never share one; the kernel drops the lock of a process that
dies. The search starts at a place spread by the process id, so concurrent runs seldom try
the same domain first. Domains are 1-101: never 0, where any ROS process without a
ROS_DOMAIN_ID talks, and never one whose ports can meet the ephemeral ones.
"""
from __future__ import annotations

from contextlib import contextmanager
import fcntl
import itertools
import os
from pathlib import Path
import tempfile
from typing import Dict, Iterator, Optional

from qref_ros.ros.environment import SAFE_DOMAIN_IDS

DOMAINS = range(1, SAFE_DOMAIN_IDS + 1)
LOCK_DIR = Path(tempfile.gettempdir()) / 'qref_ros-test-domains'
_held: Dict[int, int] = {}
_turn = itertools.count()


def claim() -> int:
    """Return a domain no other test holds; it stays this process's until ``release``."""
    LOCK_DIR.mkdir(exist_ok=True)
    start = (os.getpid() * 7 + next(_turn) * 37) % len(DOMAINS)
    for step in range(len(DOMAINS)):
        domain = DOMAINS[(start + step) % len(DOMAINS)]
        if domain in _held:
            continue
        fd = os.open(LOCK_DIR / f'{domain}.lock', os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        _held[domain] = fd
        return domain
    raise RuntimeError(f'every ROS domain {DOMAINS.start}-{DOMAINS.stop - 1} is held by a test')


def release(domain: int) -> None:
    """Give ``domain`` back (its nodes must be gone)."""
    fd = _held.pop(domain, None)
    if fd is not None:
        os.close(fd)


@contextmanager
def claimed() -> Iterator[int]:
    """Claim a domain for the block."""
    domain = claim()
    try:
        yield domain
    finally:
        release(domain)


def node_env(domain: Optional[int] = None, **extra: Optional[str]) -> Dict[str, str]:
    """
    Return the environment of a process on ``domain`` (None: this process's), host only.

    ``extra`` overrides; a None value removes the variable.
    """
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
    for name, value in extra.items():
        if value is None:
            env.pop(name, None)
        else:
            env[name] = value
    return env

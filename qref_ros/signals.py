"""
SIGINT and SIGTERM: the one interruption type and the one place that installs their handlers.

A command with nothing to finish lets the signal raise ``Interrupted`` where it lands
(``raising``). One that writes, or that talks to ROS (where an exception raised inside an
rclpy call would come out as a RuntimeError), only notes the signal (``noted``), stops at its
next safe point, completes what it writes and raises ``Interrupted`` saying what it kept. Node
processes note signals the same way and end their spin loop. Process-pool workers ignore
SIGINT (``ignore_interrupts``): the terminal's Ctrl-C reaches the whole process group, and the
command that owns the pool decides what is kept.
"""
from __future__ import annotations

from contextlib import contextmanager
import signal
import threading
from typing import Any, Callable, Dict, Iterator, List

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(BaseException):
    """
    A command was ended by SIGINT or SIGTERM; the message says what was kept.

    A BaseException, as KeyboardInterrupt is, so that no ``except Exception`` swallows it.
    """

    def __init__(self, signum: int, kept: str = 'nothing was written') -> None:
        self.signum = int(signum)
        self.kept = kept
        super().__init__(f'interrupted by {signal.Signals(self.signum).name}; {kept}')

    @property
    def exit_code(self) -> int:
        """128 + the signal number, as a shell reports it: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signum


def _raise(signum: int, frame: Any) -> None:
    raise Interrupted(signum)


@contextmanager
def _handlers(handler: Callable[[int, Any], None]) -> Iterator[None]:
    """Install ``handler`` for SIGINT and SIGTERM within (main thread only), then restore."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: Dict[int, Any] = {s: signal.signal(s, handler) for s in SIGNALS}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextmanager
def raising() -> Iterator[None]:
    """Within: SIGINT and SIGTERM raise Interrupted where they land."""
    with _handlers(_raise):
        yield


@contextmanager
def noted() -> Iterator[List[int]]:
    """Within: SIGINT and SIGTERM are only appended to the yielded list (checked by the caller)."""
    seen: List[int] = []
    with _handlers(lambda signum, frame: seen.append(signum)):
        yield seen


@contextmanager
def keeping(kept: str) -> Iterator[None]:
    """Within: an Interrupted raised says ``kept`` about what was kept."""
    try:
        yield
    except Interrupted as stop:
        raise Interrupted(stop.signum, kept) from None


def ignore_interrupts() -> None:
    """In a pool worker: ignore SIGINT (the command that owns the pool handles it)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

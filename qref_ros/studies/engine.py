"""
Where sweep cases run: one ``concurrent.futures.Executor``, a local process pool or Dask.

Locally a ``ProcessPoolExecutor`` sized to the cores this process may use (no server); with a
scheduler address, an existing Dask distributed cluster through ``Client.get_executor()``.
Either way each worker loads the compiled kernels once before its first case, and a case is
a pure function of its parameters (studies.sweep.run_case), so results do not depend on where
they ran. ``distributed`` is imported only when a scheduler is given.
"""
from __future__ import annotations

from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
import hashlib
import multiprocessing
import os
from pathlib import Path
import re
import socket
from typing import Any, Iterator, Optional, Tuple

from qref_ros.checks import refuse
from qref_ros.signals import ignore_interrupts

CONNECT_TIMEOUT_S = 4.0
"""How long to wait for a scheduler to answer, and then for its first worker."""

SOURCE_ROOT = Path(__file__).resolve().parents[1]
"""The qref_ros package directory whose sources ``code_fingerprint`` hashes."""
SCHEDULER_RULE = 'must be tcp://HOST:PORT of a running Dask scheduler (e.g. tcp://127.0.0.1:8786)'
_ADDRESS = re.compile(r'^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})$')


def warm_kernels() -> None:
    """Load (or compile) the compiled kernels with a tiny run, so no case pays for it."""
    from qref_ros.core.experiment import run_experiment
    from qref_ros.core.models import MODELS

    entry = MODELS['precession']
    run_experiment(entry.factory(**entry.defaults()), 'third_order', 1.0, 4.0)


def code_fingerprint() -> str:
    """Return a SHA-256 of qref_ros's Python sources, to tell whether two processes agree."""
    digest = hashlib.sha256()
    for path in sorted(SOURCE_ROOT.rglob('*.py')):
        digest.update(path.relative_to(SOURCE_ROOT).as_posix().encode() + b'\0')
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _check_same_code(client: Any, address: str) -> None:
    """Refuse a cluster whose scheduler or workers run other qref_ros code than this one."""
    mine = code_fingerprint()
    try:
        theirs = {'the scheduler': client.run_on_scheduler(code_fingerprint),
                  **client.run(code_fingerprint)}
    except Exception:  # noqa: B902 - an older qref_ros there cannot even load the check
        theirs = {'the scheduler or a worker': None}
    other = sorted(name for name, value in theirs.items() if value != mine)
    if other:
        raise refuse('scheduler', address, f'{other[0]} runs other qref_ros code than this '
                     'command (results could differ); restart the scheduler and workers '
                     'from this environment')


def _start_local_worker() -> None:
    """Initialise a local pool worker: Ctrl-C is the parent's to handle, then warm up."""
    ignore_interrupts()
    warm_kernels()


def local_cores() -> int:
    """Return the number of cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def check_scheduler(address: str) -> Tuple[str, int]:
    """Return the host and port of a tcp://HOST:PORT address, else raise ValueError."""
    match = _ADDRESS.match(address.strip())
    if match is None or not 0 < int(match.group(3)) < 65536:
        raise refuse('scheduler', address, SCHEDULER_RULE)
    return match.group(2).strip('[]'), int(match.group(3))


def _reach(address: str, timeout_s: float) -> None:
    """
    Refuse an address where no Dask server answers, within ``timeout_s``.

    A refused TCP connection fails at once. Then Dask's own handshake is awaited with a
    deadline: distributed's Client waits for it without one, so a peer that accepts the
    connection and never answers would hold it forever.
    """
    import asyncio

    from distributed.comm import connect

    try:
        socket.create_connection(check_scheduler(address), timeout=timeout_s).close()
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise refuse('scheduler', address, f'nothing answers there ({reason}); '
                     f'{SCHEDULER_RULE}') from None

    async def handshake() -> None:
        comm = await asyncio.wait_for(connect(address, timeout=timeout_s), timeout_s)
        await comm.close()

    try:
        asyncio.run(handshake())
    except (OSError, asyncio.TimeoutError) as error:
        raise refuse('scheduler', address, f'no Dask scheduler answered within {timeout_s:g} '
                     f's ({type(error).__name__}); {SCHEDULER_RULE}') from None


@dataclass(frozen=True)
class Engine:
    """An open executor and what it is."""

    executor: Executor
    workers: int
    """Worker processes (local) or worker threads (Dask) when it was opened."""
    scheduler: Optional[str]
    """The Dask scheduler's address, or None for the local pool."""


def _local(workers: Optional[int]) -> Engine:
    count = local_cores() if workers is None else workers
    context = multiprocessing.get_context('forkserver')
    context.set_forkserver_preload(['qref_ros.studies.sweep'])
    pool = ProcessPoolExecutor(max_workers=count, mp_context=context,
                               initializer=_start_local_worker)
    return Engine(pool, count, None)


@contextmanager
def _dask(address: str, timeout_s: float) -> Iterator[Engine]:
    from distributed import Client

    _reach(address, timeout_s)
    try:
        client = Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError) as error:
        raise refuse('scheduler', address, f'no Dask scheduler answered within {timeout_s:g} '
                     f's ({error}); {SCHEDULER_RULE}') from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError):
            raise refuse('scheduler', address, f'the scheduler has no workers after '
                         f'{timeout_s:g} s; start some with `dask worker {address} '
                         '--nthreads 1`') from None
        _check_same_code(client, address)
        client.run(warm_kernels)
        threads = sum(client.nthreads().values())
        executor = client.get_executor(pure=False)  # tasks run even when equal: no key races
        try:
            yield Engine(executor, threads, address)
        finally:
            executor.shutdown(wait=False)
    finally:
        client.close()


@contextmanager
def open_engine(scheduler: Optional[str] = None, workers: Optional[int] = None,
                timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Engine]:
    """
    Open the local pool (``workers`` processes, default the cores) or a Dask cluster.

    An unreachable scheduler, or one without workers, raises ValueError within
    ``timeout_s`` each (at once where the connection is refused). Pending work is cancelled
    when the block is left by an exception.
    """
    if scheduler is not None:
        with _dask(scheduler.strip(), timeout_s) as engine:
            yield engine
        return
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise refuse('workers', workers, 'must be an integer >= 1')
    engine = _local(workers)
    done = False
    try:
        yield engine
        done = True
    finally:
        engine.executor.shutdown(wait=True, cancel_futures=not done)

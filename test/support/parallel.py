"""
The suite side by side in a few pytest processes, with no plugin to install.

The main pytest process collects everything, then hands whole test files to worker
processes (``python -m pytest`` on those files, told by QREF_TEST_WORKER which tests are
theirs), runs its own tests meanwhile, and reports the workers' tests as their reports come
in: dots, counts, failures, durations and exit code are one run's. Each process holds its own
ROS domains (support.domains), so the ROS tests of two processes never meet.

A test that ends its worker fails, with the end of the worker's output; the tests the worker
had not begun run in the main process. Off with QREF_TEST_JOBS=1, with --collect-only,
--pdb or -x, and when the tests chosen are in one group only. pytest-xdist does this with
``-n`` and ``--dist loadgroup``; this needs nothing installed.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional

import pytest

WORKER_VARIABLE = 'QREF_TEST_WORKER'
JOBS_VARIABLE = 'QREF_TEST_JOBS'
GROUPS = {
    'core': 'work', 'imu': 'work', 'stream': 'work', 'bag': 'work', 'studies': 'work',
    'cli': 'work', 'package': 'work', 'test_record': 'work',
    'test_faults': 'faults', 'test_faults_system': 'faults', 'test_realtime': 'faults',
    'test_bad_input': 'faults', 'test_imu_wiring': 'faults',
    'test_bad_input_suite': '', 'test_sweep': '',
}
"""
Test file or folder → the worker that runs it (a file's entry first; '': the main process).

``work`` is CPU work (the core, bags, lint, an install); ``faults`` and the main process
(HIL, nodes) mostly wait for real time, so three processes share two cores. The split
follows the files' durations measured here, so that the three end at about one time.
"""
POLL_S = 0.05


def _group(item: pytest.Item) -> str:
    path = Path(str(item.path))
    parts = path.parts
    folder = parts[parts.index('test') + 1] if 'test' in parts[:-1] else ''
    return GROUPS.get(path.stem, GROUPS.get(folder, ''))


class Worker:
    """One worker process and the reports it has sent."""

    def __init__(self, name: str, items: List[pytest.Item], config: pytest.Config) -> None:
        self.name = name
        self.items = items
        self.config = config
        self.folder = folder = Path(tempfile.mkdtemp(prefix=f'qref-worker-{name}-'))
        self.ids = folder / 'ids.txt'
        self.reports = folder / 'reports.jsonl'
        self.output = folder / 'output.txt'
        self.ids.write_text(''.join(item.nodeid + '\n' for item in items))
        self.reports.touch()
        files = sorted({str(item.path) for item in items})
        plugins = _plugin_args(config.invocation_params.args)
        env = dict(os.environ, **{WORKER_VARIABLE: f'{self.ids}{os.pathsep}{self.reports}'})
        with self.output.open('w') as out:
            self.proc = subprocess.Popen(
                [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', *plugins,
                 '--rootdir', str(config.rootpath), *files],
                cwd=str(config.invocation_params.dir), env=env, stdout=out,
                stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
        self._read = 0
        self._partial = ''
        self.done: Dict[str, List[pytest.TestReport]] = {}
        self._pending: Dict[str, List[pytest.TestReport]] = {}

    def poll(self) -> None:
        """Take in the reports written since the last poll."""
        with self.reports.open() as stream:
            stream.seek(self._read)
            text = stream.read()
            self._read = stream.tell()
        lines = (self._partial + text).split('\n')
        self._partial = lines.pop()
        for line in lines:
            report = self.config.hook.pytest_report_from_serializable(
                config=self.config, data=json.loads(line))
            if report.skipped and isinstance(report.longrepr, list):
                report.longrepr = tuple(report.longrepr)  # (file, line, reason): JSON made a list
            self._pending.setdefault(report.nodeid, []).append(report)
            if report.when == 'teardown':
                self.done[report.nodeid] = self._pending.pop(report.nodeid)

    def reports_of(self, item: pytest.Item) -> Optional[List[pytest.TestReport]]:
        """
        Wait for the reports of ``item``; None when the worker ended before it began it.

        A test the worker began and did not finish ended the worker: it fails, with the end
        of the worker's output.
        """
        while True:
            self.poll()
            if item.nodeid in self.done:
                return self.done.pop(item.nodeid)
            if self.proc.poll() is not None:
                self.poll()
                if item.nodeid in self.done:
                    return self.done.pop(item.nodeid)
                if item.nodeid not in self._pending:
                    return None
                tail = self.output.read_text(errors='replace')[-3000:]
                failed = pytest.TestReport(
                    item.nodeid, item.location, dict.fromkeys(item.keywords, 1), 'failed',
                    f'the {self.name} worker exited with {self.proc.returncode} in this '
                    f'test; its output ends:\n{tail}', 'call')
                teardown = pytest.TestReport(item.nodeid, item.location, {}, 'passed', None,
                                             'teardown')
                return [*self._pending.pop(item.nodeid), failed, teardown]
            time.sleep(POLL_S)

    def stop(self) -> None:
        """End the worker if it still runs; remove its files."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        shutil.rmtree(self.folder, ignore_errors=True)


def _die_with_parent() -> None:
    """In the worker: SIGTERM when the main process dies (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def _plugin_args(args) -> List[str]:
    """Return the ``-p NAME`` options of the main command line, but the cache provider's."""
    out: List[str] = []
    args = list(args)
    for i, arg in enumerate(args):
        name = args[i + 1] if arg == '-p' and i + 1 < len(args) else (
            arg[2:] if arg.startswith('-p') and len(arg) > 2 else None)
        if name and name != 'no:cacheprovider':
            out += ['-p', name]
    return out


class Parallel:
    """The main process's side: start the workers, report their tests in its own run."""

    def __init__(self) -> None:
        self.workers: Dict[str, Worker] = {}
        self.owner: Dict[str, Worker] = {}

    @pytest.hookimpl(trylast=True)
    def pytest_collection_modifyitems(self, session, config, items) -> None:
        """Give the workers their folders; put their tests after the main process's own."""
        if not _wanted(config):
            return
        groups: Dict[str, List[pytest.Item]] = {}
        for item in items:
            groups.setdefault(_group(item), []).append(item)
        if len(groups) < 2:
            return
        own = groups.pop('', [])
        for name, group in groups.items():
            self.workers[name] = Worker(name, group, config)
            for item in group:
                self.owner[item.nodeid] = self.workers[name]
        items[:] = own + [item for group in groups.values() for item in group]

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_protocol(self, item, nextitem):
        """Report a worker's test as the worker ran it (or run it here if the worker died)."""
        worker = self.owner.get(item.nodeid)
        if worker is None:
            return None
        reports = worker.reports_of(item)
        if reports is None:
            return None
        hook = item.ihook
        hook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
        for report in reports:
            hook.pytest_runtest_logreport(report=report)
        hook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
        return True

    def pytest_sessionfinish(self, session) -> None:
        """End the workers that still run (the run stopped early)."""
        for worker in self.workers.values():
            worker.stop()


def _wanted(config: pytest.Config) -> bool:
    option = config.option
    return (os.environ.get(JOBS_VARIABLE, '') != '1' and not option.collectonly
            and not getattr(option, 'usepdb', False) and not option.maxfail)


class WorkerSide:
    """A worker's side: run only the tests it was given, write each report as it comes."""

    def __init__(self, spec: str, config: pytest.Config) -> None:
        ids, reports = spec.split(os.pathsep)
        self.ids = Path(ids).read_text().splitlines()
        self.stream = open(reports, 'a', buffering=1)
        self.config = config

    @pytest.hookimpl(trylast=True)
    def pytest_collection_modifyitems(self, session, config, items) -> None:
        """Keep the tests given, in the order given."""
        by_id = {item.nodeid: item for item in items}
        items[:] = [by_id[nodeid] for nodeid in self.ids if nodeid in by_id]

    def pytest_runtest_logreport(self, report) -> None:
        """Write the report for the main process."""
        data = self.config.hook.pytest_report_to_serializable(config=self.config, report=report)
        self.stream.write(json.dumps(data) + '\n')


def register(config: pytest.Config) -> None:
    """Register the main or the worker side with ``config``'s plugin manager."""
    spec = os.environ.get(WORKER_VARIABLE)
    config.pluginmanager.register(WorkerSide(spec, config) if spec else Parallel(),
                                  'qref-parallel')

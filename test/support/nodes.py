"""
The tests' processes: nodes and ``python -m qref_ros`` commands.

A node is ``python -m qref_ros.ros.nodes.<name> --ros-args ...``, or a node script of the
tests (support/madgwick_node.py).

Every node's output goes to a log file (a pipe could fill and block it), read back when a
test asks; its environment is host-only, on the ROS domain the test gives.
"""
from __future__ import annotations

import itertools
from pathlib import Path
import re
from signal import SIGINT, SIGKILL
import subprocess
import time
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

from support import PYTHON
from support.domains import node_env

MADGWICK = Path(__file__).resolve().parent / 'madgwick_node.py'
"""An outside attitude stack for the HIL tests (a node script: ``script=MADGWICK``)."""
_LOGS = itertools.count()


def ros_value(value: Any) -> str:
    """Return ``value`` as the text of ``-p name:=value`` (a str is taken as typed)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(ros_value(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


class NodeProcess:
    """
    One node process; its stdout and stderr go to one log file (only stderr: ``stdout=False``).

    ``params`` become ``-p name:=value`` arguments, ``ros_args`` follow them verbatim after
    ``--ros-args``; ``args`` come before it (a script's own flags). ``script``: a node file
    to run instead of the qref_ros node ``name``. ``domain`` None: this process's ROS domain.
    ``env`` overrides the environment (a None value removes a variable). The working
    directory is ``cwd``, else the log folder.
    """

    def __init__(self, name: str, params: Optional[Mapping[str, Any]], domain: Optional[int],
                 log_dir: Path, *,
                 ros_args: Sequence[str] = (), args: Sequence[str] = (),
                 script: Optional[Path] = None, env: Optional[Mapping[str, Optional[str]]] = None,
                 cwd: Optional[Path] = None, stdout: bool = True, **popen: Any) -> None:
        self.name = name
        self.log = log_dir / f'{name}-{next(_LOGS)}.log'
        command = [PYTHON, str(script)] if script else [PYTHON, '-m', f'qref_ros.ros.nodes.{name}']
        command += list(args)
        ros = [arg for key, value in (params or {}).items()
               for arg in ('-p', f'{key}:={ros_value(value)}')] + list(ros_args)
        if ros:
            command += ['--ros-args', *ros]
        self.argv = command
        with self.log.open('w') as log:
            self.proc = subprocess.Popen(
                command, stdout=log if stdout else subprocess.DEVNULL, stderr=log,
                env=node_env(domain, **(env or {})), cwd=str(cwd or log_dir), **popen)

    @property
    def pid(self) -> int:
        """Return the process id."""
        return self.proc.pid

    def signal(self, signum: int) -> None:
        """Send ``signum`` to the node."""
        self.proc.send_signal(signum)

    def poll(self) -> Optional[int]:
        """Return the exit code, None while the node runs."""
        return self.proc.poll()

    def wait(self, timeout: float = 20.0) -> int:
        """Wait for the exit code (kill at the timeout and fail)."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f'{self.name} did not exit within {timeout} s:\n'
                                 + self.output()) from None

    def end(self, signum: int = SIGINT, timeout: float = 20.0) -> int:
        """Send ``signum`` and wait for the exit code."""
        self.signal(signum)
        return self.wait(timeout)

    def output(self) -> str:
        """Return what the node printed so far."""
        return self.log.read_text(errors='replace')

    def wait_for_output(self, text: str, timeout: float = 30.0) -> None:
        """Wait until the node has printed ``text``; fail if it exits or at the deadline."""
        deadline = time.monotonic() + timeout
        while text not in self.output():
            assert self.alive(), f'{self.name} exited before printing {text!r}:\n' \
                + self.output()
            assert time.monotonic() < deadline, f'{self.name} did not print {text!r}:\n' \
                + self.output()
            time.sleep(0.02)

    def alive(self) -> bool:
        """Tell whether the process still runs."""
        return self.proc.poll() is None

    def stop(self, signum: int = SIGKILL, timeout: float = 10.0) -> None:
        """End the node if it still runs (test clean-up): ``signum``, SIGKILL at the timeout."""
        if self.proc.poll() is None:
            self.proc.send_signal(signum)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def short_lease(folder: Path, seconds: int = 2) -> Dict[str, str]:
    """
    Return the environment overrides of a node a test kills: a DDS lease of ``seconds``.

    A participant killed without leaving stays in the others' graph until its lease ends,
    20 s by default: their writers wait for its acknowledgements when they close (a few
    seconds a publisher), and a pipeline started in its domain waits for it to leave. With a
    short lease the others drop it within seconds. The profile written to ``folder`` is the
    package's (config/fastdds.xml) with that lease added; for an evaluator or an integrator,
    which take that profile anyway, nothing else changes.
    """
    from qref_ros.config import find_config

    participant = (
        '  <participant profile_name="qref_ros_test_short_lease" is_default_profile="true">\n'
        '    <rtps><builtin><discovery_config>\n'
        f'      <leaseDuration><sec>{seconds}</sec></leaseDuration>\n'
        '      <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>\n'
        '    </discovery_config></builtin></rtps>\n'
        '  </participant>\n')
    text = find_config('fastdds.xml').read_text().replace('</profiles>',
                                                          participant + '</profiles>')
    profile = folder / f'short_lease_{seconds}s.xml'
    profile.write_text(text)
    return {'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile),
            'FASTDDS_DEFAULT_PROFILES_FILE': str(profile)}


def published(output: str) -> Optional[Tuple[int, int]]:
    """(increments, truths) from the emulator's exit line, None when it has not printed it."""
    found = re.findall(r'gyro_emulator: published (\d+) tacts \((\d+) truths\)', output)
    return (int(found[-1][0]), int(found[-1][1])) if found else None


def run_qref(args: Sequence[str], domain: Optional[int] = None, timeout: float = 120.0,
             **popen: Any) -> subprocess.CompletedProcess:
    """Run ``python -m qref_ros ARGS`` on ``domain``; capture its output."""
    return subprocess.run([PYTHON, '-m', 'qref_ros', *args], env=node_env(domain),
                          capture_output=True, text=True, timeout=timeout, **popen)


def qref_process(args: Sequence[str], domain: Optional[int] = None,
                 **popen: Any) -> subprocess.Popen:
    """Start ``python -m qref_ros ARGS`` on ``domain``, its stdout and stderr piped."""
    options = {'stdout': subprocess.PIPE, 'stderr': subprocess.PIPE, 'text': True, **popen}
    return subprocess.Popen([PYTHON, '-m', 'qref_ros', *args], env=node_env(domain), **options)

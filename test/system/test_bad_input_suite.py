"""
The bad-input suite: every command and node, one table row per case.

Each case runs in a sandbox directory of its own (the working directory of the command) and
checks the exit code; stderr: nothing on success, otherwise exactly one line without a
traceback, holding the row's words (the option as the user gave it, the value, the rule);
that nothing in the sandbox changed but the command's own output (content, mode, size and
modification time of every entry, the directories' too); that a refused ``qref`` case
started no work (the entry points of the work raise ``WorkStarted`` while it runs); and that
a signal case exits within ``CASE_LIMIT_S`` of the signal.

``qref`` cases call ``cli.main.main`` in this process. Node cases, and the signal cases (where the
process's exit is the point), run processes: node cases several at a time. A row that needs
a folder it cannot write runs with the folder's write bits cleared and, as root (whom modes
do not stop), with this process's effective user switched to ``nobody`` for the call.

To add a case: add a row to the table of its kind.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
import hashlib
import os
from pathlib import Path
import random
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import pytest
from qref_ros.bag import BagWriter, read_bag_info
from qref_ros.cli import main as cli
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from support import domains
from support.bags import damaged_copy, Layout, layout, rosbags_messages
from support.nodes import NodeProcess

CASE_LIMIT_S = 5.0
NOBODY = 65534
PYTHON = sys.executable
ROOT = Path(__file__).resolve().parents[2]
QUIET_COMMANDS = ('eval', 'record', 'figures', 'run')
"""Commands whose progress output on stderr ``--quiet`` turns off (added to every row)."""


# --- the sandbox -----------------------------------------------------------------------------

def _small_bag(path: Path) -> None:
    with BagWriter(path) as writer:
        writer.add_topic('imu', 'sensor_msgs/msg/Imu')
        for i in range(3):
            writer.write('imu', i + 1, serialize_message(Imu()))


def _fill(box: Path) -> None:
    """Put in a sandbox what every row may refer to by name."""
    (box / 'a_file').write_text('not a directory\n')
    (box / 'notes').mkdir()
    (box / 'notes' / 'todo.txt').write_text("the user's notes\n")
    (box / 'empty').mkdir()
    _small_bag(box / 'bag')
    (box / 'ro').mkdir()
    _small_bag(box / 'ro' / 'bag')
    (box / 'link').symlink_to('notes')
    (box / 'dangling').symlink_to('nowhere')
    (box / 'zero.mcap').write_bytes(b'')
    (box / 'three.mcap').write_bytes(b'hi\n')
    (box / 'old.db3').write_bytes(b'SQLite format 3\x00' + bytes(4080))
    (box / 'old.bag').write_bytes(b'#ROSBAG V2.0\nE\x00\x00\x00' + bytes(100))
    (box / 'two').mkdir()
    _small_bag(box / 'two' / 'x')
    for item in (box / 'two' / 'x').iterdir():
        item.rename(box / 'two' / item.name)
    (box / 'two' / 'x').rmdir()
    shutil.copy(box / 'two' / 'x_0.mcap', box / 'two' / 'y_0.mcap')
    (box / 'two' / 'metadata.yaml').unlink()


def _lock(box: Path) -> None:
    """Clear the write bits of ``ro`` and everything in it."""
    for path in sorted((box / 'ro').rglob('*'), reverse=True) + [box / 'ro']:
        path.chmod(path.stat().st_mode & ~0o222)


def _users_folder(path: Path) -> None:
    """Make ``path``, a folder of the user a locked case runs as (``nobody`` under root)."""
    path.mkdir()
    if os.geteuid() == 0:
        os.chown(path, NOBODY, NOBODY)


def _unlock(box: Path) -> None:
    for path in [box / 'ro', *(box / 'ro').rglob('*')]:
        if not path.is_symlink():
            path.chmod(path.stat().st_mode | 0o200)


@pytest.fixture(scope='module')
def filled(tmp_path_factory) -> Path:
    """Make what a sandbox holds once (``_fill``); every case works in a copy of it."""
    box = tmp_path_factory.mktemp('filled')
    _fill(box)
    return box


def _copy(filled: Path, prefix: str) -> Path:
    """Return a new directory holding a copy of ``filled`` (links as links, modes, times)."""
    box = Path(tempfile.mkdtemp(prefix=prefix))
    mode = stat.S_IMODE(box.stat().st_mode)
    shutil.copytree(filled, box, symlinks=True, dirs_exist_ok=True)
    box.chmod(mode)
    return box


@pytest.fixture
def sandbox(monkeypatch, filled) -> Iterator[Path]:
    """Give a fresh working directory everyone may enter (so ``nobody`` can too)."""
    box = _copy(filled, 'qref-suite-')
    box.chmod(0o755)
    _lock(box)
    monkeypatch.chdir(box)
    yield box
    _unlock(box)
    shutil.rmtree(box, ignore_errors=True)


def snapshot(root: Path) -> Dict[str, Tuple]:
    """Type, mode, size, mtime and SHA-256 (files) of every entry under ``root``, itself too."""
    entries = {}
    for path in [root, *sorted(root.rglob('*'))]:
        st = path.lstat()
        key = str(path.relative_to(root))
        if stat.S_ISREG(st.st_mode):
            digest = hashlib.sha256(path.read_bytes()).hexdigest()
        elif stat.S_ISLNK(st.st_mode):
            digest = os.readlink(path)
        else:
            digest = ''
        entries[key] = (stat.S_IFMT(st.st_mode), stat.S_IMODE(st.st_mode), st.st_size,
                        st.st_mtime_ns, digest)
    return entries


def touched(before: Dict[str, Tuple], after: Dict[str, Tuple],
            outputs: Sequence[str]) -> List[str]:
    """
    Entries added, removed or changed that are not the command's own output.

    A directory holding an output may change its modification time only (entries were
    added to it); anything else about it, or any other directory's time, counts.
    """
    parents = {str(Path(level)) for out in outputs for level in Path(out).parents}
    changed = []
    for key in sorted(set(before) | set(after)):
        old, new = before.get(key), after.get(key)
        if old == new or any(key == out or key.startswith(out.rstrip('/') + '/')
                             for out in outputs):
            continue
        if key in parents and old and new and old[:3] == new[:3] and old[4] == new[4]:
            continue
        changed.append(key)
    return changed


def one_line(err: str, code: int) -> str:
    """Exit 0 prints nothing on stderr; anything else exactly one line, no traceback."""
    assert 'Traceback' not in err, err
    if code == 0:
        assert err == '', err
        return ''
    assert err.count('\n') == 1 and err.endswith('\n') and err.strip(), err
    return err.strip()


@contextmanager
def without_write_permission(needed: bool) -> Iterator[None]:
    """As root: run the block as ``nobody``, so cleared write bits stop it as they stop users."""
    if not needed or os.geteuid() != 0:
        yield
        return
    os.setegid(NOBODY)
    os.seteuid(NOBODY)
    try:
        yield
    finally:
        os.seteuid(0)
        os.setegid(0)


# --- qref cases, in this process -------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One ``qref`` invocation and what it must do."""

    argv: Tuple[str, ...]
    code: int = 2
    words: Tuple[str, ...] = ()
    """Each must be in the one stderr line (on exit 0: in stdout)."""
    config: Optional[bytes] = None
    """Written to ``c.yaml`` in the sandbox before the call."""
    outputs: Tuple[str, ...] = ()
    """Sandbox paths the command may create or change."""
    locked: bool = False
    """Run without write permission on ``ro`` (as nobody, when root)."""
    setup: Optional[Callable[[Path], None]] = None
    env: Tuple[Tuple[str, str], ...] = ()
    """Environment variables set for the call."""

    @property
    def label(self) -> str:
        """Return the test id: the command line, shortened."""
        text = ' '.join([f'{k}={v}' for k, v in self.env] + list(self.argv))
        if self.config is not None:
            text += ' <' + re.sub(r'\s+', ' ', self.config[:60].decode('utf-8', 'replace'))
        return text[:110]


def c(*argv: str, code: int = 2, words: Sequence[str] = (), **more) -> Case:
    """Return a row (the words are those the error line, or stdout on exit 0, must hold)."""
    return Case(tuple(argv), code, tuple(words), **more)


NAN_WORDS = ('nan', 'finite')
NUMBER_CASES = [
    # eval --dt: the float extremes and what is not a number at all
    c('eval', '--dt', 'nan', words=('--dt = nan is not allowed', 'finite')),
    c('eval', '--dt', 'inf', words=('--dt = inf is not allowed', 'finite')),
    c('eval', '--dt=-inf', words=('--dt = -inf is not allowed', 'finite')),
    c('eval', '--dt', '0', words=('--dt = 0.0 is not allowed', '> 0')),
    c('eval', '--dt=-0.0', words=('--dt = -0.0 is not allowed', '> 0')),
    c('eval', '--dt=-1', words=('--dt = -1.0 is not allowed', '> 0')),
    c('eval', '--dt', '1e-400', words=('argument --dt', "'1e-400'", 'range of a double')),
    c('eval', '--dt', '1e400', words=('argument --dt', "'1e400'", 'range of a double')),
    c('eval', '--dt', '5e-324', words=('argument --dt', "'5e-324'", 'range of a double')),
    c('eval', '--dt', '1.7976931348623157e308', words=('--duration = 20000.0', 'whole number')),
    c('eval', '--dt', '1_0', words=('argument --dt', "'1_0' is not a number")),
    c('eval', '--dt', '', words=('argument --dt', "'' is not a number")),
    c('eval', '--dt', '0.5s', words=('argument --dt', "'0.5s' is not a number")),
    c('eval', '--dt', 'y', words=('argument --dt', "'y' is not a number")),
    c('eval', '--dt', '1e-12', words=('--duration = 20000.0', '2e+16 steps', 'at most 1e+10')),
    c('eval', '--dt', '2e-7', '--duration', '2e4', words=('--duration', 'at most 1e+10')),
    # eval --duration
    c('eval', '--duration', 'nan', words=('--duration = nan', 'finite')),
    c('eval', '--duration', 'inf', words=('--duration = inf', 'finite')),
    c('eval', '--duration', '0', words=('--duration = 0.0', '> 0')),
    c('eval', '--duration=-5', words=('--duration = -5.0', '> 0')),
    c('eval', '--duration', '1e308', '--dt', '1e300', words=('--duration = 1e+308',
                                                             'at most 2147483647 s')),
    c('eval', '--duration', '3e9', '--dt', '1e3', words=('--duration = 3000000000.0',
                                                         'at most 2147483647 s')),
    c('eval', '--duration', '20000.5', words=('--duration = 20000.5', 'whole number of dt')),
    c('eval', '--duration', '1e-300', words=('--duration = 1e-300', 'whole number of dt')),
    c('eval', '--dt', '1', '--duration', '1', words=('at least 2',)),
    # model parameters, named as options, the registry's ranges
    c('eval', '--k1', 'nan', words=('--k1 = nan', 'finite')),
    c('eval', '--k1', '1e308', words=('--k1 = 1e+308', '[-10000, 10000] rad/s')),
    c('eval', '--k2=-inf', words=('--k2 = -inf', 'finite')),
    c('eval', '--k3', '10000.000001', words=('--k3 = 10000.000001', '[-10000, 10000]')),
    c('eval', '--xi', '2', words=('--xi = 2.0', '[-1, 1]')),
    c('eval', '--xi', '0.5', words=('--xi = 0.5', 'eta = 0.8', 'must be 1')),
    c('eval', '--xi', '0.6', '--eta', '0.6', words=('--xi = 0.6', '--eta = 0.6', 'must be 1')),
    c('eval', '--model', 'coning', '--half-angle', '0', words=('--half-angle = 0.0',
                                                               '(0, 3.14159) rad')),
    c('eval', '--model', 'coning', '--half-angle', '3.141592653589793',
      words=('--half-angle = 3.141592653589793', '(0, 3.14159) rad')),
    c('eval', '--model', 'coning', '--half-angle', 'nan', words=('--half-angle = nan',)),
    c('eval', '--model', 'coning', '--coning-rate', '1e5', words=('--coning-rate = 100000.0',
                                                                  '[-10000, 10000]')),
    c('eval', '--model', 'coning', '--k1', '1', words=('--k1 = 1.0 is not allowed: model',
                                                       'half_angle, coning_rate')),
    c('eval', '--model', 'three_frequency', '--xi', '0', words=('--xi = 0.0 is not allowed: '
                                                                "model 'three_frequency'",)),
    c('eval', '--model', '', words=("--model = '' is not allowed", 'precession')),
    c('eval', '--model', 'spinning_top', words=("--model = 'spinning_top'", 'precession')),
    c('eval', '--algorithm', 'rk99', words=("--algorithm = 'rk99'", 'third_order')),
    c('eval', '--frame', 'sideways', words=("--frame = 'sideways'", 'inertial, body')),
    c('eval', '--bogus', words=('unrecognized arguments: --bogus',)),
    # record: stamps are integer ns that ROS Time holds
    c('record', '--bag', 'new', '--dt', '1e-10', words=('--dt = 1e-10', 'whole number of '
                                                        'nanoseconds')),
    c('record', '--bag', 'new', '--dt', '0.1000000001', '--duration', '0.2000000002',
      words=('--dt = 0.1000000001', 'whole number of nanoseconds')),
    c('record', '--bag', 'new', '--dt', '1e300', words=('--dt = 1e+300', 'nanoseconds')),
    c('record', '--bag', 'new', '--duration', '1e10', words=('--duration = 10000000000.0',
                                                             'at most 2147483647 s')),
    c('record', '--bag', 'new', '--start-time=-1', words=('--start-time = -1', '[0, 2147483647]')),
    c('record', '--bag', 'new', '--start-time', 'yesterday', words=("--start-time = 'yesterday'",
                                                                    '>= 0 s since the epoch')),
    c('record', '--bag', 'new', '--start-time', 'nan', words=('--start-time = nan', '[0, ')),
    c('record', '--bag', 'new', '--start-time', 'inf', words=('--start-time = inf',)),
    c('record', '--bag', 'new', '--start-time', '1e300', words=('--start-time = 1e300',)),
    c('record', '--bag', 'new', '--start-time', '2147483648', words=('--start-time = 2147483648',
                                                                     '2147483647')),
    c('record', '--bag', 'new', '--start-time', '2147483000', '--duration', '1000',
      words=('--start-time = 2147483000.0', 'stamps up to 2147484000 s')),
    c('record', '--bag', 'new', '--duration', '4e8', '--dt', '1',
      words=('--duration = 400000000.0', 'started now', '2147483647')),
    c('record', '--bag', 'new', '--compression', 'brotli', words=('--compression', "'brotli'")),
    # run: everything a node would refuse is refused before any node starts
    c('run', '--dt', '20', '--duration', '40', words=('--dt = 20.0', '(0, 10]')),
    c('run', '--dt', '1e-10', words=('--dt = 1e-10', 'nanoseconds')),
    c('run', '--rate-factor', '5000', words=('--rate-factor = 5000.0', '[0.001, 1000]')),
    c('run', '--rate-factor', '1e-4', words=('--rate-factor = 0.0001', '[0.001, 1000]')),
    c('run', '--rate-factor', '0', words=('--rate-factor', "'0'", '> 0')),
    c('run', '--rate-factor', 'nan', words=('--rate-factor', "'nan'", '> 0')),
    c('run', '--rate-factor', 'inf', words=('--rate-factor', "'inf'", 'finite')),
    c('run', '--clock', 'sundial', words=('--clock', "'sundial'", 'realtime')),
    c('run', '--duration', '4e8', '--dt', '1', words=('--duration = 400000000.0', 'started now',
                                                      'builtin_interfaces/Time')),
    c('run', '--duration', '1e10', words=('--duration = 10000000000.0', 'at most 2147483647')),
    c('run', '--model', 'coning', '--half-angle', '4', words=('--half-angle = 4.0',)),
    c('run', '--xi', 'nan', words=('--xi = nan', 'finite')),
    # table, figures, rates
    c('table', '--dt', 'nan', words=('--dt = nan', 'finite')),
    c('table', '--dt', '0', words=('--dt = 0.0', '> 0')),
    c('table', '--duration', 'inf', words=('--duration = inf', 'finite')),
    c('table', '--dt', '1e-9', words=('--duration', 'at most 1e+10')),
    c('table', '--duration', '1e12', words=('--duration = 1000000000000.0', 'at most')),
    c('table', '--algorithm', 'rk99', words=("--algorithm = 'rk99'", 'third_order')),
    c('figures', '--out', 'figs', '--dt', 'nan', words=('--dt = nan', 'finite')),
    c('figures', '--out', 'figs', '--duration=-1', words=('--duration = -1.0', '> 0')),
    c('figures', '--out', 'figs', '--dt', '1e-9', words=('--duration', 'at most 1e+10')),
    c('rates', '--step', '0', words=('argument --step', "'0'", '> 0')),
    c('rates', '--step=-1', words=('argument --step', "'-1'", '> 0')),
    c('rates', '--step', 'nan', words=('argument --step', "'nan'")),
    c('rates', '--step', 'inf', words=('argument --step', "'inf'")),
    c('rates', '--step', '1e-300', words=('--step = 1e-300', 'rows', 'at most 1000000')),
    c('rates', '--duration', '1e12', '--step', '1', words=('--duration = 1000000000000.0',
                                                           'at most')),
    c('rates', '--duration', '1e7', '--step', '1', words=('--step = 1.0', 'rows')),
    c('rates', '--duration', 'nan', words=('argument --duration', "'nan'")),
    c('rates', '--duration', '1e308', words=('--duration = 1e+308', 'at most 2147483647 s')),
]

PATH_CASES = [
    # record --bag: nothing is created or deleted that is not the command's
    c('record', '--bag', 'bag', words=("--bag = 'bag'", 'exists', '--overwrite')),
    c('record', '--bag', 'notes', '--overwrite', words=("--bag = 'notes'", 'not a bag',
                                                        'todo.txt', 'not deleting')),
    c('record', '--bag', 'a_file', words=("--bag = 'a_file'", 'exists')),
    c('record', '--bag', 'a_file', '--overwrite', words=("--bag = 'a_file'", 'is a file')),
    c('record', '--bag', 'a_file/b', words=("--bag = 'a_file/b'", 'a_file is not a directory')),
    c('record', '--bag', 'a_file/../b', words=('a_file is not a directory',)),
    c('record', '--bag', 'link', '--overwrite', words=("--bag = 'link'", 'symbolic link')),
    c('record', '--bag', 'dangling', words=("--bag = 'dangling'", 'exists')),
    c('record', '--bag', '.', '--overwrite', words=("--bag = '.' (", 'not a bag')),
    c('record', '--bag', 'ro/new', locked=True, words=("--bag = 'ro/new'", 'ro is not writable')),
    c('record', '--bag', 'ro/bag', '--overwrite', locked=True,
      words=("--bag = 'ro/bag'", 'cannot be replaced', 'not writable')),
    c('record', '--bag', 'a_file/\udcff', words=('--bag', 'a_file is not a directory')),
    # run --bag: the same checks before any node starts, and the folders beside the bag
    c('run', '--bag', 'bag', words=("--bag = 'bag'", 'exists', '--overwrite')),
    c('run', '--bag', 'notes', '--overwrite', words=("--bag = 'notes'", 'not a bag', 'todo.txt')),
    c('run', '--bag', 'a_file/b', words=("--bag = 'a_file/b'", 'a_file is not a directory')),
    c('run', '--bag', 'a_file', '--overwrite', words=("--bag = 'a_file'", 'is a file')),
    c('run', '--bag', 'link', '--overwrite', words=('symbolic link',)),
    c('run', '--bag', 'ro/new', locked=True, words=("--bag = 'ro/new'", 'ro is not writable')),
    c('run', '--bag', 'ro/bag', '--overwrite', locked=True, words=("--bag = 'ro/bag'",
                                                                   'not writable')),
    c('run', '--bag', 'b', setup=lambda box: (box / 'b_logs').write_text('x'),
      words=("--bag = 'b'", 'node logs go to b_logs', 'not a directory')),
    c('run', '--bag', 'b', setup=lambda box: (box / 'b_drift.png').mkdir(),
      words=("--bag = 'b'", 'drift plot goes to b_drift.png', 'not a file')),
    c('run', '--bag', 'empty/../a_file/b', words=('a_file is not a directory',)),
    c('run', '--bag', '', words=("--bag = '' is not allowed", 'must name a path')),
    c('run', '--bag', '/proc/x', words=("--bag = '/proc/x'", '/proc is not writable')),
    c('record', '--bag', '', words=("--bag = '' is not allowed", 'must name a path')),
    # hil: its report, bag, topics and thresholds, all before a node starts
    c('hil', '--report', 'missing/r.json', words=("--report = 'missing/r.json'",
                                                  'missing does not exist')),
    c('hil', '--report', 'empty', words=("--report = 'empty'", 'not a regular file')),
    c('hil', '--report', 'ro/r.json', '--bag', 'open/bag', locked=True,
      setup=lambda box: _users_folder(box / 'open'),
      words=("--report = 'ro/r.json'", 'not writable')),
    c('hil', '--bag', '', words=("--bag = '' is not allowed", 'must name a path')),
    c('hil', '--bag', 'bag', words=("--bag = 'bag'", 'exists')),
    c('hil', '--estimate-topic', 'my attitude', words=("--estimate-topic = 'my attitude'",
                                                       'not a valid ROS topic name')),
    c('hil', '--estimate-topic', 'imu/data_raw', words=("--estimate-topic = 'imu/data_raw'",
                                                        'the truth or the sensor')),
    c('hil', '--max-missing-percent', '101', words=('--max-missing-percent = 101.0',
                                                    '0 to 100')),
    c('hil', '--max-tilt-deg=-1', words=('--max-tilt-deg = -1.0', '>= 0')),
    c('hil', '--max-latency-ms', 'nan', words=('--max-latency-ms = nan', 'finite')),
    # figures --out
    c('figures', '--out', '', words=("--out = '' is not allowed", 'must name a path')),
    c('figures', '--out', 'a_file', words=("--out = 'a_file'", 'not a directory')),
    c('figures', '--out', 'a_file/figs', words=("--out = 'a_file/figs'", 'a_file is not a '
                                                'directory')),
    c('figures', '--out', 'ro', locked=True, words=("--out = 'ro'", 'not writable')),
    c('figures', '--out', 'ro/figs', locked=True, words=("--out = 'ro/figs'", 'not writable')),
    c('figures', '--out', 'notes', '--dt', '1', '--duration', '100', outputs=('notes',),
      setup=lambda box: (box / 'notes' / 'fig1.png').mkdir(),
      words=("--out = 'notes'", 'fig1.png there is not a regular file')),
    # bag-info and bag-repair on what is not a bag
    c('bag-info', 'missing', words=('no bag at missing',)),
    c('bag-info', 'a_file', words=('a_file', 'not an MCAP file')),
    c('bag-info', 'empty', words=('no bag at empty', 'neither a metadata.yaml')),
    c('bag-info', 'notes', words=('no bag at notes',)),
    c('bag-info', '.', words=('not an MCAP file: three.mcap',)),
    c('bag-info', 'empty/..', words=('not an MCAP file',)),
    c('bag-info', 'zero.mcap', words=('zero.mcap is empty (0 bytes)',)),
    c('bag-info', 'three.mcap', words=('three.mcap does not start with the MCAP magic',)),
    c('bag-info', 'old.db3', words=('sqlite3 bags are not supported', 'ros2 bag convert')),
    c('bag-info', 'old.bag', words=('ROS 1 bags are not supported', 'rosbags-convert')),
    c('bag-info', 'dangling', words=('dangling',)),
    c('bag-info', 'bag', code=0, words=('bag               bag (complete)',)),
    c('bag-repair', 'missing', words=('missing',)),
    c('bag-repair', 'a_file', words=('a_file is a file',)),
    c('bag-repair', 'notes', words=('notes',)),
    c('bag-repair', 'empty', words=('empty',)),
    c('bag-repair', 'two', words=('has 2 MCAP files',)),
    c('bag-repair', 'three.mcap', words=('three.mcap is a file',)),
    c('bag-repair', 'ro/bag', locked=True, words=('ro/bag is read-only',)),
    c('bag-repair', 'bag', code=0, words=('nothing to repair: bag is complete',)),
]


def _yaml(*lines: str, encoding: str = 'utf-8', head: str = '/**:\n  ros__parameters:\n'
          ) -> bytes:
    text = head + ''.join(f'    {line}\n' for line in lines)
    return text.encode(encoding)


SPAN = ('duration: 10.0',)
YAML_ACCEPTED = [
    # (id, file bytes, what eval's stdout then shows)
    ('exponent only', _yaml('dt: 1e-1', *SPAN), 'dt, duration      0.1 s, 10 s (100 steps)'),
    ('capital E', _yaml('dt: 1E-1', *SPAN), '0.1 s, 10 s'),
    ('signed', _yaml('dt: +0.1', *SPAN), '0.1 s, 10 s'),
    ('hex integer', _yaml('dt: 0x1', *SPAN), '1 s, 10 s (10 steps)'),
    ('octal integer', _yaml('dt: 02', *SPAN), '2 s, 10 s (5 steps)'),
    ('yes', _yaml('normalize: yes', 'dt: 1.0', *SPAN), '(normalised)'),
    ('On', _yaml('normalize: On', 'dt: 1.0', *SPAN), '(normalised)'),
    ('y', _yaml('normalize: y', 'dt: 1.0', *SPAN), '(normalised)'),
    ('BOM', b'\xef\xbb\xbf' + _yaml('dt: 1.0', *SPAN), '1 s, 10 s'),
    ('UTF-16 with BOM', '\ufeff/**:\n  ros__parameters:\n    dt: 1.0\n    duration: 10.0\n'
     .encode('utf-16-le'), '1 s, 10 s'),
    ('duplicate key: the last wins', _yaml('dt: 5.0', 'dt: 1.0', *SPAN), '1 s, 10 s'),
    ('flow style', b'/**: {ros__parameters: {dt: 1.0, duration: 10.0}}\n', '1 s, 10 s'),
    ('named node section', _yaml('dt: 1.0', *SPAN, head='gyro_emulator:\n  '
                                 'ros__parameters:\n'), '1 s, 10 s'),
    ('comments', _yaml('dt: 1.0  # seconds', *SPAN), '1 s, 10 s'),
]
YAML_REFUSED = [
    # (id, file bytes, words of the one error line)
    ('underscores: a string, as rcl reads it', _yaml('dt: 1_0', *SPAN), ("dt = '1_0'",
                                                                         'finite real')),
    ('tilde: a string', _yaml('dt: ~', *SPAN), ("dt = '~'",)),
    ('null: a string', _yaml('dt: null', *SPAN), ("dt = 'null'",)),
    ('no value', _yaml('dt:', *SPAN), ('not valid YAML', 'no value at line 3')),
    ('.nan', _yaml('dt: .nan', *SPAN), ('dt = nan', 'finite')),
    ('-.inf', _yaml('dt: -.inf', *SPAN), ('dt = -inf', 'finite')),
    ('1e400: a string (strtod overflows)', _yaml('dt: 1e400', *SPAN), ("dt = '1e400'",)),
    ('1e-400: a string (strtod underflows)', _yaml('dt: 1e-400', *SPAN), ("dt = '1e-400'",)),
    ('quoted number: a string', _yaml('dt: "0.1"', *SPAN), ("dt = '0.1'",)),
    ('a date: a string', _yaml('dt: 2024-01-01', *SPAN), ("dt = '2024-01-01'",)),
    ('400 digits: a string, not an OverflowError', _yaml('dt: 1' + '0' * 400, *SPAN),
     ("dt = '1000", 'finite real')),
    ('a list', _yaml('dt: [0.1]', *SPAN), ('dt = [0.1]', 'finite real')),
    ('a mapping', _yaml('dt: {a: 1}', *SPAN), ("dt = {'a': 1}",)),
    ('a bool', _yaml('dt: true', *SPAN), ('dt = True',)),
    ('normalize: 1', _yaml('normalize: 1', *SPAN), ('normalize = 1', 'true or false')),
    ('model: a list', _yaml('model: [a]', *SPAN), ("model = ['a']", 'precession')),
    ('algorithm: a number', _yaml('algorithm: 3', *SPAN), ('algorithm = 3', 'third_order')),
    ('frame: a list', _yaml('frame: [x]', *SPAN), ("frame = ['x']", 'inertial')),
    ('xi alone', _yaml('xi: 0.5', *SPAN), ('xi = 0.5', 'eta = 0.8', 'must be 1')),
    ('k1 beyond the registry range', _yaml('k1: 1e5', *SPAN), ('k1 = 100000.0', '[-10000, ')),
    ('duration beyond ROS Duration', _yaml('duration: 1e300'), ('duration = 1e+300',
                                                                '2147483647')),
    ('too many steps', _yaml('dt: 1e-9', 'duration: 100.0'), ('duration = 100.0',
                                                              'at most 1e+10')),
    ('a tab', b'/**:\n\tros__parameters:\n', ('not valid YAML',)),
    ('two documents', _yaml('dt: 1.0') + b'---\n' + _yaml('dt: 2.0'), ('not valid YAML',)),
    ('nested 5000 deep', b'[' * 5000 + b']' * 5000 + b'\n', ('nested too deeply',)),
    ('Latin-1', _yaml('model: précession', encoding='latin-1'), ('not UTF-8 text (byte',)),
    ('a NUL byte', _yaml('dt: 1\x00'), ('not valid YAML',)),
    ('empty', b'', ("must map node names to 'ros__parameters'",)),
    ('a list document', b'- dt\n- 0.1\n', ("must map node names to 'ros__parameters'",)),
    ('no ros__parameters', b'/**:\n  dt: 0.1\n', ("has no 'ros__parameters' mapping",)),
    ('ros__parameters: 3', b'/**:\n  ros__parameters: 3\n', ("no 'ros__parameters' mapping",)),
]

CONFIG_CASES: List[Case] = []
for _name, _data, _shown in YAML_ACCEPTED:
    CONFIG_CASES.append(c('eval', '--config', 'c.yaml', code=0, words=(_shown,), config=_data))
    # record and run: the file is accepted, so the bag in the way is what is refused
    for _command in ('record', 'run'):
        CONFIG_CASES.append(c(_command, '--config', 'c.yaml', '--bag', 'a_file/b', config=_data,
                              words=("--bag = 'a_file/b'", 'a_file is not a directory')))
for _index, (_name, _data, _words) in enumerate(YAML_REFUSED):
    CONFIG_CASES.append(c('eval', '--config', 'c.yaml', config=_data, words=_words))
    if _index % 3 == 0:  # the same refusal in every command that reads --config
        for _command in ('record', 'run'):
            CONFIG_CASES.append(c(_command, '--config', 'c.yaml', '--bag', 'new', config=_data,
                                  words=_words))
CONFIG_CASES += [
    c('eval', '--config', 'missing.yaml', words=("--config = 'missing.yaml' cannot be read",
                                                 'No such file')),
    c('eval', '--config', 'notes', words=("--config = 'notes'", 'is a directory')),
    c('eval', '--config', 'ro/c.yaml', locked=True,
      setup=lambda box: ((box / 'ro' / 'c.yaml').write_text('/**: {}\n'),
                         (box / 'ro' / 'c.yaml').chmod(0o000)),
      words=("--config = 'ro/c.yaml' cannot be read", 'Permission denied')),
    c('eval', '--config', 'missing-\udcff.yaml', words=('--config', 'cannot be read')),
    c('eval', '--config', 'c.yaml', '--dt', '0.5', config=_yaml('dt: -1.0', 'duration: 10.0'),
      code=0, words=('0.5 s, 10 s',)),
    c('eval', '--config', 'c.yaml', '--dt', 'nan', config=_yaml('dt: 1.0'),
      words=('--dt = nan',)),
    c('eval', '--config', 'c.yaml', config=_yaml('k2: nan'),
      words=("--config 'c.yaml': k2 = nan is not allowed",)),
]

# a ROS domain Fast DDS cannot open: Fast DDS itself would end the process with exit code 1
# and only its own "port number is too high"
DOMAIN_WORDS = ('ROS_DOMAIN_ID', 'whole number from 0 to 232')
ENVIRONMENT_CASES = [
    c(command, *argv, words=(f"ROS_DOMAIN_ID = '{value}'", *DOMAIN_WORDS),
      env=(('ROS_DOMAIN_ID', value),))
    for command, argv in (('run', ('--duration', '1')), ('hil', ('--duration', '1')))
    for value in ('233', 'abc', '-1')]

CLI_CASES = NUMBER_CASES + PATH_CASES + CONFIG_CASES + ENVIRONMENT_CASES


def prepare(case: Case, box: Path) -> None:
    """Write the row's config file and run its setup (``ro`` unlocked meanwhile)."""
    _unlock(box)
    if case.config is not None:
        (box / 'c.yaml').write_bytes(case.config)
    if case.setup is not None:
        case.setup(box)
    _lock(box)


class WorkStarted(BaseException):
    """Raised by a work entry point during a case that must be refused before any work."""


WORK_ENTRY_POINTS = (
    ('qref_ros.core.experiment', 'run_experiment'),  # eval, table
    ('qref_ros.studies.figures', 'drift_table'),  # table, figures
    ('qref_ros.studies.figures', 'write_figures'),
    ('qref_ros.runs.record', 'Recorder'),  # record: the bag writer
    ('qref_ros.runs.pipeline', 'start_node'),  # run: a node process
    ('qref_ros.runs.hil', 'start_node'),  # hil: the evaluator and the emulator
    ('qref_ros.studies.engine', 'open_engine'),  # sweeps
)


@contextmanager
def no_work(refused: bool) -> Iterator[None]:
    """While a refused case runs, make every work entry point raise ``WorkStarted``."""
    if not refused:
        yield
        return
    import importlib

    def started(*args, **kwargs):
        raise WorkStarted('the command started its work before refusing')

    with pytest.MonkeyPatch.context() as patch:
        for module, name in WORK_ENTRY_POINTS:
            patch.setattr(importlib.import_module(module), name, started)
        yield


def run_case(case: Case, capsys) -> Tuple[int, str, str]:
    """Run a row's command; return (exit code, stdout, stderr)."""
    argv = list(case.argv)
    if argv[0] in QUIET_COMMANDS:
        argv.append('--quiet')
    capsys.readouterr()
    with pytest.MonkeyPatch.context() as patch, without_write_permission(case.locked), \
            no_work(case.code != 0):
        for name, value in case.env:
            patch.setenv(name, value)
        try:
            code = cli.main(argv)
        except SystemExit as stop:  # argparse's usage errors
            code = int(stop.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope='module', autouse=True)
def loaded():
    """Import what the commands import lazily, while this process can still read everything."""
    import qref_ros.bag.recovery.repair  # noqa: F401
    import qref_ros.bag.series  # noqa: F401
    import qref_ros.core.experiment  # noqa: F401
    import qref_ros.ros.nodes.attitude_integrator  # noqa: F401
    import qref_ros.ros.nodes.drift_evaluator  # noqa: F401
    import qref_ros.ros.nodes.gyro_emulator  # noqa: F401
    import qref_ros.runs.hil  # noqa: F401
    import qref_ros.runs.pipeline  # noqa: F401
    import qref_ros.runs.record  # noqa: F401
    import qref_ros.studies.engine  # noqa: F401
    import qref_ros.studies.figures  # noqa: F401


@pytest.mark.parametrize('case', CLI_CASES, ids=[case.label for case in CLI_CASES])
def test_qref_refuses_in_one_line_and_touches_nothing_else(case, sandbox, capsys):
    prepare(case, sandbox)
    before = snapshot(sandbox)
    code, out, err = run_case(case, capsys)
    assert code == case.code, out + err
    line = one_line(err, code)
    for word in case.words:
        assert word in (line if code != 0 else out), (word, line or out)
    assert not touched(before, snapshot(sandbox), case.outputs)


def _can_switch_user() -> bool:
    try:
        os.seteuid(NOBODY)
    except OSError:
        return False
    os.seteuid(0)
    return True


# --- node cases, as processes ----------------------------------------------------------------

@dataclass(frozen=True)
class NodeCase:
    """One node start and the one line it must refuse with (exit code 2)."""

    node: str
    params: Dict[str, str] = field(default_factory=dict)
    """``-p name:=text`` overrides, as a user types them."""
    words: Tuple[str, ...] = ()
    params_file: Optional[bytes] = None
    """Given as ``--params-file p.yaml`` (written to the sandbox)."""
    raw: Tuple[str, ...] = ()
    """More ROS arguments, verbatim."""
    env: Dict[str, str] = field(default_factory=dict)
    """Environment variables over the test's (ROS_DOMAIN_ID included)."""

    @property
    def label(self) -> str:
        """Return the test id: the node and its arguments."""
        args = ' '.join([f'{k}={v}' for k, v in self.env.items()]
                        + [f'{k}:={v}' for k, v in self.params.items()])
        extra = '' if self.params_file is None else ' --params-file <' + re.sub(
            r'\s+', ' ', self.params_file.decode('utf-8', 'replace'))[-40:]
        return f'{self.node} {args}{extra} {" ".join(self.raw)}'.strip()[:110]

    def start(self, box: Path, logs: Path, domain: int) -> NodeProcess:
        """Start the node in ``box`` on ``domain``; its stderr goes to a log in ``logs``."""
        params_file = [] if self.params_file is None else ['--params-file', 'p.yaml']
        return NodeProcess(self.node, self.params, domain, logs,
                           ros_args=[*params_file, *self.raw], cwd=box, stdout=False,
                           env={'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4', 'ROS_LOG_DIR': str(logs),
                                **self.env})


def n(node: str, words: Sequence[str], **params: str) -> NodeCase:
    """Return a node row."""
    return NodeCase(node, dict(params), tuple(words))


REALTIME_NOW = {'clock': 'realtime', 'min_subscribers': '[0,0,0]'}
NODE_CASES = [
    n('gyro_emulator', ('dt = nan', 'finite'), dt='.nan'),
    n('gyro_emulator', ("dt = '1e400'", 'must be a double'), dt='1e400'),
    n('gyro_emulator', ('dt = 0.0', '(0, 10]'), dt='0.0'),
    n('gyro_emulator', ('dt = 20.0', '(0, 10]'), dt='20.0'),
    n('gyro_emulator', ('dt = 1e-10', 'whole number of nanoseconds'), dt='1e-10'),
    n('gyro_emulator', ('duration = 3000000000.0', 'at most 2147483647 s'), duration='3e9'),
    # start_time 0 in real time: tact 0 is stamped when published; checked at start now
    n('gyro_emulator', ('duration = 400000000.0', 'started now', '2147483647'), dt='1.0',
      duration='4e8', **REALTIME_NOW),
    n('gyro_emulator', ('duration = 400000000.0', 'started now'), dt='1.0', duration='4e8',
      clock='fast', min_subscribers='[0,0,0]'),
    n('gyro_emulator', ('start_time = 3000000000.0', '[0, 2147483647]'), start_time='3e9'),
    n('gyro_emulator', ('start_time = 2147483000.0', 'stamps up to 2147484000'), dt='1.0',
      duration='1000.0', start_time='2147483000.0'),
    n('gyro_emulator', ('start_time = -1.0', '[0, inf]'), start_time='-1.0'),
    n('gyro_emulator', ('rate_factor = 0.0', '[0.001, 1000]'), rate_factor='0.0'),
    n('gyro_emulator', ('min_subscribers = []', 'empty list'), min_subscribers='[]'),
    n('gyro_emulator', ('min_subscribers = [1.5, 2.0, 1.0]', 'list of integers'),
      min_subscribers='[1.5,2.0,1.0]'),
    n('gyro_emulator', ('min_subscribers = [1, 1]', '3 integers'), min_subscribers='[1,1]'),
    n('gyro_emulator', ("flow_control_topic = 'bad topic!'", 'not a valid ROS topic name'),
      clock='fast', flow_control_topic='bad topic!'),
    n('gyro_emulator', ("flow_control_topic = '1abc'", 'must not start with a number'),
      flow_control_topic='1abc'),
    n('gyro_emulator', ("report_file = 'notes'", 'not a regular file'), report_file='notes'),
    n('gyro_emulator', ("report_file = 'missing/r.json'", 'missing does not exist'),
      report_file='missing/r.json'),
    n('gyro_emulator', ("lateness_file = 'a_file/l.bin'", 'a_file is not a directory'),
      lateness_file='a_file/l.bin'),
    n('gyro_emulator', ("model = 'wobble'", 'precession'), model='wobble'),
    n('gyro_emulator', ('xi = 0.6', 'eta = 0.6', 'must be 1'), xi='0.6', eta='0.6'),
    n('gyro_emulator', ('qos_depth = 0', '[1, 100000]'), qos_depth='0'),
    NodeCase('gyro_emulator', words=("dt = '1_0'", 'must be a double'),
             params_file=_yaml('dt: 1_0')),
    NodeCase('gyro_emulator', words=('ROS arguments are not allowed', 'params file'),
             params_file=_yaml('dt: [0.1')),
    NodeCase('gyro_emulator', words=('ROS arguments are not allowed', "'-p dt:='"),
             raw=('-p', 'dt:=')),
    n('attitude_integrator', ("algorithm = 'rk99'", 'third_order'), algorithm='rk99'),
    n('attitude_integrator', ("input = 'telepathy'", 'delta_angle'), input='telepathy'),
    n('attitude_integrator', ('initial_orientation', 'not all zero'), alignment='given',
      initial_orientation='[0.0,0.0,0.0,0.0]'),
    # a directory as report_file: refused at start, not found out at exit
    n('attitude_integrator', ("report_file = 'notes'", 'not a regular file'),
      report_file='notes'),
    n('attitude_integrator', ("qos_reliability = 'sometimes'", 'reliable, best_effort'),
      qos_reliability='sometimes'),
    n('attitude_integrator', ("normalize = 'maybe'", 'must be a bool'), normalize='maybe'),
    n('drift_evaluator', ("bag = 'bag'", 'exists', '-p overwrite:=true'), bag='bag'),
    n('drift_evaluator', ("bag = 'notes'", 'not a bag', 'todo.txt', 'not deleting'),
      bag='notes', overwrite='true'),
    n('drift_evaluator', ("bag = 'a_file/b'", 'a_file is not a directory'), bag='a_file/b'),
    n('drift_evaluator', ("bag = 'a_file'", 'is a file'), bag='a_file', overwrite='true'),
    n('drift_evaluator', ("bag = 'link'", 'symbolic link'), bag='link', overwrite='true'),
    n('drift_evaluator', ("estimate_topic = '1abc'", 'not a valid ROS topic name'),
      estimate_topic='1abc'),
    n('drift_evaluator', ("truth_topic = 'a//b'", "repeated '/'"), truth_topic='a//b'),
    n('drift_evaluator', ("bag_topics = ['imu/data_raw', 'bad!']", "'bad!' is not a valid"),
      bag='new', bag_topics='[imu/data_raw,bad!]'),
    n('drift_evaluator', ("bag_topics = '/tf'", 'pipeline topics'), bag='new',
      bag_topics='[/tf]'),
    n('drift_evaluator', ('flush_period = 0.0', '[0.01, 3600]'), flush_period='0.0'),
    n('drift_evaluator', ('restart_after = 0.0', '(0, 1e+09]'), restart_after='0.0'),
    n('drift_evaluator', ("frame = 'sideways'", 'inertial, body'), frame='sideways'),
    n('drift_evaluator', ("compression = 'brotli'", 'none, zstd, lz4'), compression='brotli'),
    *[NodeCase(node, words=(f"ROS_DOMAIN_ID = '{value}'", *DOMAIN_WORDS),
               env={'ROS_DOMAIN_ID': value})
      for node, value in (('gyro_emulator', '233'), ('consumers', 'abc'),
                          ('drift_evaluator', '1e3'))],
]
NODES_AT_ONCE = 2


@dataclass
class NodeRun:
    """What a node case did."""

    code: int
    stderr: str
    seconds: float
    touched: List[str]


@pytest.fixture(scope='module')
def node_runs(tmp_path_factory, filled) -> Dict[str, NodeRun]:
    """Run every node case, NODES_AT_ONCE at a time; their results by case id."""
    logs = tmp_path_factory.mktemp('ros_logs')
    results: Dict[str, NodeRun] = {}
    assert len({case.label for case in NODE_CASES}) == len(NODE_CASES)
    pending = list(NODE_CASES)
    running: List[Tuple[NodeCase, Path, NodeProcess, float, Dict, int]] = []
    while pending or running:
        while pending and len(running) < NODES_AT_ONCE:
            case = pending.pop(0)
            box = _copy(filled, 'qref-node-')
            if case.params_file is not None:
                (box / 'p.yaml').write_bytes(case.params_file)
            _lock(box)
            before = snapshot(box)
            domain = domains.claim()
            proc = case.start(box, logs, domain)
            running.append((case, box, proc, time.monotonic(), before, domain))
        for entry in list(running):
            case, box, proc, begin, before, domain = entry
            code = proc.poll()
            if code is None and time.monotonic() - begin < 4 * CASE_LIMIT_S:
                continue
            if code is None:
                proc.stop()
                code = proc.poll()
            seconds = time.monotonic() - begin
            domains.release(domain)
            results[case.label] = NodeRun(code, proc.output(), seconds,
                                          touched(before, snapshot(box), ()))
            _unlock(box)
            shutil.rmtree(box, ignore_errors=True)
            running.remove(entry)
        time.sleep(0.02)
    return results


@pytest.mark.ros
@pytest.mark.parametrize('case', NODE_CASES, ids=[case.label for case in NODE_CASES])
def test_node_refuses_at_start_in_one_line(case, node_runs):
    run = node_runs[case.label]
    assert run.code == 2, run.stderr
    line = one_line(run.stderr, run.code)
    assert line.startswith(f'{case.node}: error: '), line
    for word in case.words:
        assert word in line, (word, line)
    assert not run.touched
    assert run.seconds < CASE_LIMIT_S


# --- signals: SIGINT and SIGTERM end every command with one line and 128 + the signal ---------

def _catches(pid: int, signum: int) -> bool:
    """Tell whether process ``pid`` has a handler for ``signum`` (its /proc status)."""
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    found = re.search(r'^SigCgt:\s*([0-9a-f]+)$', status, re.MULTILINE)
    return bool(found) and bool(int(found.group(1), 16) >> (signum - 1) & 1)


def _mcap_grows(name: str) -> Callable[[Path], bool]:
    def ready(box: Path) -> bool:
        mcap = box / name / f'{name}_0.mcap'
        return mcap.exists() and mcap.stat().st_size > 300_000
    return ready


def _bag_is_complete(name: str) -> Callable[[Path, str], None]:
    def check(box: Path, line: str) -> None:
        tacts, messages = map(int, re.search(r'the first (\d+) of \d+ tacts .*, (\d+) '
                                             r'messages\)', line).groups())
        info = read_bag_info(box / name)
        assert info.complete and info.state == 'complete' and not info.problems
        assert info.message_count == messages == len(rosbags_messages(box / name))
        assert info.topics['/imu/delta_angle'].message_count == tacts > 0
    return check


def _nothing_left(name: str) -> Callable[[Path, str], None]:
    def check(box: Path, line: str) -> None:
        assert not os.path.lexists(box / name)
    return check


BUSY_CPU_S = 1.2
"""CPU time after which a command is at work, past loading (about 0.5 s here)."""


def _cpu_s(pid: int) -> float:
    """User and system CPU seconds of process ``pid`` so far."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


@dataclass(frozen=True)
class SignalCase:
    """A command signalled once it is at work."""

    argv: Tuple[str, ...]
    signum: int
    kept: str
    """What the one line says after ``interrupted by SIG…; ``."""
    outputs: Tuple[str, ...] = ()
    ready: Callable[[Path], bool] = lambda box: True
    check: Callable[[Path, str], None] = lambda box, line: None

    @property
    def label(self) -> str:
        """Return the test id: the signal and the command line."""
        return f'{signal.Signals(self.signum).name} {" ".join(self.argv)}'


LONG_EVAL = ('eval', '--dt', '1e-4', '--duration', '1e6', '--quiet')
SIGNAL_CASES = [
    SignalCase(LONG_EVAL, signal.SIGINT, 'nothing was written'),
    SignalCase(LONG_EVAL, signal.SIGTERM, 'nothing was written'),
    SignalCase(('table', '--dt', '1e-3', '--duration', '1e5'), signal.SIGTERM,
               'nothing was written'),
    SignalCase(('rates', '--duration', '900000', '--step', '1'), signal.SIGINT,
               'nothing was written'),
    SignalCase(('figures', '--out', 'figs/new', '--dt', '0.01', '--duration', '20000',
                '--quiet'), signal.SIGINT, 'nothing was written', ('figs',),
               check=_nothing_left('figs')),
    SignalCase(('record', '--bag', 'rec', '--dt', '0.001', '--duration', '1000', '--quiet'),
               signal.SIGINT, 'the bag rec is complete with the first', ('rec',),
               _mcap_grows('rec'), _bag_is_complete('rec')),
    SignalCase(('record', '--bag', 'rec', '--dt', '0.001', '--duration', '1000', '--quiet'),
               signal.SIGTERM, 'the bag rec is complete with the first', ('rec',),
               _mcap_grows('rec'), _bag_is_complete('rec')),
    SignalCase(('record', '--bag', 'rec', '--dt', '0.001', '--duration', '1000',
                '--compression', 'zstd', '--quiet'), signal.SIGTERM,
               'the bag rec is complete with the first', ('rec',),
               lambda box: (box / 'rec' / 'rec_0.mcap').exists()
               and (box / 'rec' / 'rec_0.mcap').stat().st_size > 50_000,
               _bag_is_complete('rec')),
]


@pytest.mark.parametrize('case', SIGNAL_CASES, ids=[case.label for case in SIGNAL_CASES])
def test_a_signal_ends_a_command_quietly_with_its_output_finished(case, sandbox):
    before = snapshot(sandbox)
    begin = time.monotonic()
    proc = subprocess.Popen([PYTHON, '-m', 'qref_ros', *case.argv], cwd=sandbox,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        while not (_catches(proc.pid, signal.SIGTERM) and _cpu_s(proc.pid) > BUSY_CPU_S
                   and case.ready(sandbox)):
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() - begin < 6 * CASE_LIMIT_S, 'never got to work'
            time.sleep(0.02)
        time.sleep(0.2)  # well inside the work
        signalled = time.monotonic()
        proc.send_signal(case.signum)
        _, err = proc.communicate(timeout=CASE_LIMIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    elapsed = time.monotonic() - signalled
    assert proc.returncode == 128 + case.signum, err
    line = one_line(err, proc.returncode)
    name = signal.Signals(case.signum).name
    assert line.startswith(f'qref {case.argv[0]}: interrupted by {name}; {case.kept}'), line
    case.check(sandbox, line)
    assert not touched(before, snapshot(sandbox), case.outputs)
    assert elapsed < CASE_LIMIT_S


# --- damaged bags: read past the damage, repair what can be, say what was lost -----------------

@pytest.fixture(scope='module')
def recorded(tmp_path_factory) -> Tuple[Path, bytes, Layout]:
    """Record the pipeline's bag (3 s at 1 kHz, 4 chunks); give it, its bytes, its layout."""
    bag = tmp_path_factory.mktemp('rec') / 'rec'
    assert cli.main(['record', '--bag', str(bag), '--dt', '0.001', '--duration', '3',
                     '--start-time', '1700000000', '--quiet']) == 0
    mcap = bag / 'rec_0.mcap'
    return bag, mcap.read_bytes(), layout(mcap)


def _flip(offset: Callable[[Layout], int]) -> Callable[[bytes, Layout], Tuple[bytes, int]]:
    def damage(data: bytes, lay: Layout) -> Tuple[bytes, int]:
        changed = bytearray(data)
        changed[offset(lay)] ^= 0x5A
        return bytes(changed), 1 if lay.changed_chunks(data, bytes(changed)) else 0
    return damage


def _cut(at: Callable[[Layout], int]) -> Callable[[bytes, Layout], Tuple[bytes, int]]:
    def damage(data: bytes, lay: Layout) -> Tuple[bytes, int]:
        cut = at(lay)
        return data[:cut], 1 if lay.count(lay.whole_before(cut)) < lay.total else 0
    return damage


def _zero_page(fraction: float) -> Callable[[bytes, Layout], Tuple[bytes, int]]:
    def damage(data: bytes, lay: Layout) -> Tuple[bytes, int]:
        page = int(fraction * ((lay.size - 1) // 4096))
        changed = bytearray(data)
        end = min(len(data), (page + 1) * 4096)
        changed[page * 4096:end] = bytes(end - page * 4096)
        return bytes(changed), 1 if lay.changed_chunks(data, bytes(changed)) else 0
    return damage


def _in_chunk(index: int, seed: int) -> Callable[[Layout], int]:
    def offset(lay: Layout) -> int:
        span = lay.chunks[index % len(lay.chunks)]
        return random.Random(seed).randrange(span.start + 40, span.end)
    return offset


DAMAGE = {
    'cut in chunk 1': _cut(lambda lay: lay.chunks[1].start + 100),
    'cut after the header': _cut(lambda lay: lay.header_end + 10),
    'cut at the last byte': _cut(lambda lay: lay.size - 1),
    'cut in the summary': _cut(lambda lay: lay.chunks[-1].end + 50),
    'zeroed first page': _zero_page(0.0),
    'zeroed page at 40 %': _zero_page(0.4),
    'zeroed page at 80 %': _zero_page(0.8),
    'zeroed last page': _zero_page(1.0),
    **{f'flipped byte {k} (chunk {k % 4})': _flip(_in_chunk(k, 100 + k)) for k in range(6)},
    'flipped byte in the footer': _flip(lambda lay: lay.size - 20),
    'flipped magic': _flip(lambda lay: 2),
    'junk after the end (a second writer)': lambda data, lay: (
        data + bytes(random.Random(5).randrange(256) for _ in range(3000)), 0),
    'a second stream appended': lambda data, lay: (data + data, 1),
}


@pytest.mark.parametrize('command', ['bag-info', 'bag-repair'])
@pytest.mark.parametrize('damage', DAMAGE)
def test_a_damaged_bag_is_read_and_repaired_in_one_line(damage, command, recorded, sandbox,
                                                        capsys):
    source, data, lay = recorded
    damaged, repair_code = DAMAGE[damage](data, lay)
    damaged_copy(source, sandbox / 'rec', damaged)
    before = snapshot(sandbox)
    expected = 0 if command == 'bag-info' else repair_code
    code, out, err = run_case(c(command, 'rec', code=expected), capsys)
    assert code == expected, out + err
    line = one_line(err, code)
    if code:
        assert line.startswith('qref bag-repair: data lost in bag rec: '), line
    info = read_bag_info(sandbox / 'rec')
    if command == 'bag-info':
        assert f'messages          {info.message_count}\n' in out
        assert not touched(before, snapshot(sandbox), ())
    else:
        assert info.complete and not list((sandbox / 'rec').glob('.repair-*'))
        assert len(rosbags_messages(sandbox / 'rec')) == info.message_count
        assert not touched(before, snapshot(sandbox), ('rec',))


# --- encodings of what is printed ---------------------------------------------------------------

def test_an_ascii_terminal_gets_escapes_not_an_error(sandbox):
    """Output text the terminal's encoding lacks (φ, Δ) is escaped: exit 0, stderr empty."""
    run = subprocess.run([PYTHON, '-m', 'qref_ros', 'table', '--dt', '1', '--duration', '100'],
                         cwd=sandbox, capture_output=True, timeout=CASE_LIMIT_S * 2,
                         env=dict(os.environ, PYTHONIOENCODING='ascii'))
    assert run.returncode == 0 and run.stderr == b'', run.stderr
    assert b'\\u03c6' in run.stdout
    run.stdout.decode('ascii')


def test_a_path_that_is_not_utf8_is_named_in_one_line(sandbox):
    run = subprocess.run([PYTHON.encode(), b'-m', b'qref_ros', b'record', b'--bag',
                          b'a_file/\xff\xfe', b'--quiet'], cwd=sandbox, capture_output=True,
                         timeout=CASE_LIMIT_S * 2)
    assert run.returncode == 2
    line = one_line(run.stderr.decode('utf-8', 'replace'), 2)
    assert line.startswith("qref record: error: --bag = 'a_file/\\udcff\\udcfe' is not "
                           'allowed'), line


# --- one YAML rule: --config reads a file as the nodes' --params-file does ----------------------

SCALARS = ['1e-1', '1E3', '+0.1', '-0', '0.0e+0', '1.', '.5', '0x1F', '-0x10', '010', '08',
           '0x1p3', 'nan', 'inf', '-Infinity', '.nan', '.NaN', '-.inf', '+.INF', '1e400',
           '1e-400', '2e-310', '99999999999999999999', '9223372036854775807',
           '-9223372036854775809', '1_000', '1e', 'abc', '~', 'null', 'Null', '"0.1"', "'7'",
           '2024-01-01', '1:30', 'y', 'Y', 'n', 'yes', 'No', 'on', 'OFF', 'true', 'False',
           '[1, 2]', '[0.5, 1.5]', '[a, b]', '[true, false]', '1' + '0' * 30]


@pytest.fixture(scope='module')
def both_readings(tmp_path_factory) -> Tuple[Dict[str, object], Dict[str, object]]:
    """One file of every scalar, as --config reads it and as rcl (a node) reads it."""
    from qref_ros.config import load_parameter_file
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    path = tmp_path_factory.mktemp('yaml') / 'scalars.yaml'
    path.write_bytes(_yaml(*(f'v{i}: {text}' for i, text in enumerate(SCALARS))))
    context = rclpy.context.Context()
    rclpy.init(context=context, args=['x', '--ros-args', '--params-file', str(path)],
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node('scalars', context=context, start_parameter_services=False)
        ros = {name: p.value for name, p in node._parameter_overrides.items()}
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return load_parameter_file(path), ros


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and a != a:
        return b != b
    return type(a) is type(b) and a == b


@pytest.mark.parametrize('index', range(len(SCALARS)), ids=SCALARS)
def test_config_types_a_value_as_the_nodes_do(index, both_readings):
    ours, ros = both_readings
    name = f'v{index}'
    theirs = ros[name]
    theirs = list(theirs) if not isinstance(theirs, (str, bool, int, float)) else theirs
    assert _same(ours[name], theirs), (SCALARS[index], ours[name], theirs)


def test_the_suite_is_large_enough():
    cases = (len(CLI_CASES) + len(NODE_CASES) + len(SIGNAL_CASES) + 2 * len(DAMAGE) + 2)
    assert cases >= 150, cases

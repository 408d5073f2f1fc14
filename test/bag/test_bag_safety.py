"""
Overwriting deletes only bags; reading anything that is not an MCAP bag says so in one line.

Overwrite: BagWriter (and through it ``qref record --overwrite``, ``qref run --overwrite``
and drift_evaluator's ``-p overwrite:=true``) clears a directory only when it is a rosbag2
bag, and names what is in the way otherwise, touching nothing. Reading: read_bag_info,
iter_messages and ``qref bag-info`` refuse empty, foreign and other-format files with one
line naming the file, and read a damaged bag past its damage, saying what was unreadable.
"""

from __future__ import annotations

import os
from pathlib import Path
import random
import shutil

import pytest
from qref_ros.bag import BagError, BagWriter, iter_messages, read_bag_info
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores
from sensor_msgs.msg import Imu
from support.bags import (assert_one_line, damaged_copy, layout, rosbags_messages, run_cli,
                          tree_hashes)

MAGIC = b'\x89MCAP0\r\n'


def _writing(path: Path, n: int = 3) -> BagWriter:
    """Return an open writer of a bag of ``n`` Imu messages, all handed to the kernel."""
    writer = BagWriter(path)
    writer.add_topic('imu', 'sensor_msgs/msg/Imu')
    for i in range(n):
        writer.write('imu', i, serialize_message(Imu()))
    writer.flush()
    return writer


def _our_bag(path: Path, n: int = 3) -> Path:
    _writing(path, n).close()
    return path


def _rosbags_bag(path: Path) -> Path:
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/imu', 'sensor_msgs/msg/Imu', typestore=store)
        writer.write(conn, 1, serialize_message(Imu()))
    return path


def _mcap_of(path: Path) -> Path:
    (mcap,) = path.glob('*.mcap')
    return mcap


def test_record_overwrite_refuses_a_folder_of_yaml_files(tmp_path, capsys):
    """`qref record --bag myparams --overwrite` on a folder of the user's deletes nothing."""
    folder = tmp_path / 'myparams'
    folder.mkdir()
    (folder / 'a.yaml').write_text('a: 1\n')
    (folder / 'b.yaml').write_text('b: 2\n')
    before = tree_hashes(tmp_path)
    code, out, err = run_cli(capsys, ['record', '--bag', folder, '--overwrite', '--dt', '0.1',
                                      '--duration', '1', '--quiet'])
    assert code == 2 and out == ''
    assert assert_one_line(err, code) == (
        f"qref record: error: --bag = '{folder}' is not allowed: it exists and is not a bag "
        'directory (it holds a.yaml, b.yaml, which are not part of a bag); not deleting it')
    assert tree_hashes(tmp_path) == before


def _plus(name: str):
    def make(bag: Path) -> str:
        target = bag / name.rstrip('/')
        if name.endswith('/'):
            target.mkdir()
        else:
            target.write_text('keep me')
        return name
    return make


def _plus_link(bag: Path) -> str:
    outside = bag.parent / 'outside.txt'
    outside.write_text('outside the bag')
    (bag / 'link').symlink_to(outside)
    return 'link'


def _user_metadata(bag: Path) -> str:
    shutil.rmtree(bag)
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('robot: {name: r2}\n')
    return 'metadata.yaml'


def _metadata_listing_user_files(bag: Path) -> str:
    text = (bag / 'metadata.yaml').read_text().replace('bag_0.mcap', 'a.yaml')
    _mcap_of(bag).unlink()
    (bag / 'metadata.yaml').write_text(text)
    (bag / 'a.yaml').write_text('a: 1\n')
    return 'a.yaml'


def _foreign_mcap_only(bag: Path) -> str:
    shutil.rmtree(bag)
    _rosbags_bag(bag)
    (bag / 'metadata.yaml').unlink()
    return _mcap_of(bag).name


REFUSED = {'a user file beside the bag': _plus('notes.txt'),
           'a folder beside the bag': _plus('src/'),
           'a symbolic link out of the bag': _plus_link,
           "the user's own metadata.yaml": _user_metadata,
           'a metadata.yaml listing non-bag files': _metadata_listing_user_files,
           "an MCAP that is not this package's, without metadata.yaml": _foreign_mcap_only}


@pytest.mark.parametrize('case', REFUSED)
def test_overwrite_refuses_what_is_not_a_bag(tmp_path, case):
    bag = _our_bag(tmp_path / 'bag')
    name = REFUSED[case](bag)
    before = tree_hashes(tmp_path)
    with pytest.raises(BagError) as refused:
        BagWriter(bag, overwrite=True)
    text = str(refused.value)
    assert text.startswith(f'{bag} exists and is not a bag directory (it holds ')
    assert name in text and text.endswith('not deleting it') and '\n' not in text
    assert tree_hashes(tmp_path) == before


def test_overwrite_refuses_a_file_and_a_symlink(tmp_path):
    file = tmp_path / 'file'
    file.write_text('x')
    with pytest.raises(BagError, match=f'^{file} exists and is a file, not a bag directory'):
        BagWriter(file, overwrite=True)
    bag = _our_bag(tmp_path / 'bag')
    link = tmp_path / 'link'
    link.symlink_to(bag)
    before = tree_hashes(tmp_path)
    with pytest.raises(BagError, match=f'^{link} is a symbolic link; not replacing it'):
        BagWriter(link, overwrite=True)
    assert tree_hashes(tmp_path) == before


def _with_leftovers(bag: Path) -> None:
    (bag / '.metadata.yaml.tmp').write_text('partial')
    (bag / 'bag_0.mcap.damaged').write_bytes(_mcap_of(bag).read_bytes())
    (bag / 'bag_0.mcap.damaged.1').write_bytes(b'')
    tmp = bag / '.repair-x1y2'
    tmp.mkdir()
    (tmp / 'metadata.yaml').write_text('partial')
    (tmp / 'bag_0.mcap').write_bytes(MAGIC)


def _rosbags(bag: Path) -> None:
    shutil.rmtree(bag)
    _rosbags_bag(bag)


REPLACED = {'a bag of this package': lambda bag: None,
            'a bag with repair and writer leftovers': _with_leftovers,
            'a bag rosbags wrote': _rosbags,
            'a bag of this package without metadata.yaml':
                lambda bag: (bag / 'metadata.yaml').unlink(),
            'an empty directory': lambda bag: shutil.rmtree(bag) or bag.mkdir()}


@pytest.mark.parametrize('case', REPLACED)
def test_overwrite_replaces_a_bag(tmp_path, case):
    bag = _our_bag(tmp_path / 'bag')
    REPLACED[case](bag)
    (tmp_path / 'beside.txt').write_text('beside the bag')
    with BagWriter(bag, overwrite=True) as writer:
        writer.add_topic('imu', 'sensor_msgs/msg/Imu')
        writer.write('imu', 7, serialize_message(Imu()))
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap', 'metadata.yaml']
    assert (tmp_path / 'beside.txt').read_text() == 'beside the bag'
    assert [t for _, t, _ in rosbags_messages(bag)] == [7]


def test_overwrite_of_the_current_directory(tmp_path, monkeypatch, capsys):
    """`--bag .` names the directory in words and keeps a working directory valid."""
    bag = _our_bag(tmp_path / 'here')
    monkeypatch.chdir(bag)
    with BagWriter('.', overwrite=True) as writer:
        writer.add_topic('imu', 'sensor_msgs/msg/Imu')
    assert sorted(p.name for p in bag.iterdir()) == ['here_0.mcap', 'metadata.yaml']
    other = tmp_path / 'notes'
    other.mkdir()
    (other / 'todo.txt').write_text('x')
    monkeypatch.chdir(other)
    code, out, err = run_cli(capsys, ['record', '--bag', '.', '--overwrite', '--dt', '0.1',
                                      '--duration', '1', '--quiet'])
    line = assert_one_line(err, code)
    assert code == 2 and f"--bag = '.' ({other}) is not allowed: it exists and is not a bag " \
        'directory (it holds todo.txt' in line and 'PosixPath' not in line
    assert (other / 'todo.txt').read_text() == 'x'


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


NOT_MCAP = [
    ('empty.mcap', b'', 'not an MCAP file: {p} is empty (0 bytes)'),
    ('three.mcap', b'hi\n', 'not an MCAP file: {p} does not start with the MCAP magic (3 bytes)'),
    ('cut.mcap', MAGIC[:5], '{p} holds only 5 bytes, less than an MCAP header: there is '
     'nothing to read'),
    ('noise.mcap', bytes(random.Random(3).randrange(256) for _ in range(9000)),
     'not an MCAP file: {p} does not start with the MCAP magic (4096+ bytes)'),
    ('old.db3', b'SQLite format 3\x00' + bytes(4080),
     '{p}: sqlite3 bags are not supported: convert it to MCAP with `ros2 bag convert` '
     '(rosbag2_storage_mcap)'),
    ('old.bag', b'#ROSBAG V2.0\nE\x00\x00\x00' + bytes(100),
     '{p}: ROS 1 bags are not supported: convert with `rosbags-convert`'),
]


@pytest.mark.parametrize('name, data, message', NOT_MCAP, ids=[c[0] for c in NOT_MCAP])
def test_reading_refuses_a_file_that_is_not_mcap(tmp_path, capsys, name, data, message):
    path = _write(tmp_path / name, data)
    expected = message.format(p=path)
    for read in (read_bag_info, lambda p: list(iter_messages(p))):
        with pytest.raises(BagError) as refused:
            read(path)
        assert str(refused.value) == expected
    code, out, err = run_cli(capsys, ['bag-info', path])
    assert code == 2 and out == ''
    assert assert_one_line(err, code) == f'qref bag-info: error: {expected}'


def _garbage_dir(d: Path) -> str:
    (d / 'notes.txt').write_text('x')
    return f'no bag at {d}: it holds neither a metadata.yaml nor an .mcap file'


def _bad_yaml(d: Path) -> str:
    (d / 'metadata.yaml').write_text('rosbag2_bagfile_information:\n  version: [9\n')
    return f"{d}/metadata.yaml is not valid YAML: expected ',' or ']', but got"


def _nested_yaml(d: Path) -> str:
    (d / 'metadata.yaml').write_text('[' * 3000 + ']' * 3000 + '\n')
    return f'{d}/metadata.yaml is not a rosbag2 metadata.yaml: it is nested too deeply'


def _not_utf8(d: Path) -> str:
    (d / 'metadata.yaml').write_bytes(b'version: \xff\xfe\n')
    return f'{d}/metadata.yaml is not UTF-8 text, so not a rosbag2 metadata.yaml'


def _missing_file(d: Path) -> str:
    _our_bag(d / 'b')
    for p in (d / 'b').iterdir():
        p.rename(d / p.name)
    (d / 'b').rmdir()
    (d / 'b_0.mcap').unlink()
    return f'bag {d}: metadata.yaml lists b_0.mcap, but b_0.mcap is missing'


def _sqlite_bag_dir(d: Path) -> str:
    (d / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n'
        '  relative_file_paths: [x_0.db3]\n')
    (d / 'x_0.db3').write_bytes(b'SQLite format 3\x00' + bytes(100))
    return (f'bag {d}: sqlite3 bags are not supported: convert it to MCAP with `ros2 bag '
            'convert` (rosbag2_storage_mcap)')


def _listed_empty(d: Path) -> str:
    _missing_file(d)
    (d / 'b_0.mcap').write_bytes(b'')
    return f'not an MCAP file: {d}/b_0.mcap is empty (0 bytes)'


def _garbage_mcap(d: Path) -> str:
    (d / 'data.mcap').write_text('definitely not\n')
    return f'not an MCAP file: {d}/data.mcap does not start with the MCAP magic'


BAD_DIRS = {'garbage files': _garbage_dir, 'invalid metadata.yaml': _bad_yaml,
            'a deeply nested metadata.yaml': _nested_yaml, 'non-UTF-8 metadata.yaml': _not_utf8,
            'a listed file missing': _missing_file, 'an sqlite3 bag': _sqlite_bag_dir,
            'a listed 0-byte file': _listed_empty, 'a garbage .mcap': _garbage_mcap}


@pytest.mark.parametrize('case', BAD_DIRS)
def test_reading_refuses_a_directory_that_is_not_a_bag(tmp_path, capsys, case):
    d = tmp_path / 'd'
    d.mkdir()
    start = BAD_DIRS[case](d)
    with pytest.raises(BagError) as refused:
        read_bag_info(d)
    assert str(refused.value).startswith(start) and '\n' not in str(refused.value)
    code, out, err = run_cli(capsys, ['bag-info', d])
    assert code == 2 and out == '' and '1970' not in err
    assert assert_one_line(err, code).startswith(f'qref bag-info: error: {start}')


def test_bag_info_on_dot_names_the_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, ['bag-info', '.'])
    assert code == 2 and assert_one_line(err, code) == (
        f'qref bag-info: error: no bag at . ({tmp_path}): it holds neither a metadata.yaml '
        'nor an .mcap file')


@pytest.fixture(scope='module')
def pipeline_bag(tmp_path_factory):
    from qref_ros.cli import main as cli

    bag = tmp_path_factory.mktemp('pipe') / 'p'
    assert cli.main(['record', '--bag', str(bag), '--dt', '0.001', '--duration', '3',
                     '--start-time', '1700000000', '--quiet']) == 0
    return bag, layout(bag / 'p_0.mcap')


def test_bag_info_reads_past_damage_and_says_where(pipeline_bag, tmp_path, capsys):
    bag, lay = pipeline_bag
    data = (bag / 'p_0.mcap').read_bytes()
    span = lay.chunks[1]
    damaged = bytearray(data)
    damaged[span.start + 12345] ^= 0x20
    work = tmp_path / 'p'
    damaged_copy(bag, work, bytes(damaged))
    before = tree_hashes(tmp_path)
    code, out, err = run_cli(capsys, ['bag-info', work])
    assert code == 0 and err == ''
    lost = len(span.messages)
    assert f'bag               {work} (damaged)' in out
    assert f'messages          {lay.total - lost}\n' in out
    assert f'problem           p_0.mcap: bytes {span.start}-' in out
    assert 'unreadable (chunk fails its CRC)' in out
    assert f'problem           p_0.mcap: 1 chunk and {lost} messages lost (counted by the ' \
        'summary)' in out
    assert tree_hashes(tmp_path) == before
    assert sum(1 for _ in iter_messages(work)) == lay.total - lost
    info = read_bag_info(work)
    assert info.state == 'damaged' and info.messages_lost == lost and info.chunks_lost == 1


def test_bag_info_on_a_cut_bag(pipeline_bag, tmp_path, capsys):
    bag, lay = pipeline_bag
    data = (bag / 'p_0.mcap').read_bytes()
    cut = lay.chunks[2].start + 100
    work = tmp_path / 'p'
    damaged_copy(bag, work, data[:cut])
    code, out, err = run_cli(capsys, ['bag-info', work])
    assert code == 0 and err == ''
    assert f'bag               {work} (cut)' in out
    assert f'p_0.mcap is cut: bytes {lay.chunks[2].start}-{cut} are an incomplete record' in out
    assert f'messages          {lay.count({0, 1})}\n' in out
    info = read_bag_info(work)
    assert info.incomplete_tail == {'p_0.mcap': info.incomplete_tail['p_0.mcap']}
    assert info.messages_lost == lay.total - lay.count({0, 1})  # metadata.yaml listed them


def test_single_file_with_a_damaged_magic_is_still_read(pipeline_bag, tmp_path):
    bag, lay = pipeline_bag
    data = bytearray((bag / 'p_0.mcap').read_bytes())
    data[2] ^= 0xFF
    path = _write(tmp_path / 'x.mcap', bytes(data))
    info = read_bag_info(path)
    assert info.message_count == lay.total and info.state == 'damaged'
    assert info.problems == ['x.mcap: bytes 0-8 unreadable (the MCAP magic at the start is '
                             'damaged)']


@pytest.mark.skipif(not hasattr(os, 'mkfifo'), reason='needs FIFOs')
def test_something_neither_file_nor_directory(tmp_path):
    fifo = tmp_path / 'pipe'
    os.mkfifo(fifo)
    with pytest.raises(BagError, match=f'^no bag at {fifo}: it is neither a file nor a '
                                       'directory$'):
        read_bag_info(fifo)


# --- a bag being written: its writer holds a lock; nothing else may move or delete its file --

def test_a_bag_being_written_is_neither_repaired_nor_replaced(tmp_path, capsys):
    """A repair renamed a live recorder's file to .damaged, and it went on writing there."""
    bag = tmp_path / 'live'
    writer = _writing(bag)
    try:
        before = tree_hashes(tmp_path)
        code, _, err = run_cli(capsys, ['bag-repair', bag])
        assert code == 2 and 'is being written' in assert_one_line(err, code), err
        code, _, err = run_cli(capsys, ['record', '--duration', '1', '--bag', bag,
                                        '--overwrite', '--quiet'])
        line = assert_one_line(err, code)
        assert code == 2 and 'live_0.mcap is being written' in line and 'not deleting' in line
        with pytest.raises(BagError, match='being written by a running recorder'):
            BagWriter(bag, overwrite=True)
        info = read_bag_info(bag)
        assert info.state == 'being written' and info.message_count == 3
        assert tree_hashes(tmp_path) == before
    finally:
        writer.close()
    assert read_bag_info(bag).state == 'complete'
    code, _, err = run_cli(capsys, ['bag-repair', bag])
    assert code == 0, err


def test_a_killed_writer_leaves_no_lock_so_its_bag_can_be_repaired(tmp_path):
    import signal
    import subprocess
    import sys

    bag = tmp_path / 'killed'
    script = ('import sys, time\n'
              'from qref_ros.bag import BagWriter\n'
              'from rclpy.serialization import serialize_message\n'
              'from sensor_msgs.msg import Imu\n'
              f'w = BagWriter({str(bag)!r}, flush_period_s=3600)\n'
              "w.add_topic('imu', 'sensor_msgs/msg/Imu')\n"
              "[w.write('imu', i, serialize_message(Imu())) for i in range(5)]\n"
              'w.flush()\n'
              "print('ready', flush=True)\n"
              'time.sleep(60)\n')
    proc = subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready'
        assert read_bag_info(bag).state == 'being written'
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert read_bag_info(bag).state == 'cut'
    from qref_ros.bag import repair_bag

    report = repair_bag(bag)
    assert report.message_count == 5 and read_bag_info(bag).state == 'complete'

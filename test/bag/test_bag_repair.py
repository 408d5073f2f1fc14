"""
bag-repair keeps every intact chunk around damage and never overwrites the original.

It says exactly what was lost: exit 0 only when nothing was, exit 1 with one line when data
was dropped, exit 2 (one line, nothing changed) when it cannot start.

The bags are the pipeline's own (``qref record``, 18,004 messages in 4 chunks); the expected
losses come from the mcap library's reading of the intact original (support.bags.layout), and
every repaired bag is read back with rosbags, an independent reader.
"""

from __future__ import annotations

import os
from pathlib import Path
import random
import stat
import subprocess
import sys

import pytest
from qref_ros.bag import read_bag_info, repair_bag
from support.bags import (assert_one_line, changed_paths, damaged_copy, Layout, layout,
                          rosbags_messages, run_cli, tree_hashes)
import yaml

START_S = '1700000000'
SEED = 12


@pytest.fixture(scope='module')
def source(tmp_path_factory):
    """Record the pipeline bag (3 s at 1 kHz, uncompressed); give it, its bytes, its layout."""
    return _record(tmp_path_factory.mktemp('src') / 'rec', 'none')


@pytest.fixture(scope='module')
def zstd_source(tmp_path_factory):
    """Record the same bag with zstd chunks."""
    return _record(tmp_path_factory.mktemp('zsrc') / 'zrec', 'zstd')


def _record(bag: Path, compression: str):
    from qref_ros.cli import main as cli

    assert cli.main(['record', '--bag', str(bag), '--dt', '0.001', '--duration', '3',
                     '--start-time', START_S, '--compression', compression, '--quiet']) == 0
    mcap = bag / f'{bag.name}_0.mcap'
    return bag, mcap.read_bytes(), layout(mcap)


def _flip(data: bytes, offsets, rng: random.Random) -> bytes:
    damaged = bytearray(data)
    for offset in offsets:
        damaged[offset] ^= rng.randrange(1, 256)
    return bytes(damaged)


def _repair_cli(capsys, bag: Path, *extra: str):
    """Run bag-repair; check stderr's one line and that only the bag's own files changed."""
    root = bag.parent
    (root / 'notes.txt').write_text('a file beside the bag, never touched')
    before = tree_hashes(root)
    code, out, err = run_cli(capsys, ['bag-repair', bag, *extra])
    line = assert_one_line(err, code)
    name = f'{bag.name}_0.mcap'
    allowed = {f'{bag.name}/{n}' for n in (name, 'metadata.yaml', name + '.damaged')}
    assert changed_paths(before, tree_hashes(root)) <= allowed
    assert not list(bag.glob('.repair-*'))
    return code, out, line


def _check_repaired(bag: Path, lay: Layout, lost: set, damaged: bytes) -> None:
    """Check the repaired bag holds exactly the chunks not lost, and the original is kept."""
    kept = set(range(len(lay.chunks))) - lost
    assert rosbags_messages(bag) == lay.messages(kept)
    assert (bag / f'{bag.name}_0.mcap.damaged').read_bytes() == damaged


@pytest.mark.parametrize('chunk', [0, 1, 2, 3])
def test_one_flipped_byte_in_one_chunk(source, tmp_path, capsys, chunk):
    """Done when: every other chunk's messages kept, the original survives, exit code 1."""
    bag, data, lay = source
    span = lay.chunks[chunk]
    damaged = _flip(data, [(span.start + span.end) // 2], random.Random(chunk))
    work = tmp_path / bag.name
    damaged_copy(bag, work, damaged)
    code, out, line = _repair_cli(capsys, work)
    lost = len(span.messages)
    assert code == 1
    assert line.startswith(f'qref bag-repair: data lost in bag {work}: bytes {span.start}-')
    assert f'1 chunk and {lost} messages lost (counted by the summary)' in line
    assert f'{lay.total - lost} messages recovered' in line
    assert 'kept as rec_0.mcap.damaged' in line
    assert f'recovered         {lay.total - lost} messages' in out
    _check_repaired(work, lay, {chunk}, damaged)
    info = read_bag_info(work)
    assert info.complete and info.message_count == lay.total - lost


def test_one_flipped_byte_as_a_user_runs_it(source, tmp_path):
    """The same through a real process: exit code 1 and one line on stderr."""
    bag, data, lay = source
    span = lay.chunks[1]
    work = tmp_path / bag.name
    damaged_copy(bag, work, _flip(data, [span.start + 5000], random.Random(1)))
    run = subprocess.run([sys.executable, '-m', 'qref_ros', 'bag-repair', str(work)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 1, run.stderr
    assert run.stderr.count('\n') == 1 and 'Traceback' not in run.stderr
    assert f'{len(span.messages)} messages lost' in run.stderr
    assert len(rosbags_messages(work)) == lay.total - len(span.messages)


def _fractions(seed: int, count: int) -> list:
    """One random point in each of ``count`` equal parts of [0, 1), seeded."""
    rng = random.Random(seed)
    return [(i + rng.random()) / count for i in range(count)]


FRACTIONS = _fractions(SEED, 24)
"""Where the random flips go, as fractions of the file size."""


@pytest.mark.parametrize('fraction', FRACTIONS, ids=[f'{f:.4f}' for f in FRACTIONS])
def test_flipped_byte_at_random_offsets(source, tmp_path, capsys, fraction):
    """Anywhere: exactly the chunk holding the byte is lost (none outside chunks)."""
    bag, data, lay = source
    offset = int(fraction * lay.size)
    damaged = _flip(data, [offset], random.Random(offset))
    lost = lay.changed_chunks(data, damaged)
    work = tmp_path / bag.name
    damaged_copy(bag, work, damaged)
    code, out, line = _repair_cli(capsys, work)
    assert code == (1 if lost else 0), line
    if lost:
        assert f'{len(lost)} chunk and {lay.count(lost)} messages lost' in line
        _check_repaired(work, lay, lost, damaged)
    else:
        assert rosbags_messages(work) == lay.messages(set(range(len(lay.chunks))))


# Bytes of a chunk record from its start: opcode, length, start and end time (not checked:
# nothing lost), uncompressed size, CRC, compression length, data length, data.
CHUNK_FIELDS = [0, 1, 8, 9, 17, 24, 25, 33, 37, 41, 45, 49, 60]
# Where else: header, the message indexes after a chunk, the data end, the summary.
ELSEWHERE = ['magic', 'header', 'index head', 'index entry', 'metadata', 'summary']


def _structure_offset(lay: Layout, data: bytes, where) -> int:
    if isinstance(where, int):
        return lay.chunks[2].start + where
    index = lay.chunks[1].end
    return {'magic': 3, 'header': 20, 'index head': index + 4, 'index entry': index + 30,
            'metadata': data.rindex(b'serialized_metadata') + 40,
            'summary': lay.size - 300}[where]


@pytest.mark.parametrize('where', CHUNK_FIELDS + ELSEWHERE)
def test_flipped_byte_in_every_kind_of_field(source, tmp_path, capsys, where):
    """A chunk field flipped loses that chunk (its times aside); anything else loses nothing."""
    bag, data, lay = source
    damaged = _flip(data, [_structure_offset(lay, data, where)], random.Random(7))
    lost = lay.changed_chunks(data, damaged)
    assert lost == ({2} if isinstance(where, int) and where not in (9, 17, 24) else set())
    work = tmp_path / bag.name
    damaged_copy(bag, work, damaged)
    code, out, line = _repair_cli(capsys, work)
    assert code == (1 if lost else 0), line
    if lost:
        assert f'1 chunk and {lay.count(lost)} messages lost' in line
    assert rosbags_messages(work) == lay.messages(set(range(len(lay.chunks))) - lost)


def test_flipped_bytes_at_many_offsets_at_once(source, tmp_path, capsys):
    bag, data, lay = source
    rng = random.Random(SEED)
    offsets = rng.sample(range(lay.header_end, lay.size), 12)
    damaged = _flip(data, offsets, rng)
    lost = lay.changed_chunks(data, damaged)
    assert 0 < len(lost) < len(lay.chunks)
    work = tmp_path / bag.name
    damaged_copy(bag, work, damaged)
    code, out, line = _repair_cli(capsys, work)
    assert code == 1
    assert f'{len(lost)} chunk{"s" if len(lost) > 1 else ""} and {lay.count(lost)} messages lost' \
        in line
    _check_repaired(work, lay, lost, damaged)


@pytest.mark.parametrize('cut_index', range(14))
def test_truncation_at_many_offsets(source, tmp_path, capsys, cut_index):
    """A finished bag cut later: the chunks before the cut are kept, the rest is lost."""
    bag, data, lay = source
    cuts = sorted(random.Random(SEED).sample(range(lay.header_end + 1, lay.size), 10)) + [
        lay.chunks[1].end, lay.chunks[1].end - 1, lay.chunks[-1].end, lay.size - 1]
    cut = cuts[cut_index]
    work = tmp_path / bag.name
    damaged_copy(bag, work, data[:cut])
    kept = lay.whole_before(cut)
    lost = lay.total - lay.count(kept)
    code, out, line = _repair_cli(capsys, work)
    assert code == (1 if lost else 0), line
    if lost:
        assert f'{lost} messages lost (counted by metadata.yaml)' in line
        assert f'rec_0.mcap is cut at byte {cut}' in line
    assert rosbags_messages(work) == lay.messages(kept)
    assert (work / 'rec_0.mcap.damaged').read_bytes() == data[:cut]


PAGES = [0.0] + _fractions(SEED + 1, 10) + [1.0]
"""Which 4 KiB pages are zeroed, as fractions of the file's pages (first and last too)."""


@pytest.mark.parametrize('fraction', PAGES, ids=[f'{f:.4f}' for f in PAGES])
def test_zeroed_4k_page(source, tmp_path, capsys, fraction):
    bag, data, lay = source
    page = int(fraction * ((lay.size - 1) // 4096))
    damaged = bytearray(data)
    damaged[page * 4096:(page + 1) * 4096] = bytes(len(damaged[page * 4096:(page + 1) * 4096]))
    damaged = bytes(damaged)
    lost = lay.changed_chunks(data, damaged)
    work = tmp_path / bag.name
    damaged_copy(bag, work, damaged)
    code, out, line = _repair_cli(capsys, work)
    assert code == (1 if lost else 0), line
    assert rosbags_messages(work) == lay.messages(set(range(len(lay.chunks))) - lost)


def test_flipped_byte_in_a_zstd_chunk(zstd_source, tmp_path, capsys):
    bag, data, lay = zstd_source
    span = lay.chunks[1]
    damaged = _flip(data, [(span.start + span.end) // 2], random.Random(3))
    work = tmp_path / bag.name
    damaged_copy(bag, work, damaged)
    code, out, line = _repair_cli(capsys, work)
    assert code == 1 and f'1 chunk and {len(span.messages)} messages lost' in line
    _check_repaired(work, lay, {1}, damaged)


@pytest.mark.parametrize('where', ['statistics', 'footer', 'closing magic', 'summary zeroed'])
def test_damaged_summary_or_footer_loses_nothing(source, tmp_path, capsys, where):
    """The summary is an index: rebuilt from the data, exit 0, every message kept."""
    bag, data, lay = source
    damaged = bytearray(data)
    if where == 'statistics':
        damaged[lay.size - 200] ^= 0x5A
    elif where == 'footer':
        damaged[lay.size - 8 - 12] ^= 0x01
    elif where == 'closing magic':
        damaged[lay.size - 3] ^= 0x01
    else:
        end = lay.chunks[-1].end + 2000
        damaged[end:lay.size - 37] = bytes(lay.size - 37 - end)
    work = tmp_path / bag.name
    damaged_copy(bag, work, bytes(damaged))
    code, out, line = _repair_cli(capsys, work)
    assert code == 0
    assert f'recovered         {lay.total} messages' in out
    assert rosbags_messages(work) == lay.messages(set(range(len(lay.chunks))))
    assert (work / 'rec_0.mcap.damaged').read_bytes() == bytes(damaged)


def test_junk_appended_by_a_second_writer(source, tmp_path, capsys):
    """Junk after the end is not bag data: dropped from the result, kept in the original."""
    bag, data, lay = source
    junk = bytes(random.Random(SEED).randrange(256) for _ in range(5000))
    work = tmp_path / bag.name
    damaged_copy(bag, work, data + junk)
    code, out, line = _repair_cli(capsys, work)
    assert code == 0
    assert f'bytes {lay.size}-{lay.size + len(junk)} unreadable (bytes after the end' in out
    assert rosbags_messages(work) == lay.messages(set(range(len(lay.chunks))))
    assert (work / 'rec_0.mcap.damaged').read_bytes() == data + junk


def test_a_second_stream_appended_is_not_called_nothing_lost(source, tmp_path, capsys):
    """Records after the end are counted by no summary: loss unknown, exit 1."""
    bag, data, lay = source
    work = tmp_path / bag.name
    damaged_copy(bag, work, data + data)
    code, out, line = _repair_cli(capsys, work)
    assert code == 1
    assert 'an unknown number of messages lost' in line
    assert rosbags_messages(work) == lay.messages(set(range(len(lay.chunks))))


def _as_killed(bag: Path) -> None:
    """metadata.yaml as BagWriter leaves it when killed: topics listed, counts 0."""
    path = bag / 'metadata.yaml'
    data = yaml.safe_load(path.read_text())
    info = data['rosbag2_bagfile_information']
    info['message_count'] = 0
    info['duration'] = {'nanoseconds': 0}
    info['starting_time'] = {'nanoseconds_since_epoch': 0}
    for entry in info['topics_with_message_count'] + info['files']:
        entry['message_count'] = 0
    path.write_text(yaml.safe_dump(data, sort_keys=False))


@pytest.mark.parametrize('chunk', [1, 3])
def test_writer_killed_mid_chunk_loses_nothing_stored(source, tmp_path, capsys, chunk):
    """The incomplete tail is not a loss: every complete chunk is recovered, exit 0."""
    bag, data, lay = source
    span = lay.chunks[chunk]
    cut = span.start + (span.end - span.start) // 3
    work = tmp_path / bag.name
    damaged_copy(bag, work, data[:cut])
    _as_killed(work)
    code, out, line = _repair_cli(capsys, work)
    assert code == 0
    assert f'is cut: bytes {span.start}-{cut} are an incomplete record' in out
    assert 'every complete chunk was recovered' in out
    assert rosbags_messages(work) == lay.messages(set(range(chunk)))


def test_killed_writer_with_a_damaged_chunk_counts_it_by_its_index(source, tmp_path, capsys):
    """No summary, metadata.yaml counts 0: the lost chunk's MessageIndex records count it."""
    bag, data, lay = source
    lost = lay.chunks[1]
    cut = lay.chunks[3].start + 1000
    work = tmp_path / bag.name
    damaged_copy(bag, work, _flip(data[:cut], [lost.start + 40_000], random.Random(5)))
    _as_killed(work)
    code, out, line = _repair_cli(capsys, work)
    assert code == 1
    assert f'1 chunk and {len(lost.messages)} messages lost (counted by the message indexes)' \
        in line
    assert rosbags_messages(work) == lay.messages({0, 2})


def test_killed_writer_with_its_first_chunk_damaged(source, tmp_path, capsys):
    """The topics' Channel records are in the first chunk: read from its bytes, not lost."""
    bag, data, lay = source
    first = lay.chunks[0]
    cut = lay.chunks[3].start + 1000
    work = tmp_path / bag.name
    damaged_copy(bag, work, _flip(data[:cut], [first.end - 3000], random.Random(6)))
    _as_killed(work)
    code, out, line = _repair_cli(capsys, work)
    assert code == 1
    assert f'1 chunk and {len(first.messages)} messages lost' in line
    assert rosbags_messages(work) == lay.messages({1, 2})


def test_killed_writer_with_chunk_and_index_destroyed_reports_unknown(source, tmp_path,
                                                                      capsys):
    bag, data, lay = source
    span = lay.chunks[1]
    cut = lay.chunks[3].start + 1000
    damaged = bytearray(data[:cut])
    damaged[span.end - 2000:lay.chunks[2].start + 100] = bytes(
        lay.chunks[2].start + 100 - span.end + 2000)
    work = tmp_path / bag.name
    damaged_copy(bag, work, bytes(damaged))
    _as_killed(work)
    code, out, line = _repair_cli(capsys, work)
    assert code == 1
    assert 'an unknown number of messages lost' in line
    assert rosbags_messages(work) == lay.messages({0})


def test_complete_bag_is_left_alone(source, tmp_path, capsys):
    bag, data, lay = source
    work = tmp_path / bag.name
    damaged_copy(bag, work, data)
    before = tree_hashes(tmp_path)
    mtime = os.stat(work).st_mtime_ns
    code, out, err = run_cli(capsys, ['bag-repair', work])
    assert code == 0 and err == ''
    assert out.startswith(f'nothing to repair: {work} is complete; nothing changed')
    assert tree_hashes(tmp_path) == before and os.stat(work).st_mtime_ns == mtime


@pytest.mark.parametrize('metadata', ['missing', 'stale'])
def test_intact_mcap_with_a_bad_metadata_yaml(source, tmp_path, capsys, metadata):
    """Only metadata.yaml is rewritten; the intact MCAP is not touched, nothing is kept."""
    bag, data, lay = source
    work = tmp_path / bag.name
    damaged_copy(bag, work, data)
    if metadata == 'missing':
        (work / 'metadata.yaml').unlink()
    else:
        _as_killed(work)
    code, out, line = _repair_cli(capsys, work)
    assert code == 0
    assert 'metadata.yaml was missing or did not match rec_0.mcap: rewritten from it' in out
    assert sorted(p.name for p in work.iterdir()) == ['metadata.yaml', 'rec_0.mcap']
    assert (work / 'rec_0.mcap').read_bytes() == data
    assert read_bag_info(work).message_count == lay.total == len(rosbags_messages(work))


def test_symlinked_mcap_is_refused(source, tmp_path, capsys):
    bag, data, lay = source
    work = tmp_path / bag.name
    damaged_copy(bag, work, data[:lay.chunks[2].start + 10])
    outside = tmp_path / 'elsewhere.mcap'
    (work / 'rec_0.mcap').rename(outside)
    (work / 'rec_0.mcap').symlink_to(outside)
    before = tree_hashes(tmp_path)
    code, out, err = run_cli(capsys, ['bag-repair', work])
    assert code == 2 and 'rec_0.mcap is a symbolic link' in assert_one_line(err, code)
    assert tree_hashes(tmp_path) == before


def test_discard_original(source, tmp_path, capsys):
    bag, data, lay = source
    work = tmp_path / bag.name
    damaged_copy(bag, work, _flip(data, [lay.chunks[2].start + 777], random.Random(2)))
    code, out, line = run_cli(capsys, ['bag-repair', work, '--discard-original'])
    assert code == 1 and 'kept as' not in line
    assert sorted(p.name for p in work.iterdir()) == ['metadata.yaml', 'rec_0.mcap']
    assert len(rosbags_messages(work)) == lay.total - len(lay.chunks[2].messages)


def test_second_repair_keeps_both_originals(source, tmp_path, capsys):
    """A name in use is never overwritten: the next original is kept as .damaged.1."""
    bag, data, lay = source
    work = tmp_path / bag.name
    damaged_copy(bag, work, _flip(data, [lay.chunks[1].start + 999], random.Random(4)))
    assert repair_bag(work).original == work / 'rec_0.mcap.damaged'
    repaired = (work / 'rec_0.mcap').read_bytes()
    mcap = work / 'rec_0.mcap'
    mcap.write_bytes(repaired[:len(repaired) - 100])
    report = repair_bag(work)
    assert report.original == work / 'rec_0.mcap.damaged.1'
    assert report.original.read_bytes() == repaired[:len(repaired) - 100]
    assert len(rosbags_messages(work)) == lay.total - len(lay.chunks[1].messages)


def test_report_fields(source, tmp_path):
    bag, data, lay = source
    span = lay.chunks[2]
    work = tmp_path / bag.name
    damaged_copy(bag, work, _flip(data, [span.start + 100], random.Random(8)))
    report = repair_bag(work)
    assert report.changed and report.damaged and report.data_lost and report.complete
    assert report.messages_recovered == lay.total - len(span.messages)
    assert report.messages_lost == len(span.messages) and report.counted_by == 'the summary'
    assert report.chunks_lost == 1 and report.chunks_lost_exact
    (lost,) = report.lost_ranges['rec_0.mcap']
    assert lost.start == span.start and span.end <= lost.end < lay.chunks[3].start
    assert report.incomplete_tail == {}


def test_read_only_bag_is_refused_untouched(source, tmp_path, capsys):
    bag, data, lay = source
    work = tmp_path / bag.name
    damaged_copy(bag, work, data[:lay.chunks[2].start + 10])
    before = tree_hashes(tmp_path)
    mode = work.stat().st_mode
    work.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        code, out, err = run_cli(capsys, ['bag-repair', work])
    finally:
        work.chmod(mode)
    assert code == 2 and out == ''
    line = assert_one_line(err, code)
    assert line == (f'qref bag-repair: error: bag {work} is read-only (the directory has no '
                    'write permission): bag-repair writes the repaired file beside the '
                    'original; make the bag writable (chmod -R u+w) or repair a copy')
    assert tree_hashes(tmp_path) == before


@pytest.mark.parametrize('case', ['file', 'text', 'empty dir', 'sqlite', 'two files'])
def test_not_a_repairable_bag(source, tmp_path, capsys, case):
    bag, data, lay = source
    target = tmp_path / 'bag'
    target.mkdir()
    if case == 'file':
        target = tmp_path / 'bag' / 'x.mcap'
        target.write_bytes(data)
        words = 'is a file'
    elif case == 'text':
        (target / 'bag_0.mcap').write_text('hi\n')
        words = 'not an MCAP file'
    elif case == 'empty dir':
        words = 'holds neither a metadata.yaml nor an .mcap file'
    elif case == 'sqlite':
        (target / 'bag_0.db3').write_bytes(b'SQLite format 3\x00' + bytes(100))
        words = 'sqlite3 bags are not supported'
    else:
        (target / 'a.mcap').write_bytes(data)
        (target / 'b.mcap').write_bytes(data)
        words = 'has 2 MCAP files'
    before = tree_hashes(tmp_path)
    code, out, err = run_cli(capsys, ['bag-repair', target])
    assert code == 2 and out == ''
    assert words in assert_one_line(err, code)
    assert tree_hashes(tmp_path) == before

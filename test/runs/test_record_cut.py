"""
A ``qref record`` cut short by a signal: its bag says so, and ``--reproduce`` gives that bag.

The record plans 600 s at 1 kHz and is stopped once its file has grown past a threshold. The
bag's outcome (bag-info --json) must say interrupted, with the tacts written; the planned
span stays in the description. ``qref record --reproduce`` of it must write the same
messages, byte for byte and in the same order, as read by the ``mcap`` package's own reader.
"""
from __future__ import annotations

import json
from pathlib import Path
import signal
import time
from typing import List, Tuple

from mcap.reader import make_reader
from support.bags import run_cli
from support.nodes import qref_process

PLANNED_S, DT_S = 600.0, 0.001
PLANNED_TACTS = 600_000
GROWN_BYTES = 1 << 20
"""Stop the record once its file holds this much: well inside the planned span."""
WAIT_S = 120.0


def _messages(bag: Path) -> List[Tuple[str, int, int, bytes]]:
    """(topic, log time, publish time, data) of every message, in file order."""
    (path,) = sorted(bag.glob('*.mcap'))
    with path.open('rb') as stream:
        return [(channel.topic, message.log_time, message.publish_time, bytes(message.data))
                for _, channel, message in make_reader(stream).iter_messages(
                    log_time_order=False)]


def _cut_record(bag: Path, signum: int) -> str:
    """Run a 600 s record, signal it once its file has grown; return its stderr."""
    proc = qref_process(['record', '--bag', str(bag), '--dt', str(DT_S), '--duration',
                         str(PLANNED_S), '--start-time', '1700000000', '--quiet'])
    mcap = bag / f'{bag.name}_0.mcap'
    deadline = time.monotonic() + WAIT_S
    while not (mcap.is_file() and mcap.stat().st_size > GROWN_BYTES):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f'{mcap} did not grow past {GROWN_BYTES} bytes'
        time.sleep(0.05)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 128 + signum, err
    return err


def test_a_cut_record_says_so_and_reproduces_as_itself(tmp_path, capsys):
    bag, again = tmp_path / 'cut', tmp_path / 'again'
    err = _cut_record(bag, signal.SIGINT)
    code, out, _ = run_cli(capsys, ['bag-info', bag, '--no-drift', '--json'])
    assert code == 0
    outcome, description = json.loads(out)['outcome'], json.loads(out)['description']
    assert outcome['ended'] == 'interrupted'
    assert 0 < outcome['tacts'] < PLANNED_TACTS
    assert description['duration'] == PLANNED_S
    assert f'first {outcome["tacts"]} of {PLANNED_TACTS} tacts' in err
    _, text, _ = run_cli(capsys, ['bag-info', bag, '--no-drift'])
    assert f'({PLANNED_TACTS} tacts)' in text
    assert f'({outcome["tacts"]} tacts): interrupted' in text

    code, _, err = run_cli(capsys, ['record', '--bag', again, '--reproduce', bag, '--quiet'])
    assert code == 0, err
    original, reproduced = _messages(bag), _messages(again)
    increments = [m for m in original if m[0] == '/imu/delta_angle']
    assert len(increments) == outcome['tacts']
    assert reproduced == original

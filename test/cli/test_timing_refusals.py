"""
Bad timing faults and bad bags: one line naming the value, exit 2, before anything starts.

``qref`` runs in this process with its work entry points (the recorder, node processes, the
player node) made to raise, so a refusal found after the work began would fail here; the
nodes run as processes. Nothing is created where the run would have written.
"""
from __future__ import annotations

import os
import subprocess
from typing import List

import pytest
from qref_ros.cli import main as cli
from support import PYTHON, ROOT
from support.domains import node_env

WORK = (('qref_ros.runs.record', 'Recorder'), ('qref_ros.runs.hil', 'start_node'),
        ('qref_ros.runs.hil', 'StatusProbe'), ('qref_ros.runs.pipeline', 'start_node'),
        ('qref_ros.ros.nodes.bag_player', 'BagPlayer'))


class WorkStarted(BaseException):
    """A work entry point was reached by a run that must be refused before."""


@pytest.fixture
def box(tmp_path, monkeypatch):
    """Give a working directory: a timing file per bad value, a folder and a file of text."""
    import importlib

    monkeypatch.chdir(tmp_path)
    for name, section in (('jitter', 'stamp_jitter: -1.0e-4'), ('drop', 'drop_probability: 1.5'),
                          ('burst', 'burst_size: 0'), ('runs', 'drop_burst_length: 0.5'),
                          ('early', 'clock_offset: -2.0e9')):
        (tmp_path / f'{name}.yaml').write_text(f'timing:\n  {section}\n')
    (tmp_path / 'none.yaml').write_text('seed: 3\n')
    (tmp_path / 'c.yaml').write_text('/**:\n  ros__parameters:\n    timing:\n'
                                     '      duplicate_probability: 2.0\n')
    (tmp_path / 'notes').mkdir()
    (tmp_path / 'notes' / 'todo.txt').write_text("the user's notes\n")
    (tmp_path / 'a_file').write_text('not a bag\n')

    def started(*args, **kwargs):
        raise WorkStarted('the command started its work before refusing')

    for module, name in WORK:
        monkeypatch.setattr(importlib.import_module(module), name, started)
    return tmp_path


@pytest.mark.parametrize('argv, words', [
    (['hil', '--timing', 'jitter.yaml', '--bag', 'b'],
     ["timing = 'jitter.yaml': timing.stamp_jitter = -0.0001 is not allowed", '>= 0 (s)']),
    (['record', '--timing', 'drop.yaml', '--bag', 'b'],
     ['timing.drop_probability = 1.5 is not allowed', 'a probability, 0 to 1']),
    (['run', '--timing', 'burst.yaml', '--bag', 'b'], ['timing.burst_size = 0', 'from 1 to']),
    (['hil', '--timing', 'runs.yaml', '--bag', 'b'], ['timing.drop_burst_length = 0.5']),
    (['record', '--config', 'c.yaml', '--bag', 'b'],
     ["--config 'c.yaml': timing.duplicate_probability = 2.0 is not allowed"]),
    (['record', '--timing', 'early.yaml', '--bag', 'b'],
     ['timing.clock_offset = -2000000000.0 is not allowed: the sensor clock would stamp '
      'from -']),
    (['record', '--timing', 'none.yaml', '--bag', 'b'],
     ["--timing = 'none.yaml' is not allowed: the file has no timing: section"]),
    (['play', 'notes'], ["bag = 'notes' is not allowed: no bag at notes", 'neither a '
                         'metadata.yaml nor an .mcap file']),
    (['play', 'a_file'], ["bag = 'a_file' is not allowed: not an MCAP file"]),
    (['play', 'missing'], ["bag = 'missing' is not allowed: no bag at missing: it does not "
                           'exist']),
    (['play', 'notes', '--rate', '5000'], ['--rate = 5000.0 is not allowed', '[0.001, 1000]']),
    (['hil', '--play', 'notes', '--bag', 'b'], ["--play = 'notes' is not allowed", 'no bag at']),
    (['hil', '--play', 'notes', '--imu', 'stim300', '--bag', 'b'],
     ['--imu is not allowed', "--play takes it from the played bag's run description"]),
])
def test_a_bad_value_is_one_line_and_exit_2_before_anything_starts(box, capsys, argv, words):
    before = sorted(p.name for p in box.iterdir())
    code = cli.main(argv + (['--quiet'] if argv[0] in ('record', 'run') else []))
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and 'Traceback' not in err, err
    assert lines[0].startswith(f'qref {argv[0]}: error: ')
    assert all(word in lines[0] for word in words), lines[0]
    assert sorted(p.name for p in box.iterdir()) == before


NODE_CASES = [
    ('gyro_emulator', ['timing.stamp_jitter:=-0.0001'], 'timing.stamp_jitter = -0.0001'),
    ('gyro_emulator', ['timing.drop_probability:=1.5'], 'timing.drop_probability = 1.5'),
    ('gyro_emulator', ['timing.drop_probability:=0.9', 'timing.drop_burst_length:=2.0'],
     'timing.drop_probability = 0.9 is not allowed: must be <= drop_burst_length/'),
    ('gyro_emulator', ['timing.burst_size:=2.5'], 'timing.burst_size = 2.5'),
    ('bag_player', ['input_bag:=notes'], "input_bag = 'notes' is not allowed: no bag at"),
]


def test_bad_node_parameters_are_one_line_and_exit_2(domain, tmp_path):
    (tmp_path / 'notes').mkdir()
    # run from another folder: the checkout's package, not an installed one
    env = node_env(domain, PYTHONPATH=os.pathsep.join(filter(None, [
        str(ROOT), os.environ.get('PYTHONPATH')])))
    procs: List[subprocess.Popen] = []
    for node, params, _ in NODE_CASES:
        args = [PYTHON, '-m', f'qref_ros.ros.nodes.{node}', '--ros-args']
        for param in params:
            args += ['-p', param]
        procs.append(subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True))
    for proc, (node, _, words) in zip(procs, NODE_CASES):
        out, err = proc.communicate(timeout=60)
        lines = err.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, err
        assert lines[0].startswith(f'{node}: error: ') and words in lines[0], lines[0]
    assert [p.name for p in tmp_path.iterdir()] == ['notes']

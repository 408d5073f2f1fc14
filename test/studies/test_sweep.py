"""
qref sweep and qref worst: local pool against a real Dask cluster, rows against qref eval.

The cluster is a LocalCluster of two worker processes on 127.0.0.1, so the commands go
through the same TCP client path as with a remote ``dask scheduler``. Runs are kept short
(a few hundred steps) so the whole file takes well under a minute.
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from qref_ros.cli.ui import Progress
from qref_ros.core.models import make_model
from qref_ros.studies.paper import paper_cases, PAPER_MAX_RATE_RAD_S
from qref_ros.studies.sweep import COLUMNS, parse_grid, peak_rate
from qref_ros.studies.worst import DEFAULT_BOUNDS
from qref_ros.studies.worst_report import find_worst, WorstSettings
from support.bags import run_cli

ROOT = Path(__file__).resolve().parents[2]
GRID = ['--k1', '-0.02,-0.015', '--xi', '0:1:3', '--algorithm', 'third_order,two_sample',
        '--dt', '0.5,1', '--duration', '200']
"""24 cases of 200–400 steps."""
WORST = ['worst', '--dt', '1', '--duration', '200', '--max-evaluations', '200', '--seed', '7',
         '--max-rate', '0.05']
SAME_KEYS = ('worst', 'evaluations', 'generations', 'paper_cases', 'algorithm', 'dt',
             'duration', 'bounds', 'max_rate', 'seed', 'max_evaluations')
"""Everything a worst report holds except where and how fast it ran."""


def run(capsys, *argv):
    """Return (exit code, stdout, stderr) of ``qref argv`` in this process."""
    return run_cli(capsys, argv)


def run_json(capsys, *argv):
    code, out, err = run(capsys, *argv, '--json')
    assert code == 0, err
    return json.loads(out)


@pytest.fixture(scope='module')
def scheduler():
    """Address of a Dask scheduler with two single-threaded worker processes on 127.0.0.1."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, host='127.0.0.1') as cluster:
        yield cluster.scheduler_address


def free_port() -> int:
    """Return a TCP port of 127.0.0.1 that nothing listens on (just released)."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def eval_row(capsys, row):
    """Return ``qref eval --json`` of a sweep row's case."""
    params = [a for k in ('k1', 'k2', 'k3', 'xi', 'eta') for a in (f'--{k}', repr(row[k]))]
    return run_json(capsys, 'eval', '--quiet', '--model', row['model'], *params, '--algorithm',
                    row['algorithm'], '--dt', repr(row['dt']), '--duration',
                    repr(row['duration']))


def test_paper_rate_bound_is_the_peak_rate_of_figures_7_and_8():
    for case in paper_cases()[2:]:
        assert peak_rate(case.model(), 2000.0) == PAPER_MAX_RATE_RAD_S
        t = np.linspace(0.0, 2000.0, 10001)
        rate = np.linalg.norm(case.model().angular_velocity(t), axis=1)
        assert rate.max() <= PAPER_MAX_RATE_RAD_S * (1 + 1e-12)


def test_grid_values():
    assert parse_grid('--k1', '0:1:5') == (0.0, 0.25, 0.5, 0.75, 1.0)
    assert parse_grid('--k1', '-0.3:0.7:3')[-1] == 0.7  # STOP exactly
    assert parse_grid('--k1', '2:1:1') == (2.0,)
    assert parse_grid('--k1', ' 0.1, -2e-3 ') == (0.1, -0.002)


def test_sweep_on_cluster_equals_local_and_eval(scheduler, tmp_path, capsys):
    local = run_json(capsys, 'sweep', *GRID, '--out', tmp_path / 'local', '--workers', 2)
    remote = run_json(capsys, 'sweep', *GRID, '--out', tmp_path / 'remote', '--scheduler',
                      scheduler)
    assert local['cases'] == remote['cases'] == 24 and local['ran'] == 24
    assert remote['engine'] == {'scheduler': scheduler, 'workers': 2}
    assert local['rows'] == remote['rows']
    assert ((tmp_path / 'local' / 'results.csv').read_bytes()
            == (tmp_path / 'remote' / 'results.csv').read_bytes())
    with open(tmp_path / 'local' / 'results.csv', newline='') as stream:
        assert tuple(next(csv.reader(stream))) == COLUMNS
    for row in local['rows']:
        assert row['eta'] == math.sqrt(1.0 - row['xi'] ** 2)
        got = eval_row(capsys, row)
        assert row['drift_rate_deg_h'] == got['drift_rate_deg_h']
        assert [row[f'drift_rate_{a}'] for a in 'xyz'] == got['drift_rate_rad_s']
        assert row['harmonic_amplitude_rad'] == got['harmonic_amplitude_rad']
        assert row['max_error_rad'] == got['max_error_rad']
        assert row['growth_ratio'] == (math.hypot(*got['drift_rate_rad_s'])
                                       * got['steps'] * got['dt']
                                       / got['harmonic_amplitude_rad'])
        model = make_model('precession', **got['params'])
        assert row['max_rate_rad_s'] == peak_rate(model, row['duration'])
        assert row['max_rate_rad_s'] <= model.harmonics.rate_bound()


def test_cluster_with_other_code_is_refused(scheduler, tmp_path, capsys, monkeypatch):
    from qref_ros.studies import engine

    other = tmp_path / 'other_qref_ros'
    other.mkdir()
    (other / 'core.py').write_text('"""Another version."""\n')
    monkeypatch.setattr(engine, 'SOURCE_ROOT', other)  # this process only, not the cluster
    code, out, err = run(capsys, 'sweep', '--out', tmp_path / 'out', '--duration', '100',
                         '--scheduler', scheduler)
    assert code == 2 and out == '' and not (tmp_path / 'out').exists()
    assert len(err.strip().splitlines()) == 1 and 'other qref_ros code' in err, err


def test_worst_on_cluster_equals_local_and_eval(scheduler, capsys):
    local = run_json(capsys, *WORST, '--workers', 2, '--quiet')
    remote = run_json(capsys, *WORST, '--scheduler', scheduler, '--quiet')
    assert {k: local[k] for k in SAME_KEYS} == {k: remote[k] for k in SAME_KEYS}
    serial = find_worst(WorstSettings('third_order', 1.0, 200.0, DEFAULT_BOUNDS, 0.05, 7, 200))
    assert {k: local[k] for k in SAME_KEYS} == {k: serial[k] for k in SAME_KEYS}
    worst = local['worst']
    assert local['evaluations'] <= 200 and worst['admissible']
    assert worst['max_rate_rad_s'] <= 0.05 and worst['eta'] == math.sqrt(1 - worst['xi'] ** 2)
    inside = [c for c in local['paper_cases'] if c['inside_bounds'] and c['admissible']]
    assert [c['figure'] for c in inside] == [6, 7, 8]  # figure 5's case peaks at 0.095 rad/s
    for case in inside:
        assert worst['drift_rate_deg_h'] >= case['drift_rate_deg_h']
    got = eval_row(capsys, {**worst, 'model': 'precession', 'algorithm': 'third_order',
                            'dt': 1.0, 'duration': 200.0})
    assert got['drift_rate_deg_h'] == worst['drift_rate_deg_h']
    assert got['harmonic_amplitude_rad'] == worst['harmonic_amplitude_rad']
    fig7 = next(c for c in local['paper_cases'] if c['figure'] == 7)
    assert fig7['drift_rate_deg_h'] == eval_row(capsys, {
        **paper_cases()[2].params, 'model': 'precession', 'algorithm': 'third_order',
        'dt': 1.0, 'duration': 200.0})['drift_rate_deg_h']


def bad_cases(tmp_path):
    """(argv, words of the one error line) of bad input; --out is tmp_path / 'out'."""
    port = free_port()
    return [
        (['sweep', '--k1', '0:1:0'], ['--k1', "'0:1:0'", 'NUM', '>= 1']),
        (['sweep', '--k1', '1:0:3'], ['--k1', "'1:0:3'", 'STOP', '>= START']),
        (['sweep', '--xi', '-0.5:1.5:3'], ['xi', '1.5', '[-1, 1]']),
        (['sweep', '--xi', '1.01'], ['xi', '1.01', '[-1, 1]']),
        (['sweep', '--k2', ','], ['--k2', "','", 'empty grid']),
        (['sweep', '--k2', ''], ['--k2', "''", 'empty grid']),
        (['sweep', '--algorithm', 'third_order,fifth_order'], ['algorithm', 'fifth_order',
                                                               'third_order']),
        (['sweep', '--algorithm', ''], ['algorithm', 'empty']),
        (['sweep', '--dt', 'a:b:2'], ['--dt', "'a:b:2'", 'START:STOP:NUM']),
        (['sweep', '--dt', '0.3'], ['duration', 'whole number']),
        (['sweep', '--xi', '0.5', '--eta', '0.1'], ['eta', '0.1', '--xi']),
        (['sweep', '--scheduler', f'tcp://127.0.0.1:{port}'], ['scheduler', str(port),
                                                               'nothing answers']),
        (['sweep', '--scheduler', 'localhost'], ['scheduler', "'localhost'", 'tcp://HOST:PORT']),
        (['sweep', '--scheduler', 'tcp://127.0.0.1:8786', '--workers', '2'], ['workers', '2']),
        (['worst', '--algorithm', 'fifth_order'], ['algorithm', 'fifth_order', 'third_order']),
        (['worst', '--bounds', 'k4=0:1'], ['bounds', "'k4=0:1'", 'k1, k2, k3, xi']),
        (['worst', '--bounds', 'xi=0:2'], ['xi', '2.0', '[-1, 1]']),
        (['worst', '--bounds', 'k1=0.1:-0.1'], ['bounds', 'LO must be <= HI']),
        (['worst', '--bounds', 'k1=0:0,k2=1:1,k3=0:0,xi=0:0'], ['bounds', 'LO < HI']),
        (['worst', '--max-evaluations', '50'], ['max_evaluations', '50', '>=']),
        (['worst', '--scheduler', f'tcp://127.0.0.1:{port}'], ['scheduler', 'nothing answers']),
    ]


def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys):
    for argv, words in bad_cases(tmp_path):
        out = tmp_path / 'out'
        begin = time.monotonic()
        code, stdout, err = run(capsys, *argv, '--out' if argv[0] == 'sweep' else '--quiet',
                                *([out] if argv[0] == 'sweep' else []), '--duration', '200')
        assert code == 2, (argv, err)
        assert time.monotonic() - begin < 10.0, argv
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f'qref {argv[0]}: error: '), (argv, err)
        for word in words:
            assert word in lines[0], (argv, word, lines[0])
        assert stdout == '' and not out.exists(), argv


def test_silent_scheduler_fails_within_10_s(tmp_path, capsys):
    with socket.socket() as silent:  # accepts TCP connections, never speaks Dask
        silent.bind(('127.0.0.1', 0))
        silent.listen(8)
        address = 'tcp://127.0.0.1:%d' % silent.getsockname()[1]
        begin = time.monotonic()
        code, out, err = run(capsys, 'sweep', '--out', tmp_path / 'out', '--duration', '100',
                             '--scheduler', address)
        assert time.monotonic() - begin < 10.0
    assert code == 2 and out == '' and not (tmp_path / 'out').exists()
    assert len(err.strip().splitlines()) == 1 and 'no Dask scheduler answered' in err, err


def test_existing_results_refused_and_overwrite_keeps_other_files(tmp_path, capsys):
    out = tmp_path / 'out'
    grid = ['sweep', '--k3', '0:0.01:2', '--duration', '100', '--quiet', '--out', out]
    assert run(capsys, *grid)[0] == 0
    (out / 'notes.txt').write_text('mine')
    before = (out / 'results.csv').read_bytes()
    code, _, err = run(capsys, *grid)
    assert code == 2 and 'results.csv' in err and '--resume' in err and '--overwrite' in err
    code, _, err = run(capsys, *grid, '--resume', '--overwrite')
    assert code == 2 and 'resume' in err
    assert (out / 'results.csv').read_bytes() == before
    assert run(capsys, *grid, '--overwrite')[0] == 0
    assert (out / 'notes.txt').read_text() == 'mine'
    assert (out / 'results.csv').read_bytes() == before
    (tmp_path / 'theirs').mkdir()
    (tmp_path / 'theirs' / 'results.csv').write_text('a,b\n1,2\n')
    code, _, err = run(capsys, 'sweep', '--out', tmp_path / 'theirs', '--overwrite')
    assert code == 2 and 'columns of a qref sweep' in err
    assert (tmp_path / 'theirs' / 'results.csv').read_text() == 'a,b\n1,2\n'
    (tmp_path / 'a_file').write_text('x')
    code, _, err = run(capsys, 'sweep', '--out', tmp_path / 'a_file')
    assert code == 2 and 'directory' in err


def test_heat_map_when_two_axes_vary(tmp_path, capsys):
    two = run_json(capsys, 'sweep', '--k3', '-0.01:0.01:3', '--algorithm', 'all', '--duration',
                   '100', '--out', tmp_path / 'two', '--quiet')
    assert two['cases'] == 24 and two['plot'] == str(tmp_path / 'two' / 'sweep.png')
    assert (tmp_path / 'two' / 'sweep.png').read_bytes().startswith(b'\x89PNG')
    assert set(two['axes']) == {'k3', 'algorithm'}
    one = run_json(capsys, 'sweep', '--k3', '-0.01:0.01:3', '--duration', '100', '--out',
                   tmp_path / 'one', '--quiet')
    assert one['plot'] == str(tmp_path / 'one' / 'sweep.png')  # a line over one axis


def test_resume_after_ctrl_c_redoes_nothing(tmp_path, capsys):
    grid = ['sweep', '--k3', '-0.02:0.02:30', '--dt', '0.01', '--duration', '4000', '--quiet',
            '--workers', '2']
    out = tmp_path / 'cut'
    results = out / 'results.csv'
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    child = subprocess.Popen([sys.executable, '-m', 'qref_ros', *grid, '--out', str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            if results.exists() and len(results.read_text().splitlines()) >= 3:
                break
            time.sleep(0.02)
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=30)
    finally:
        child.kill()
    assert child.returncode == 130, err
    assert 'interrupted by SIGINT' in err.decode() and 'Traceback' not in err.decode()
    assert '--resume runs the rest' in err.decode()
    kept = results.read_text().splitlines()[1:]
    assert 2 <= len(kept) < 30
    with open(results, 'a') as stream:  # a row cut by a kill in mid-write
        stream.write('precession,-0.015,0.025,0.0')
    resumed = run_json(capsys, *grid, '--out', out, '--resume')
    assert resumed['resumed'] == len(kept) and resumed['ran'] == 30 - len(kept)
    whole = run_json(capsys, *grid, '--out', tmp_path / 'whole')
    assert resumed['rows'] == whole['rows']
    assert results.read_bytes() == (tmp_path / 'whole' / 'results.csv').read_bytes()
    again = run_json(capsys, *grid, '--out', out, '--resume')
    assert again['ran'] == 0 and again['rows'] == whole['rows']
    assert results.read_bytes() == (tmp_path / 'whole' / 'results.csv').read_bytes()


def test_progress_shows_rate_and_time_left():
    import io

    stream = io.StringIO()
    bar = Progress('sweep', stream=stream, after_s=0.0, unit='cases', terminal=True)
    time.sleep(0.01)
    bar(5, 10)
    assert 'cases/s' in stream.getvalue() and 's left' in stream.getvalue()

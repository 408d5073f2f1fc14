"""
What the ``qref`` commands say is true: exclusion reasons, refusals, exit codes, progress.

Each test runs a command in this process (``cli.main``) or as a child process, with short
runs, and checks the one line or the table it prints and its exit code.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import pty
import re
import resource
import signal
import subprocess
import sys

import numpy as np
import pytest
from qref_ros.bag import read_bag_info
from qref_ros.bag.description import bag_outcome
from qref_ros.cli import main as cli
from qref_ros.cli.main import build_parser
from qref_ros.cli.ui import is_terminal, Progress
from qref_ros.core.description import RunOutcome
from qref_ros.runs.pipeline import MatchedLines
from qref_ros.signals import Interrupted
from qref_ros.studies.figures import worst_lines
from qref_ros.studies.sweep import CaseResult
from qref_ros.studies.worst import DEFAULT_BOUNDS
from qref_ros.studies.worst_report import exclusion_text, find_worst, WorstSettings
from support import ROOT
from support.bags import run_cli

SHORT_WORST = ['worst', '--dt', '1', '--duration', '200', '--max-evaluations', '103',
               '--max-rate', '0.04', '--workers', '1', '--quiet']
"""The default box, the paper's rate bound: figure 5's case (peak 0.095 rad/s) breaks it."""


def run(capsys, *argv):
    """Return (exit code, stdout, stderr) of ``qref argv`` in this process."""
    return run_cli(capsys, argv)


def _result(max_rate: float = 0.01, max_error: float = 1e-6,
            drift: float = 1e-3) -> CaseResult:
    return CaseResult(drift, (0.0, 0.0, 0.0), 0.0, max_error, 1.0, max_rate)


def test_worst_table_says_rate_not_box_for_figure_5(capsys):
    code, out, err = run(capsys, *SHORT_WORST)
    assert code == 0, err
    lines = {line.split(':')[0].strip(): line for line in out.splitlines()
             if line.startswith('  fig. ')}
    assert 'excluded by the rate bound' in lines['fig. 5'] and '0.04' in lines['fig. 5']
    assert 'outside' not in out
    for figure in (6, 7, 8):
        assert '(' not in lines[f'fig. {figure}'], lines[f'fig. {figure}']


def test_worst_json_names_the_box_and_the_rate(capsys):
    # k3 <= 0.03 leaves figures 5 and 6 (k3 = 0.045) outside the box; 7 and 8 stay inside.
    code, out, err = run(capsys, *SHORT_WORST, '--bounds', 'k3=-0.05:0.03', '--json')
    assert code == 0, err
    report = json.loads(out)
    cases = {c['figure']: c for c in report['paper_cases']}
    assert [cases[f]['excluded_by'] for f in (5, 6, 7, 8)] == ['box', 'box', None, None]
    assert not cases[5]['inside_bounds'] and not cases[5]['admissible']  # the box comes first
    assert {'inside_bounds', 'admissible', 'worst_to_case'} <= set(cases[7])
    assert report['worst']['excluded_by'] is None and report['worst']['admissible']


def test_objective_and_report_name_every_reason():
    settings = WorstSettings('third_order', 1.0, 200.0, DEFAULT_BOUNDS, 0.04, 0, 103)
    objective = settings.objective()
    assert objective.exclusion(_result()) is None
    assert objective.exclusion(_result(max_rate=0.05)) == 'rate'
    assert objective.exclusion(_result(max_error=3.0)) == 'wrap'
    assert objective.exclusion(_result(drift=float('nan'))) == 'nonfinite'
    for result in (_result(), _result(max_rate=0.05), _result(max_error=3.0)):
        assert objective.admissible(result) == (objective.exclusion(result) is None)
    assert exclusion_text(None, 0.04) == ''
    assert exclusion_text('box', 0.04) == 'outside the box'
    assert 'rate bound' in exclusion_text('rate', 0.04) and '0.04' in exclusion_text('rate', 0.04)
    assert 'π-wrap' in exclusion_text('wrap', None) and '0.9π' in exclusion_text('wrap', None)


def test_summary_md_section_says_the_true_reason():
    report = find_worst(WorstSettings('third_order', 1.0, 200.0, DEFAULT_BOUNDS, 0.04, 0, 103))
    by_figure = {c['figure']: c for c in report['paper_cases']}
    assert by_figure[5]['inside_bounds'] and by_figure[5]['excluded_by'] == 'rate'
    rows = {line.split('|')[1].strip(): line for line in worst_lines(report)
            if line.startswith('| figure ')}
    assert 'excluded by the rate bound' in rows['figure 5']
    assert all('outside' not in row for row in rows.values())
    by_figure[6]['excluded_by'] = 'wrap'
    by_figure[7]['excluded_by'] = 'box'
    rows = {line.split('|')[1].strip(): line for line in worst_lines(report)
            if line.startswith('| figure ')}
    assert 'excluded by the π-wrap rule' in rows['figure 6']
    assert 'outside the box' in rows['figure 7'] and rows['figure 8'].count('(') == 1


# --- qref allan: no errors, short runs, the option named, no library warnings --------------

def _one_error_line(err: str, command: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f'qref {command}: error: '), err
    return lines[0]


@pytest.fixture(scope='module')
def ideal_bag(tmp_path_factory):
    """Return a bag of 100 tacts written without --imu (an ideal sensor)."""
    bag = tmp_path_factory.mktemp('allan') / 'ideal'
    assert cli.main(['record', '--bag', str(bag), '--duration', '1', '--quiet']) == 0
    return bag


def test_allan_of_an_ideal_bag_is_one_line_and_writes_nothing(ideal_bag, tmp_path, capsys):
    for extra in ([], ['--gyro-topic', 'data_raw'], ['--sensor', 'accelerometer']):
        capsys.readouterr()
        code, out, err = run(capsys, 'allan', ideal_bag, '--out', tmp_path / 'plots', *extra)
        line = _one_error_line(err, 'allan')
        assert code == 2 and out == '' and not (tmp_path / 'plots').exists()
        assert 'no sensor errors in' in line and str(ideal_bag) in line, line
        assert 'Warning' not in err and 'positive values' not in err


@pytest.mark.parametrize('text, words', [
    (None, ["--imu = 'ideal'", 'no sensor errors in it', 'ideal sensor']),
    ('gyroscope:\n  bias: [0.001, 0.0, 0.0]\naccelerometer:\n  bias: [0.0, 0.02, 0.0]\n',
     ['--imu = ', 'no sensor errors in it that vary', 'constant']),
    ('gyroscope:\n  noise_density: 1.0e-3\n',
     ['--imu = ', 'no accelerometer errors in it', '--sensor gyroscope']),
])
def test_allan_of_a_model_without_varying_errors_is_refused(tmp_path, capsys, text, words):
    source = 'ideal'
    if text is not None:
        source = str(tmp_path / 'errors.yaml')
        (tmp_path / 'errors.yaml').write_text(text)
    code, out, err = run(capsys, 'allan', '--imu', source, '--duration', '2', '--out',
                         tmp_path / 'plots')
    line = _one_error_line(err, 'allan')
    assert code == 2 and out == '' and not (tmp_path / 'plots').exists()
    for word in words:
        assert word in line, (word, line)


@pytest.mark.parametrize('argv, words', [
    (['--imu', 'stim300', '--duration', '0.05'], ['--duration = 0.05', '>= 0.08 s', '8']),
    (['--imu', 'stim300', '--dt', '0.1', '--duration', '0.5'], ['--duration', '>= 0.8 s']),
    ([], ['BAG or --imu']),
    (['--imu', 'stim300', '--dt', '0'], ['--dt = 0.0']),
    (['--imu', 'stim300', '--k1', '1e5'], ['--k1 = 100000.0']),
    (['--imu', 'stim300', '--model', 'coning', '--k1', '0.1'], ['--k1', 'no such parameter']),
    (['--imu', 'no_such_preset'], ["--imu = 'no_such_preset'", 'not a preset']),
    (['--seed', '3'], ['--seed = 3', 'needs --imu']),
    (['--imu', 'stim300', '--out', '/proc/qref-allan'], ['--out', 'cannot be created']),
])
def test_allan_refusals_name_the_option_given(capsys, argv, words):
    code, out, err = run(capsys, 'allan', *argv)
    line = _one_error_line(err, 'allan')
    assert code == 2 and out == ''
    for word in words:
        assert word in line, (word, line)


def test_allan_of_a_bag_of_too_few_tacts_names_the_bag(tmp_path, capsys):
    bag = tmp_path / 'short'
    assert cli.main(['record', '--bag', str(bag), '--duration', '0.05', '--imu', 'stim300',
                     '--quiet']) == 0
    capsys.readouterr()
    code, out, err = run(capsys, 'allan', bag, '--no-plot')
    line = _one_error_line(err, 'allan')
    assert code == 2 and str(bag) in line and '5 /imu/delta_angle' in line and '>= 8' in line


def test_allan_prints_no_library_warning(tmp_path):
    """With every warning shown (PYTHONWARNINGS=always), a run prints nothing on stderr."""
    # One axis of error (a scale error of x alone): the other axes' σ(τ) are all zero.
    (tmp_path / 'x.yaml').write_text(
        'gyroscope:\n  scale_misalignment: [0.01, 0, 0, 0, 0, 0, 0, 0, 0]\n')
    env = {**os.environ, 'PYTHONPATH': str(ROOT), 'PYTHONWARNINGS': 'always'}
    for argv in (['--imu', 'stim300', '--duration', '0.08'],
                 ['--imu', str(tmp_path / 'x.yaml'), '--duration', '5', '--sensor',
                  'gyroscope']):
        done = subprocess.run([sys.executable, '-m', 'qref_ros', 'allan', *argv, '--out',
                               str(tmp_path / 'plots')], env=env, capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 0 and done.stderr == '', done.stderr
        assert (tmp_path / 'plots' / 'allan_gyroscope.png').stat().st_size > 10_000


# --- exit codes: one table, every command and node; a failed write is 1, bad input 2 -------

def _exit_code_section() -> str:
    text = (ROOT / 'docs' / 'cli.md').read_text(encoding='utf-8')
    return text.split('\n## Exit codes\n', 1)[1].split('\n## ', 1)[0]


def test_exit_code_table_has_every_command_and_node_once():
    section = _exit_code_section()
    codes = [row.split('|')[1].strip() for row in section.splitlines()
             if row.startswith('| ') and row.split('|')[1].strip()[:1].isdigit()]
    assert codes == ['0', '1', '2', '130, 143']
    assert (cli.SUCCESS, cli.FAILED, cli.BAD_INPUT) == (0, 1, 2)
    assert Interrupted(signal.SIGINT).exit_code == 130
    assert Interrupted(signal.SIGTERM).exit_code == 143
    rows = [row.split('|')[1] for row in section.splitlines() if row.startswith('| `')]
    named = [word.removeprefix('qref ') for row in rows for word in re.findall(r'`([^`]+)`', row)]
    commands = build_parser()._subparsers._group_actions[0].choices
    scripts = re.findall(r"'(\w+) = qref_ros\.ros\.nodes\.\w+:main'",
                         (ROOT / 'setup.py').read_text())
    assert set(scripts) == {'gyro_emulator', 'attitude_integrator', 'drift_evaluator'}
    for name in [*commands, *scripts, 'consumers']:
        assert named.count(name) == 1, (name, named)
    assert (ROOT / 'docs' / 'cli.md').read_text().count('\n## Exit codes\n') == 1


def _limited(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG from write(), not a signal
    return apply


def _qref(argv, limit: int = 0, cwd=None):
    return subprocess.run([sys.executable, '-m', 'qref_ros', *map(str, argv)],
                          env={**os.environ, 'PYTHONPATH': str(ROOT)}, capture_output=True,
                          text=True, timeout=180, cwd=cwd,
                          preexec_fn=_limited(limit) if limit else None)


def test_disk_full_under_qref_record_is_exit_1_one_line_bag_readable(tiny_dir):
    bag = tiny_dir / 'bag'
    done = _qref(['record', '--bag', bag, '--duration', '20', '--quiet'])
    assert done.returncode == 1, done.stderr
    line = _one_error_line(done.stderr, 'record')
    assert 'the disk is full' in line and 'bag-repair' in line and done.stdout == ''
    increments = read_bag_info(bag).topics.get('/imu/delta_angle')  # readable
    held = increments.message_count if increments else 0
    assert bag_outcome(bag) == RunOutcome('disk full', held)


def test_a_bag_cut_by_a_full_disk_says_so_after_its_repair(tmp_path, capsys):
    bag = tmp_path / 'bag'
    done = _qref(['record', '--bag', bag, '--dt', '0.001', '--duration', '20', '--quiet'],
                 limit=3_000_000)
    assert done.returncode == 1, done.stderr
    held = read_bag_info(bag).topics['/imu/delta_angle'].message_count
    assert 0 < held < 20_000 and bag_outcome(bag) == RunOutcome('disk full', held)
    code, _, err = run(capsys, 'bag-repair', bag)  # completes the index; loses nothing
    assert code == 0, err
    assert bag_outcome(bag) == RunOutcome('disk full', held)
    code, out, _ = run(capsys, 'bag-info', bag, '--no-drift')
    assert code == 0 and f'({held} tacts): disk full' in out


def test_file_size_limit_under_qref_record_is_exit_1(tmp_path):
    bag = tmp_path / 'bag'
    done = _qref(['record', '--bag', bag, '--duration', '20', '--quiet'], limit=300_000)
    assert done.returncode == 1, done.stderr
    line = _one_error_line(done.stderr, 'record')
    assert 'the file size limit is reached' in line and str(bag) in line
    read_bag_info(bag)


def test_bad_input_to_qref_record_stays_exit_2(tmp_path, capsys):
    (tmp_path / 'file').write_text('not a bag')
    for argv in (['--bag', tmp_path / 'file'], ['--bag', tmp_path / 'b', '--duration', '-1'],
                 ['--bag', tmp_path / 'b', '--imu', 'no_such_preset']):
        code, out, err = run(capsys, 'record', *argv, '--quiet')
        assert code == 2 and out == '', err
        _one_error_line(err, 'record')
    assert not (tmp_path / 'b').exists()


def test_a_failed_write_of_qref_sweep_is_exit_1(tmp_path):
    done = _qref(['sweep', '--out', tmp_path / 'out', '--duration', '50', '--k1',
                  '-0.02:0.02:3', '--workers', '1', '--quiet'], limit=200)
    assert done.returncode == 1, done.stderr
    line = _one_error_line(done.stderr, 'sweep')
    assert 'File too large' in line, line


# --- options are taken only as spelt; a misspelt one gets the nearest name ------------------

def _parsers(parser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def test_no_parser_takes_abbreviations():
    parsers = list(_parsers(build_parser()))
    commands = build_parser()._subparsers._group_actions[0].choices
    assert len(parsers) == 1 + len(commands) + 1  # the one subcommand's subcommand: imu show
    assert 'qref imu show' in [p.prog for p in parsers]
    assert all(p.allow_abbrev is False for p in parsers)


@pytest.mark.parametrize('argv, words', [
    (['eval', '--duraton', '1'], ['--duraton', 'did you mean --duration?']),
    (['eval', '--duraton=1'], ['--duraton', 'did you mean --duration?']),
    (['eval', '--dur', '1'], ['--dur', 'abbreviations are not taken', '--duration']),
    (['eval', '--d', '1'], ['--d ', '--dt or --duration']),
    (['worst', '--max-eval', '200'], ['--max-eval', '--max-evaluations']),
    (['allan', '--imu', 'stim300', '--duraton', '1'], ['--duraton', '--duration']),
    (['--quiet', 'eval'], ['--quiet', 'goes after it: qref eval --quiet']),
    (['eval', '--bogus'], ['unrecognized arguments: --bogus']),
])
def test_a_misspelt_or_shortened_option_is_one_line_with_the_nearest_name(capsys, argv, words):
    code, out, err = run(capsys, *argv)
    line = _one_error_line(err, argv[0] if argv[0] != '--quiet' else 'eval')
    assert code == 2 and out == ''
    for word in words:
        assert word in line, (word, line)


def test_a_shortened_option_of_record_writes_no_bag(tmp_path, capsys):
    code, out, err = run(capsys, 'record', '--bag', tmp_path / 'bag', '--dur', '1', '--quiet')
    assert code == 2 and not (tmp_path / 'bag').exists()
    assert '--duration' in _one_error_line(err, 'record')


# --- progress: a bar on a terminal, plain lines by tenths elsewhere ------------------------

def test_progress_off_a_terminal_is_a_plain_line_per_tenth():
    stream = io.StringIO()  # not a terminal: a log file, CI
    bar = Progress('record', stream=stream, after_s=0.0, unit='tacts')
    assert not bar.terminal
    for done in range(0, 1001, 7):
        bar(done, 1000)
    bar(1000, 1000)
    bar.close()
    lines = stream.getvalue().splitlines()
    assert '\r' not in stream.getvalue() and stream.getvalue().endswith('\n')
    assert [line.split(' %')[0] for line in lines] == [f'record: {p}' for p in range(10, 101, 10)]
    assert lines[-1].startswith('record: 100 % (1000 of 1000 tacts, ')


def test_progress_on_a_terminal_is_the_bar():
    leader, follower = pty.openpty()
    try:
        with os.fdopen(follower, 'w', closefd=False) as tty:
            assert is_terminal(tty) and Progress('x', stream=tty).terminal
    finally:
        os.close(leader)
        os.close(follower)
    stream = io.StringIO()
    bar = Progress('eval', stream=stream, after_s=0.0, terminal=True)
    bar(50, 100)
    bar(100, 100)
    bar.close()
    assert stream.getvalue().startswith('\reval [') and stream.getvalue().endswith('\n')
    assert not is_terminal(io.StringIO())


def test_qref_run_progress_off_a_terminal_is_plain_lines():
    stream = io.StringIO()
    shown = MatchedLines(200, terminal=False)
    for matched in (0, 5, 20, 21, 90, 150, 199, 200, 200):
        shown(matched, stream)
    assert '\r' not in stream.getvalue()
    assert stream.getvalue().splitlines() == [
        'qref run: 20 / 200 tacts matched (10 %)', 'qref run: 90 / 200 tacts matched (40 %)',
        'qref run: 150 / 200 tacts matched (70 %)', 'qref run: 199 / 200 tacts matched (90 %)',
        'qref run: 200 / 200 tacts matched (100 %)']
    terminal = io.StringIO()
    MatchedLines(200, terminal=True)(20, terminal)
    assert terminal.getvalue() == '\rqref run: 20 / 200 tacts matched'


def test_qref_record_into_a_log_writes_no_carriage_return(tmp_path):
    done = _qref(['record', '--bag', tmp_path / 'bag', '--duration', '300'])
    assert done.returncode == 0, done.stderr
    assert '\r' not in done.stderr
    assert all(re.fullmatch(r'record: \d+0 % \(\d+ of 30000, [\d.]+ s, [\d.]+ s left\)', line)
               for line in done.stderr.splitlines()), done.stderr


# --- imu/mag's covariance: N²/Δt plus the rounding term, as the Imu's ----------------------

MAG_ERRORS = ('magnetometer:\n  noise_density: 2.0e-8\n  resolution: 1.0e-7\n'
              'gyroscope:\n  noise_density: 1.0e-4\n  resolution: 1.0e-6\n')


def _covariances(messages):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Imu, MagneticField

    imu = deserialize_message(messages[0][0], Imu)
    mag = deserialize_message(messages[0][3], MagneticField)
    return (np.array(imu.angular_velocity_covariance),
            np.array(imu.linear_acceleration_covariance),
            np.array(mag.magnetic_field_covariance))


def test_mag_covariance_is_filled_like_the_imu_covariances(tmp_path):
    pytest.importorskip('rclpy')
    from qref_ros.core.models import make_model, MODELS
    from qref_ros.imu.files import load_imu_errors
    from qref_ros.stream.processors import EmulatorCore

    (tmp_path / 'mag.yaml').write_text(MAG_ERRORS)
    dt = 0.01
    model = make_model('precession', **MODELS['precession'].defaults())
    core = EmulatorCore(model, dt, 1.0, start_ns=1, imu_errors=load_imu_errors(
        str(tmp_path / 'mag.yaml')))
    rate, force, mag = _covariances(core.batch(1, 5).messages())
    diagonal, off = [0, 4, 8], [1, 2, 3, 5, 6, 7]
    # The magnetometer rounds each sample (r²/12); the gyroscope carries the remainder (r²/6).
    assert np.allclose(mag[diagonal], (2e-8) ** 2 / dt + (1e-7) ** 2 / 12, rtol=1e-12)
    assert np.allclose(rate[diagonal], (1e-4) ** 2 / dt + (1e-6) ** 2 / 6, rtol=1e-12)
    assert not np.any(mag[off]) and not np.any(rate[off]) and not np.any(force)
    ideal = EmulatorCore(model, dt, 1.0, start_ns=1)
    assert not any(np.any(c) for c in _covariances(ideal.batch(1, 5).messages()))


def test_recorded_imu_mag_carries_the_covariance(tmp_path, capsys):
    from qref_ros.bag import iter_messages
    from qref_ros.stream import cdr

    (tmp_path / 'mag.yaml').write_text(MAG_ERRORS)
    bag = tmp_path / 'bag'
    assert cli.main(['record', '--bag', str(bag), '--duration', '0.1', '--imu',
                     str(tmp_path / 'mag.yaml'), '--mag', '--quiet']) == 0
    capsys.readouterr()
    data = [d for _, _, _, d in iter_messages(bag, ['/imu/mag'])]
    _, rows = cdr.decode(data, 'sensor_msgs/msg/MagneticField')
    layout = cdr.MESSAGES['sensor_msgs/msg/MagneticField']
    covariance = rows[:, layout['magnetic_field_covariance']]
    assert len(data) == 10
    assert np.allclose(covariance[:, [0, 4, 8]], (2e-8) ** 2 / 0.01 + (1e-7) ** 2 / 12)

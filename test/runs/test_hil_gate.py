"""
``qref hil`` as a CI gate: a verdict a broken stack cannot pass, refusals before the run.

The stacks under test are test/support/madgwick_node.py (the ahrs Madgwick filter as a
node, the ``stack`` fixture) run whole, answering 2 of every 3 samples, or stamping an hour
late.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import signal
import subprocess
import time

import pytest
from qref_ros.checks import Refusal
from qref_ros.testing import hil_session
from support import PYTHON

pytestmark = pytest.mark.ros


def _hil(tmp_path: Path, name: str, *extra: str, **popen) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PYTHON, '-m', 'qref_ros', 'hil', '--config', 'paper_fig3', '--dt', '0.01',
         '--duration', '6', '--bag', str(tmp_path / name), '--report',
         str(tmp_path / f'{name}.json'), '--quiet', *extra],
        env=dict(os.environ), capture_output=True, text=True, timeout=180, **popen)


@pytest.mark.parametrize('clock', ['realtime', 'fast'])
def test_a_stack_answering_two_of_three_samples_fails_and_one_answering_all_passes(
        stack, tmp_path, clock):
    broken = stack('--answer', '2/3')
    run = _hil(tmp_path, 'broken', '--clock', clock)
    broken.end(signal.SIGINT, timeout=10)
    assert run.returncode == 1, run.stdout + run.stderr
    report = json.loads((tmp_path / 'broken.json').read_text())
    assert report['tacts'] == 600 and not report['passed']
    assert report['unanswered_tacts'] == 200 and report['estimates_judged'] == 400
    assert abs(report['unanswered_percent'] - 100 / 3) < 1e-9
    assert 'qref hil: FAIL: unanswered_percent 33.33 > 1' in run.stdout, run.stdout
    stack()
    whole = _hil(tmp_path, 'whole', '--clock', clock)
    assert whole.returncode == 0, whole.stdout + whole.stderr
    report = json.loads((tmp_path / 'whole.json').read_text())
    assert report['passed'] and report['unanswered_tacts'] == 0
    assert report['estimates_judged'] == report['tacts'] == 600


def test_a_stack_an_hour_late_is_never_judged_and_the_verdict_says_why(stack, tmp_path):
    stack('--offset', '3600')
    run = _hil(tmp_path, 'late')
    assert run.returncode == 1, run.stdout + run.stderr
    verdict = next(line for line in run.stdout.splitlines() if line.startswith('qref hil:'))
    assert 'no estimate was judged' in verdict and "outside the truth's span" in verdict
    assert 's after its end: a clock mismatch' in verdict and 'latency p99 n/a ms' in verdict
    report = json.loads((tmp_path / 'late.json').read_text())
    assert report['estimates_judged'] == 0 and report['not_judged']['outside_span'] > 500
    assert 3500 < report['not_judged']['outside_span_offset_s'] < 3600
    assert report['latency_ms_p99'] is None


def test_ctrl_c_during_qref_hil_writes_the_report_marked_interrupted(stack, tmp_path):
    stack()
    command = [PYTHON, '-m', 'qref_ros', 'hil', '--config', 'paper_fig3', '--dt', '0.01',
               '--duration', '60', '--bag', str(tmp_path / 'cut'), '--report',
               str(tmp_path / 'cut.json'), '--quiet']
    run = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           process_group=0)
    log = tmp_path / 'cut_logs' / 'drift_evaluator.log'
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # until estimates are being judged
        if (tmp_path / 'cut_logs' / 'gyro_emulator.log').exists() and \
                'publishing' in (tmp_path / 'cut_logs' / 'gyro_emulator.log').read_text():
            break
        time.sleep(0.1)
    time.sleep(2.0)  # a couple of seconds of judged estimates
    run.send_signal(signal.SIGINT)
    out, err = run.communicate(timeout=60)
    assert run.returncode == 130, out + err + (log.read_text() if log.exists() else '')
    report = json.loads((tmp_path / 'cut.json').read_text())
    assert report['interrupted'] == 'SIGINT' and not report['passed']
    assert 0 < report['estimates_judged'] < 6000
    assert 'interrupted by SIGINT' in out


def test_the_default_bag_is_fresh_so_the_same_command_runs_twice(stack, tmp_path):
    stack()
    runs = [subprocess.run([PYTHON, '-m', 'qref_ros', 'hil', '--config', 'paper_fig3', '--dt',
                            '0.01', '--duration', '2', '--quiet'], cwd=tmp_path,
                           env=dict(os.environ), capture_output=True, text=True, timeout=180)
            for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], [r.stdout + r.stderr for r in runs]
    bags = sorted(p.name for p in (tmp_path / 'out').iterdir() if not p.name.endswith(
        ('_logs', '.png')))
    assert len(bags) == 2 and all(b.startswith('qref_hil_') for b in bags), bags


def test_hil_session_takes_the_options_of_qref_hil_and_names_a_wrong_threshold(tmp_path):
    with pytest.raises(Refusal) as refused:
        with hil_session(tmp_path / 'bag', thresholds={'max_tilt': 0.5}):
            pass
    text = str(refused.value)
    assert text.startswith("thresholds['max_tilt'] is not allowed: not a threshold")
    assert 'max_tilt_deg' in text and 'max_missing_percent' in text
    with pytest.raises(Refusal, match=r"^thresholds\['max_tilt_deg'\] = -1"):
        with hil_session(tmp_path / 'bag', thresholds={'max_tilt_deg': -1}):
            pass
    with pytest.raises(Refusal, match=r"^imu = 'no_such_preset' is not allowed"):
        with hil_session(tmp_path / 'bag', imu='no_such_preset'):
            pass
    with pytest.raises(Refusal, match=r'^dt = -0.1 is not allowed'):
        with hil_session(tmp_path / 'bag', dt=-0.1):
            pass
    assert not (tmp_path / 'bag').exists() and not (tmp_path / 'bag_logs').exists()


def test_hil_session_with_a_realistic_imu_judges_the_stack(stack, tmp_path):
    with hil_session(tmp_path / 'bag', duration=3.0, imu='consumer', seed=1,
                     report=tmp_path / 'r.json', thresholds={'max_tilt_deg': 5.0}) as session:
        stack()
        report = session.run()
    assert report.tacts == 300 and report.estimates_judged == 300, report.verdict()
    assert report.passed, report.verdict()
    assert json.loads((tmp_path / 'r.json').read_text())['tacts'] == 300
    description = json.loads((tmp_path / 'bag_logs' / 'drift_evaluator.json').read_text())
    assert description['matched'] == 300

"""
What the ``qref`` commands say is true: exclusion reasons, refusals, exit codes, progress.

Each test runs a command in this process (``cli.main``) or as a child process, with short
runs, and checks the one line or the table it prints and its exit code.
"""
from __future__ import annotations

import json

from qref_ros.cli import main as cli
from qref_ros.studies.figures import worst_lines
from qref_ros.studies.sweep import CaseResult
from qref_ros.studies.worst import DEFAULT_BOUNDS
from qref_ros.studies.worst_report import exclusion_text, find_worst, WorstSettings

SHORT_WORST = ['worst', '--dt', '1', '--duration', '200', '--max-evaluations', '103',
               '--max-rate', '0.04', '--workers', '1', '--quiet']
"""The default box, the paper's rate bound: figure 5's case (peak 0.095 rad/s) breaks it."""


def run(capsys, *argv):
    """Return (exit code, stdout, stderr) of ``qref argv`` in this process."""
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as stop:  # argparse's own exits (--help)
        code = stop.code
    out, err = capsys.readouterr()
    return code, out, err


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

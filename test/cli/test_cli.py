"""The ``qref`` command line: eval JSON and table, --config, bad input, table, run hook."""
import io
import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from qref_ros.cli.ui import Progress
from qref_ros.config import SOURCE_CONFIG_DIR
from qref_ros.core.algorithms import algorithm_names, make_algorithm
from qref_ros.core.experiment import run_experiment
from qref_ros.core.models import make_model, MODELS
from support.bags import run_cli

ROOT = Path(__file__).resolve().parents[2]
EVAL_KEYS = {'model', 'params', 'algorithm', 'dt', 'duration', 'steps', 'drift_rate_rad_s',
             'drift_rate_deg_h', 'max_error_rad', 'final_error_rad', 'harmonic_amplitude_rad',
             'elapsed_s', 'steps_per_s'}
FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}


def run(capsys, *argv):
    """Return (exit code, stdout, stderr) of ``qref argv`` in this process."""
    return run_cli(capsys, argv)


def eval_json(capsys, *argv):
    code, out, err = run(capsys, 'eval', '--json', '--quiet', *argv)
    assert code == 0, err
    return json.loads(out)


def test_eval_json_schema_and_values(capsys):
    got = eval_json(capsys, '--model', 'precession', *sum(
        ([f'--{k}', v] for k, v in FIG3.items()), []), '--dt', 1.0, '--duration', 4000)
    assert set(got) == EVAL_KEYS
    ref = run_experiment(make_model('precession', **FIG3), 'third_order', 1.0, 4000.0).summary
    assert got['model'] == 'precession' and got['params'] == FIG3
    assert got['algorithm'] == 'third_order' and got['dt'] == 1.0 and got['duration'] == 4000.0
    assert got['steps'] == 4000 == ref.steps
    assert got['drift_rate_rad_s'] == list(ref.drift_rate_rad_s)
    assert got['drift_rate_deg_h'] == ref.drift_rate_deg_h
    assert got['max_error_rad'] == ref.max_error_rad
    assert got['final_error_rad'] == list(ref.final_error_rad)
    assert got['harmonic_amplitude_rad'] == ref.harmonic_amplitude_rad
    assert got['elapsed_s'] > 0 and got['steps_per_s'] > 0


def test_eval_other_models_frame_and_normalize(capsys):
    coning = eval_json(capsys, '--model', 'coning', '--half-angle', 0.001, '--coning-rate', 2,
                       '--algorithm', 'two_sample', '--dt', 0.01, '--duration', 20,
                       '--frame', 'body', '--normalize')
    ref = run_experiment(make_model('coning', half_angle=0.001, coning_rate=2.0),
                         make_algorithm('two_sample', normalize=True), 0.01, 20.0,
                         frame='body').summary
    assert coning['params'] == {'half_angle': 0.001, 'coning_rate': 2.0}
    assert coning['drift_rate_rad_s'] == list(ref.drift_rate_rad_s)
    three = eval_json(capsys, '--model', 'three_frequency', '--k1', 0.01, '--k2', 0.02,
                      '--k3', 0.03, '--dt', 1, '--duration', 100)
    assert three['params'] == {'k1': 0.01, 'k2': 0.02, 'k3': 0.03}


def test_eval_table(capsys):
    code, out, err = run(capsys, 'eval', '--dt', 1, '--duration', 1000)
    assert code == 0 and err == ''
    for label in ('model             precession', 'algorithm         third_order',
                  '|drift rate|', 'max error', 'harmonic ampl.', '1000 steps'):
        assert label in out


def test_config_loading_and_override(capsys):
    config = SOURCE_CONFIG_DIR / 'paper_fig2.yaml'
    got = eval_json(capsys, '--config', config, '--dt', 1, '--duration', 200)
    assert got['params'] == {'k1': -0.015, 'k2': 0.025, 'k3': 0.045, 'xi': 40 / 41,
                             'eta': -9 / 41}
    got = eval_json(capsys, '--config', config, '--k3', 0.005, '--dt', 1, '--duration', 200)
    assert got['params']['k3'] == 0.005 and got['params']['xi'] == 40 / 41


def test_config_with_run_settings(tmp_path, capsys):
    config = tmp_path / 'run.yaml'
    config.write_text('/**:\n  ros__parameters:\n    model: coning\n    half_angle: 0.002\n'
                      '    coning_rate: 1.0\n    dt: 0.5\n    duration: 50.0\n'
                      '    algorithm: rotation_vector\n')
    got = eval_json(capsys, '--config', config)
    assert (got['model'], got['algorithm'], got['dt'], got['steps']) == (
        'coning', 'rotation_vector', 0.5, 100)
    assert eval_json(capsys, '--config', config, '--duration', 10)['steps'] == 20


def _bad_config(tmp_path, text):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    return path


BAD = [
    (['eval', '--model', 'nope'], "model = 'nope' is not allowed: must be one of "
     + ', '.join(MODELS)),
    (['eval', '--algorithm', 'nope'], 'must be one of ' + ', '.join(algorithm_names())),
    (['eval', '--dt', 'nan'], '--dt = nan is not allowed'),
    (['eval', '--dt', 'inf'], '--dt = inf is not allowed'),
    (['eval', '--dt=-inf'], 'dt = -inf is not allowed'),
    (['eval', '--dt', 'abc'], "argument --dt: 'abc' is not a number"),
    (['eval', '--dt', '-1'], 'dt = -1.0 is not allowed: must be > 0'),
    (['eval', '--dt', '0'], 'dt = 0.0 is not allowed'),
    (['eval', '--duration', '-5'], 'duration = -5.0 is not allowed'),
    (['eval', '--k1', 'nan'], 'k1 = nan is not allowed'),
    (['eval', '--xi', '0.5'], 'xi² + eta²'),
    (['eval', '--dt', '1', '--duration', '10.5'], 'must be a whole number of dt'),
    (['eval', '--model', 'coning', '--xi', '1'], "xi = 1.0 is not allowed: model 'coning' has no"),
    (['eval', '--frame', 'up'], "frame = 'up' is not allowed: must be one of inertial, body"),
    (['eval', '--config', '/nonexistent/qref.yaml'], 'cannot be read'),
    (['eval', '--dt', '1', '--duration', '1'], 'at least 2'),
    (['eval', '--bogus'], 'unrecognized arguments: --bogus'),
    (['table', '--algorithm', 'nope'], 'must be one of ' + ', '.join(algorithm_names())),
    (['table', '--dt', 'nan'], 'dt = nan is not allowed'),
    (['figures', '--out', '/tmp/unused-qref', '--duration', '10.5', '--dt', '1'],
     'must be a whole number of dt'),
    (['record', '--bag', '/tmp/unused-qref-bag', '--dt', '1e-10'], 'dt = 1e-10 is not allowed'),
    (['record', '--bag', '/tmp/unused-qref-bag', '--start-time=-1'], '--start-time = -1 is not'),
    (['record', '--bag', '/tmp/unused-qref-bag', '--start-time', 'x'], "--start-time = 'x'"),
    (['bag-info', '/nonexistent/bag'], 'no bag at'),
]


@pytest.mark.parametrize('argv, message', BAD, ids=[' '.join(a) for a, _ in BAD])
def test_bad_input_one_line_exit_2(argv, message, capsys):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert out == ''
    assert err.count('\n') == 1 and err.startswith(f'qref {argv[0]}: error: '), err
    assert message in err and 'Traceback' not in err


@pytest.mark.parametrize('text, message', [
    ('/**: [unclosed\n', 'is not valid YAML'),
    ('just text\n', 'must map node names'),
    ('/**:\n  ros__parameters: 3\n', "has no 'ros__parameters' mapping"),
    ('/**:\n  ros__parameters:\n    model: precession\n    xi: 0.1\n', 'xi² + eta²'),
    ('/**:\n  ros__parameters:\n    k1: fast\n', "k1 = 'fast' is not allowed"),
    ('/**:\n  ros__parameters:\n    model: warp\n', "model = 'warp' is not allowed"),
])
def test_malformed_config(tmp_path, text, message, capsys):
    code, out, err = run(capsys, 'eval', '--config', _bad_config(tmp_path, text))
    assert code == 2 and out == '' and err.count('\n') == 1 and message in err, err


def test_existing_bag_dir_refused(tmp_path, capsys):
    (tmp_path / 'bag').mkdir()
    code, out, err = run(capsys, 'record', '--bag', tmp_path / 'bag', '--dt', 1,
                         '--duration', 10)
    assert code == 2 and err.count('\n') == 1 and '--overwrite' in err


def test_wrap_warning(capsys):
    code, out, err = run(capsys, 'eval', '--config', SOURCE_CONFIG_DIR / 'paper_fig1.yaml',
                         '--algorithm', 'first_order', '--dt', 10, '--duration', 200000)
    assert code == 0
    assert err.count('\n') == 1 and 'warning' in err and 'near π' in err


def test_progress_bar_draws_after_threshold():
    stream = io.StringIO()
    bar = Progress('eval', stream=stream, after_s=0.0, terminal=True)
    bar(50, 100)
    bar(100, 100)
    bar.close()
    text = stream.getvalue()
    assert '\r' in text and '100.0%' in text and text.endswith('\n')
    quiet = io.StringIO()
    late = Progress('eval', stream=quiet, after_s=60.0)
    late(100, 100)
    late.close()
    assert quiet.getvalue() == ''


def test_drift_table_command(capsys):
    code, out, err = run(capsys, 'table', '--dt', 1, '--duration', 400)
    assert code == 0 and err == ''
    rows = [line for line in out.splitlines() if line[:3].strip() in {'5', '6', '7', '8'}]
    assert len(rows) == 4
    code, out, _ = run(capsys, 'table', '--dt', 1, '--duration', 400, '--json')
    table = json.loads(out)
    assert [r['figure'] for r in table] == [5, 6, 7, 8]
    model = make_model('precession', **FIG3)
    ref = run_experiment(model, 'third_order', 1.0, 400.0).summary
    assert table[2]['drift_rate_rad_s'] == list(ref.drift_rate_rad_s)


def test_run_hook_calls_pipeline(monkeypatch, capsys):
    from qref_ros.runs import pipeline

    seen = {}

    def fake_run(settings, options):
        seen.update(settings=settings, options=options)
        return 7

    monkeypatch.setattr(pipeline, 'run_pipeline', fake_run)
    code, _, _ = run(capsys, 'run', '--clock', 'realtime', '--rate-factor', 2, '--bag', 'b',
                     '--overwrite', '--dt', 0.001, '--k3', 0.01)
    assert code == 7
    options, settings = seen['options'], seen['settings']
    assert (options.clock, options.rate_factor, options.bag, options.overwrite) == (
        'realtime', 2.0, Path('b'), True)
    assert settings.dt == 0.001 and settings.params['k3'] == 0.01
    assert settings.steps == 60000 and settings.algorithm.name == 'third_order'


def test_subprocess_exit_codes():
    bad = subprocess.run([sys.executable, '-m', 'qref_ros', 'eval', '--model', 'nope'],
                         capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert bad.returncode == 2 and bad.stdout == ''
    assert bad.stderr.count('\n') == 1 and 'Traceback' not in bad.stderr
    good = subprocess.run([sys.executable, '-m', 'qref_ros', 'eval', '--json', '--dt', '1',
                           '--duration', '100'], capture_output=True, text=True, cwd=ROOT,
                          timeout=60)
    assert good.returncode == 0 and set(json.loads(good.stdout)) == EVAL_KEYS
    assert np.isfinite(json.loads(good.stdout)['drift_rate_deg_h'])

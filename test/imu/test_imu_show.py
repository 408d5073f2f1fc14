"""``qref imu show`` and ``--imu-format``: the command line of the dialects."""
from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Tuple

import pytest
from qref_ros.cli.main import main
from qref_ros.imu.dialects import DIALECTS, read_description, write_description
from qref_ros.imu.files import load_imu_errors

FILES = Path(__file__).resolve().parent / 'files'


def qref(*argv: str) -> Tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize('dialect', sorted(DIALECTS))
def test_show_writes_the_model_with_its_conversions_as_comments(tmp_path, dialect):
    source = FILES / 'rwth_imu_simulator.yaml'
    code, text, err = qref('imu', 'show', str(source), '--as', dialect)
    assert code == 0 and not err
    config = read_description(source).config
    written = write_description(config, dialect, 200.0)  # the file's own rate
    assert text.endswith(written.text)
    head = text[:-len(written.text)]
    xml = dialect in ('gazebo-sdf', 'rotors')
    assert head.startswith('<!--' if xml else ('%YAML:1.0\n#' if dialect == 'openvins' else '#'))
    assert "the IMU error model of '" in head and 'read from rwth-irt IMU-Simulator YAML' in head
    for note in written.not_held:  # an XML comment cannot hold '--'
        assert (note.replace('--', '- -') if xml else note) in head
    path = tmp_path / f'shown.{dialect}'
    path.write_text(text, encoding='utf-8')
    again = read_description(path)
    assert again.dialect == dialect
    if dialect == 'rwth':  # the same dialect: the same model, to the bit
        assert again.config == config


def test_show_of_a_preset_needs_a_rate_for_a_dialect_that_states_one():
    code, text, err = qref('imu', 'show', 'adis16448', '--as', 'gazebo-sdf')
    assert code == 2 and not text
    assert err.strip() == ('qref imu show: error: --rate is not allowed: Gazebo SDF '
                           '<sensor type="imu"> states a sample rate and preset adis16448 has '
                           'none: give --rate HZ')
    code, text, _ = qref('imu', 'show', 'adis16448', '--as', 'gazebo-sdf', '--rate', '400')
    assert code == 0 and '<update_rate>400.0</update_rate>' in text
    code, text, _ = qref('imu', 'show', 'stim300')
    assert code == 0 and text.startswith('# qref imu show: the IMU error model of preset '
                                         'stim300, as qref error file.')


def test_show_of_a_bag_is_its_recorded_model_at_its_rate(tmp_path):
    bag = tmp_path / 'bag'
    assert qref('record', '--imu', str(FILES / 'gazebo_imu.sdf'), '--dt', '0.004',
                '--duration', '0.2', '--seed', '6', '--bag', str(bag))[0] == 0
    code, text, _ = qref('imu', 'show', str(bag), '--as', 'gazebo-sdf')
    assert code == 0 and '<update_rate>250.0</update_rate>' in text
    path = tmp_path / 'from_bag.sdf'
    path.write_text(text, encoding='utf-8')
    assert read_description(path).config == read_description(
        FILES / 'gazebo_imu.sdf').config
    ideal = tmp_path / 'ideal'
    assert qref('record', '--dt', '0.01', '--duration', '0.1', '--bag', str(ideal))[0] == 0
    code, _, err = qref('imu', 'show', str(ideal))
    assert code == 2 and 'its run had an ideal sensor' in err


def test_imu_format_forces_a_dialect_on_every_command_taking_imu(tmp_path):
    euroc = str(FILES / 'euroc_sensor.yaml')
    bag = tmp_path / 'bag'
    code, _, err = qref('record', '--imu', euroc, '--imu-format', 'kalibr', '--dt', '0.01',
                        '--duration', '0.1', '--bag', str(bag))
    assert code == 2 and not bag.exists()  # refused before any work
    assert err.count('\n') == 1 and f"imu = '{euroc}' (Kalibr imu.yaml): sensor_type is not " \
        'allowed: not a Kalibr imu.yaml key' in err
    code, _, _ = qref('record', '--imu', euroc, '--imu-format', 'euroc', '--dt', '0.01',
                      '--duration', '0.1', '--bag', str(bag))
    assert code == 0
    code, _, err = qref('record', '--imu-format', 'euroc', '--dt', '0.01', '--duration', '0.1',
                        '--bag', str(tmp_path / 'other'))
    assert code == 2 and '--imu-format = ' in err and 'needs --imu' in err
    code, _, err = qref('allan', '--imu', 'stim300', '--imu-format', 'kalibr', '--duration',
                        '10', '--no-plot')
    assert code == 2 and 'stim300 is a preset (a qref error file)' in err


def test_a_file_of_no_dialect_is_refused_in_one_line(tmp_path):
    path = tmp_path / 'notes.yaml'
    path.write_text('imu: adis16448\nrate: 200\n', encoding='utf-8')
    code, _, err = qref('allan', '--imu', str(path), '--duration', '10', '--no-plot')
    assert code == 2 and err.count('\n') == 1
    assert 'imu is not allowed: not a key of an error file' in err
    assert load_imu_errors('ideal').is_ideal


@pytest.mark.parametrize('argv, line', [
    (['imu', 'show', 'stim300', '--rat', '5'], 'qref imu show: error: unrecognized arguments: '
     '--rat 5 (abbreviations are not taken: did you mean --rate?)'),
    (['imu', 'show', 'stim300', '--ass', 'kalibr'], 'qref imu show: error: unrecognized '
     'arguments: --ass kalibr (did you mean --as?)'),
    (['imu', 'show', 'stim300', '--as', 'kalibrr'], 'qref imu show: error: argument --as: '
     "invalid choice: 'kalibrr'"),
    (['imu'], 'qref imu: error: the following arguments are required: show'),
])
def test_a_misspelt_option_of_imu_show_names_the_subcommand_and_the_nearest_option(argv, line):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as stop:  # argparse's own refusals
            code = stop.code
    assert code == 2 and out.getvalue() == '' and err.getvalue().count('\n') == 1
    assert err.getvalue().startswith(line), err.getvalue()

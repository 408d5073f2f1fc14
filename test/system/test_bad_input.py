"""
Bad input is refused: one line naming the parameter, the value and what is allowed.

CLI cases run ``qref`` in this process (its ``main`` is the console script); node start-up
cases run each node as a process (all cases started at once, then awaited); run-time cases
set parameters of live node processes through their parameter services, as ``ros2 param
set`` does, and check the node stays up and keeps its value. No case may print a traceback.
"""
from __future__ import annotations

import signal
import subprocess
from typing import Dict, List, Tuple

import pytest
from qref_ros.cli import main as cli
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from support import FIG3, PYTHON
from support.nodes import NodeProcess
from support.probe import Probe

pytestmark = pytest.mark.ros

BAD_YAML = '/**:\n  ros__parameters:\n    dt: [0.1\n'
NOT_PARAMS = '- dt\n- 0.1\n'
NO_SECTION = '/**:\n  dt: 0.1\n'
TEXT_DT = '/**:\n  ros__parameters:\n    dt: fast\n'
NEGATIVE_DT = '/**:\n  ros__parameters:\n    dt: -0.01\n'


@pytest.fixture
def files(tmp_path) -> Dict[str, str]:
    """Parameter files and paths the cases refer to as {name}."""
    paths = {}
    for name, text in (('bad_yaml', BAD_YAML), ('not_params', NOT_PARAMS),
                       ('no_section', NO_SECTION), ('text_dt', TEXT_DT),
                       ('negative_dt', NEGATIVE_DT)):
        path = tmp_path / f'{name}.yaml'
        path.write_text(text)
        paths[name] = str(path)
    existing = tmp_path / 'existing_bag'
    existing.mkdir()
    (existing / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    paths['existing'] = str(existing)
    a_file = tmp_path / 'a_file'
    a_file.write_text('not a directory')
    paths['unwritable'] = str(a_file / 'bag')  # below a regular file: cannot be created
    paths['missing'] = str(tmp_path / 'no_such.yaml')
    paths['new_bag'] = str(tmp_path / 'new_bag')
    return paths


# (argv, words the one error line must contain: parameter, value, what is allowed)
CLI_CASES: List[Tuple[List[str], List[str]]] = [
    (['eval', '--dt', 'abc'], ['--dt', "'abc'", 'not a number']),
    (['eval', '--dt', 'nan'], ['dt', 'nan', 'finite']),
    (['eval', '--dt', 'inf'], ['dt', 'inf', 'finite']),
    (['eval', '--dt', '-0.1'], ['dt', '-0.1', '> 0']),
    (['eval', '--dt', '0'], ['dt', '0', '> 0']),
    (['eval', '--duration', '-5'], ['duration', '-5', '> 0']),
    (['eval', '--k1', 'nan'], ['k1', 'nan', 'finite']),
    (['eval', '--xi', '0.6', '--eta', '0.6'], ['xi = 0.6', 'eta = 0.6', 'must be 1']),
    (['eval', '--xi', 'inf'], ['xi', 'inf', 'finite']),
    (['eval', '--model', 'spinning_top'], ['model', "'spinning_top'", 'precession']),
    (['eval', '--algorithm', 'rk99'], ['algorithm', "'rk99'", 'third_order']),
    (['eval', '--frame', 'sideways'], ['frame', "'sideways'", 'inertial']),
    (['eval', '--model', 'coning', '--half-angle', '0'],
     ['--half-angle = 0.0', '(0, 3.14159) rad']),
    (['eval', '--config', '{missing}'], ['config', 'no_such.yaml', 'cannot be read']),
    (['eval', '--config', '{bad_yaml}'], ['config', 'bad_yaml.yaml', 'not valid YAML']),
    (['eval', '--config', '{not_params}'], ['config', 'not_params.yaml', 'ros__parameters']),
    (['eval', '--config', '{no_section}'], ['config', 'no_section.yaml', 'ros__parameters']),
    (['eval', '--config', '{text_dt}'], ['dt', "'fast'"]),
    (['eval', '--config', '{negative_dt}'], ['dt', '-0.01', '> 0']),
    (['record', '--bag', '{existing}'], ['bag', 'existing_bag', 'exists', '--overwrite']),
    (['record', '--bag', '{unwritable}', '--duration', '1'], ['a_file', 'bag', 'cannot']),
    (['record', '--bag', '{new_bag}', '--start-time', 'yesterday'],
     ['--start-time', "'yesterday'", '>= 0']),
    (['run', '--bag', '{existing}'], ['bag', 'existing_bag', 'exists', '--overwrite']),
    (['run', '--rate-factor', '0'], ['rate-factor', "'0'", '> 0']),
    (['run', '--clock', 'sundial'], ['--clock', "'sundial'", 'realtime']),
    (['rates', '--step', '-1'], ['--step', "'-1'", '> 0']),
]


def _one_error_line(stderr: str, words: List[str], name: str) -> None:
    lines = [line for line in stderr.splitlines() if f'{name}: error:' in line]
    assert len(lines) == 1, stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert 'Traceback' not in stderr


@pytest.mark.parametrize('argv, words', CLI_CASES, ids=[' '.join(c[0]) for c in CLI_CASES])
def test_cli_refuses_bad_input_in_one_line(capsys, files, argv, words):
    argv = [a.format(**files) for a in argv] + (['--quiet'] if argv[0] in ('eval', 'record')
                                                else [])
    try:
        code = cli.main(argv)
    except SystemExit as stop:  # argparse usage errors
        code = stop.code
    out, err = capsys.readouterr()
    assert code == 2, out + err
    _one_error_line(err, words, f'qref {argv[0]}')


def test_the_console_script_gives_the_same_one_line(files):
    """The same refusal through a real process (exit code and stderr as a user sees them)."""
    run = subprocess.run([PYTHON, '-m', 'qref_ros', 'eval', '--dt', 'nan'],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        'qref eval: error: --dt = nan is not allowed: must be a finite real number']


EMULATOR_REALTIME = {'start_on': 'now'}
# (node, -p parameters or --params-file name, words the error line must contain)
NODE_CASES = [
    ('gyro_emulator', {'dt': -0.001}, ['dt = -0.001', '(0, 10]']),
    ('gyro_emulator', {'dt': 0.0}, ['dt = 0.0', '(0, 10]']),
    ('gyro_emulator', {'dt': 'abc'}, ['dt', "'abc'", 'double']),
    ('gyro_emulator', {'dt': '.nan'}, ['dt = nan', 'finite']),
    ('gyro_emulator', {'k2': '.inf'}, ['k2 = inf', 'finite']),
    ('gyro_emulator', {'xi': 0.6, 'eta': 0.6}, ['xi = 0.6', 'eta = 0.6', 'must be 1']),
    ('gyro_emulator', {'model': 'wobble'}, ["model = 'wobble'", 'precession']),
    ('gyro_emulator', {'clock': 'sundial'}, ["clock = 'sundial'", 'realtime, fast']),
    ('gyro_emulator', {'qos_depth': 0}, ['qos_depth = 0', '[1, 100000]']),
    ('gyro_emulator', {'min_subscribers': [1, 1]}, ['min_subscribers', '3 integers']),
    ('gyro_emulator', {'realtime_priority': 100}, ['realtime_priority = 100', '[0, 99]']),
    ('gyro_emulator', 'bad_yaml', ['params file', 'bad_yaml.yaml']),
    ('gyro_emulator', 'negative_dt', ['dt = -0.01', '(0, 10]']),
    ('attitude_integrator', {'algorithm': 'rk99'}, ["algorithm = 'rk99'", 'third_order']),
    ('attitude_integrator', {'input': 'telepathy'}, ["input = 'telepathy'", 'delta_angle']),
    ('attitude_integrator', {'alignment': 'given', 'initial_orientation': [0.0, 0.0, 0.0, 0.0]},
     ['initial_orientation', 'not all zero']),
    ('drift_evaluator', {'bag': '{existing}'}, ['bag', 'existing_bag', 'exists']),
    ('drift_evaluator', {'bag': '{unwritable}'}, ['bag', 'a_file', 'cannot be created']),
    ('drift_evaluator', {'frame': 'sideways'}, ["frame = 'sideways'", 'inertial, body']),
    ('drift_evaluator', {'flush_period': 0.0}, ['flush_period = 0.0', '[0.01, 3600]']),
    ('drift_evaluator', {'bag': '{new_bag}', 'bag_topics': ['/tf']},
     ["bag_topics = '/tf'", 'pipeline topics']),
]


def test_nodes_refuse_bad_parameters_at_start(files, tmp_path, domain):
    """Every case as its own node process, all at once; each exits 2 with one line."""
    procs = []
    for node, params, words in NODE_CASES:
        if isinstance(params, str):
            extra, params = ['--params-file', files[params]], {}
        else:
            extra = []
            params = {k: (v.format(**files) if isinstance(v, str) else v)
                      for k, v in params.items()}
        if node == 'gyro_emulator':
            params = {**EMULATOR_REALTIME, **params}
        procs.append((NodeProcess(node, params, domain, tmp_path, ros_args=extra), words))
    failures = []
    for proc, words in procs:
        code = proc.wait(timeout=120)
        text = proc.output()
        lines = [line for line in text.splitlines() if f'{proc.name}: error:' in line]
        if code != 2 or len(lines) != 1 or 'Traceback' in text or not all(
                word in lines[0] for word in words):
            failures.append(f'{proc.name} exit {code}, wanted {words}:\n{text}')
    assert not failures, '\n\n'.join(failures)
    assert len(NODE_CASES) + len(CLI_CASES) >= 30


def _value(value) -> ParameterValue:
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)


class ParamClient:
    """``ros2 param set`` / ``get`` over the parameter services of a node."""

    def __init__(self, probe: Probe, node: str) -> None:
        self.probe = probe
        self.set = probe.node.create_client(SetParameters, f'/{node}/set_parameters')
        self.get = probe.node.create_client(GetParameters, f'/{node}/get_parameters')
        probe.wait_for(lambda: self.set.service_is_ready() and self.get.service_is_ready(),
                       what=f'{node} parameter services')

    def _call(self, client, request):
        future = client.call_async(request)
        self.probe.wait_for(future.done, what='parameter service reply')
        return future.result()

    def set_value(self, name: str, value) -> Tuple[bool, str]:
        """Set one parameter; return (successful, reason)."""
        request = SetParameters.Request(parameters=[ParameterMsg(name=name,
                                                                 value=_value(value))])
        result = self._call(self.set, request).results[0]
        return result.successful, result.reason

    def get_value(self, name: str):
        """Return the current value of one parameter."""
        value = self._call(self.get, GetParameters.Request(names=[name])).values[0]
        return rclpy.parameter.parameter_value_to_python(value)


RUNTIME_CASES = [
    # rclpy checks the descriptor's range first: 'Parameter rate_factor out of range Min:
    # 0.001, Max: 1000.0, value: 0.0'; what the range cannot say, the node's check says.
    ('gyro_emulator', 'rate_factor', 0.0, ['rate_factor', '0.0', '0.001', '1000']),
    ('gyro_emulator', 'rate_factor', -2.0, ['rate_factor', '-2.0', '0.001', '1000']),
    ('gyro_emulator', 'rate_factor', float('nan'), ['rate_factor', 'nan', '0.001', '1000']),
    ('gyro_emulator', 'rate_factor', float('inf'), ['rate_factor', 'inf', '0.001', '1000']),
    ('gyro_emulator', 'rate_factor', 1e6, ['rate_factor', '1000000.0', '0.001', '1000']),
    ('gyro_emulator', 'rate_factor', 'fast', ['rate_factor', "'fast'", 'double']),
    ('gyro_emulator', 'dt', 0.01, ['dt', 'read-only']),
    ('gyro_emulator', 'model', 'coning', ['model', 'read-only']),
    ('attitude_integrator', 'algorithm', 'rk99', ['algorithm', 'read-only']),
    ('drift_evaluator', 'bag', '/tmp/elsewhere', ['bag', 'read-only']),
]


def test_running_nodes_refuse_bad_sets_and_stay_up(tmp_path, domain):
    probe = Probe(domain)
    nodes = {}
    try:
        nodes['gyro_emulator'] = NodeProcess(
            'gyro_emulator', {**FIG3, 'clock': 'realtime', 'dt': 0.01, 'duration': 0.0,
                              'start_on': 'now'}, domain, tmp_path)
        nodes['attitude_integrator'] = NodeProcess('attitude_integrator', {}, domain, tmp_path)
        nodes['drift_evaluator'] = NodeProcess('drift_evaluator', {}, domain, tmp_path)
        clients = {name: ParamClient(probe, name) for name in nodes}
        for node, name, value, words in RUNTIME_CASES:
            before = clients[node].get_value(name)
            ok, reason = clients[node].set_value(name, value)
            assert not ok, (node, name, value)
            for word in words:
                assert word in reason, (word, reason)
            assert '\n' not in reason
            assert clients[node].get_value(name) == before
        # An allowed value is taken, and the emulator is still publishing afterwards.
        assert clients['gyro_emulator'].set_value('rate_factor', 2.0) == (True, '')
        assert clients['gyro_emulator'].get_value('rate_factor') == 2.0
        seen = len(probe.truth_stamps)
        probe.wait_for(lambda: len(probe.truth_stamps) > seen + 10, what='emulator still up')
        for name, node in nodes.items():
            assert node.alive(), node.output()
            node.signal(signal.SIGINT)
            assert node.wait() == 0
            assert 'Traceback' not in node.output()
    finally:
        for node in nodes.values():
            node.stop()
        probe.close()


@pytest.mark.parametrize('value', ['', '0', ' 7', '7 ', '101', '232'])
def test_every_domain_fast_dds_can_open_is_accepted(value):
    from qref_ros.ros.environment import domain_id_problem

    assert domain_id_problem({'ROS_DOMAIN_ID': value}) is None
    assert domain_id_problem({}) is None


@pytest.mark.parametrize('value', ['233', '1000', '-1', '+5', '1e3', 'abc', '٣'])
def test_a_domain_fast_dds_cannot_open_is_named_in_one_line(value):
    from qref_ros.ros.environment import domain_id_problem

    refusal = domain_id_problem({'ROS_DOMAIN_ID': value})
    assert refusal is not None
    problem = str(refusal)
    assert '\n' not in problem
    assert f'ROS_DOMAIN_ID = {value!r} is not allowed' in problem
    assert 'from 0 to 232' in problem

"""
The launch file and config/pipeline.yaml cannot silently rot.

``launch`` and ``launch_ros`` are not installable here, so the launch description itself is
only built when they can be imported. What always runs: the launch file parses, names only
installed executables and declared parameters; pipeline.yaml loads, every key is a declared
parameter of its node with an allowed value, and rclpy's own parameter-file loading gives the
nodes exactly those values.
"""
from __future__ import annotations

import ast
from pathlib import Path
import re

import pytest
from qref_ros.nodes import attitude_integrator, drift_evaluator, gyro_emulator
from qref_ros.params import load_parameter_file
import rclpy
from rclpy.signals import SignalHandlerOptions
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'launch' / 'qref_pipeline.launch.py'
PIPELINE = ROOT / 'config' / 'pipeline.yaml'
MODEL = ROOT / 'config' / 'paper_fig3.yaml'
NODES = {'gyro_emulator': gyro_emulator, 'attitude_integrator': attitude_integrator,
         'drift_evaluator': drift_evaluator}
CLASSES = {'gyro_emulator': gyro_emulator.GyroEmulator,
           'attitude_integrator': attitude_integrator.AttitudeIntegrator,
           'drift_evaluator': drift_evaluator.DriftEvaluator}
OVERRIDES = {'emulator': 'gyro_emulator', 'integrator': 'attitude_integrator',
             'evaluator': 'drift_evaluator'}
"""Names of the launch file's parameter dicts → the node they are given to."""


def _specs(node: str):
    return {spec.name: spec for spec in NODES[node].SPECS}


def _console_scripts():
    text = (ROOT / 'setup.py').read_text()
    return set(re.findall(r"'(\w+) = qref_ros[\w.]*:main'", text))


def test_setup_installs_launch_and_config():
    text = (ROOT / 'setup.py').read_text()
    assert "glob('launch/*.launch.py')" in text and "glob('config/*.yaml')" in text
    assert {'gyro_emulator', 'attitude_integrator', 'drift_evaluator', 'qref'} <= \
        _console_scripts()


def test_launch_file_parses_and_names_installed_executables_and_declared_parameters():
    tree = ast.parse(LAUNCH_FILE.read_text(), str(LAUNCH_FILE))
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in functions
    nodes = []
    for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call)):
        if getattr(call.func, 'id', None) == 'Node':
            keywords = {k.arg: k.value for k in call.keywords}
            executable, name = keywords['executable'].value, keywords['name'].value
            nodes.append(executable)
            assert executable in _console_scripts()
            assert name == executable
    assert sorted(nodes) == sorted(NODES)
    # Every emulator['x'] = … / integrator[...] / evaluator[...] is a parameter of that node.
    assigned = 0
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Store):
            owner = OVERRIDES[node.value.id]
            key = node.slice
            if isinstance(key, ast.Constant):
                assert key.value in _specs(owner), (owner, key.value)
                assigned += 1
            else:  # a loop over literal names
                loop = next(n for n in ast.walk(tree) if isinstance(n, ast.For)
                            and getattr(n.target, 'id', None) == key.id)
                for element in loop.iter.elts:
                    assert element.value in _specs(owner), (owner, element.value)
                    assigned += 1
    assert assigned >= 8


def test_pipeline_yaml_keys_are_declared_parameters_with_allowed_values():
    merged = load_parameter_file(PIPELINE)
    sections = yaml.safe_load(PIPELINE.read_text())
    assert set(sections) == set(NODES)
    seen = {}
    for node, section in sections.items():
        parameters = section['ros__parameters']
        specs = _specs(node)
        for key, value in parameters.items():
            assert key in specs, f'{node}: {key} is not a declared parameter'
            assert specs[key].check(value) is None, specs[key].check(value)
            seen[key] = value
        # Model parameters belong in the model files, not here.
        assert not set(parameters) & {'model', 'k1', 'k2', 'k3', 'xi', 'eta'}
    assert merged == seen


@pytest.mark.parametrize('node', sorted(NODES))
def test_rclpy_loads_pipeline_yaml_into_the_nodes(node):
    files = ['--params-file', str(PIPELINE)]
    if node == 'gyro_emulator':
        files += ['--params-file', str(MODEL)]
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', *files], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        instance = CLASSES[node](context=context)
        try:
            expected = dict(yaml.safe_load(PIPELINE.read_text())[node]['ros__parameters'])
            if node == 'gyro_emulator':
                expected.update(load_parameter_file(MODEL))
            for key, value in expected.items():
                assert instance.get_parameter(key).value == value, key
        finally:
            instance.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_generate_launch_description(tmp_path):
    # launch_ros first: this checkout's launch/ directory imports as a namespace 'launch'.
    pytest.importorskip('launch_ros.actions')
    import launch

    namespace = {}
    exec(compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), 'exec'), namespace)
    description = namespace['generate_launch_description']()
    assert isinstance(description, launch.LaunchDescription)
    declared = {a.name: a for a in description.get_launch_arguments()}
    assert set(declared) == set(namespace['ARGUMENTS'])
    context = launch.LaunchContext()
    for name, argument in declared.items():
        context.launch_configurations[name] = argument.default_value[0].text \
            if argument.default_value else ''
    context.launch_configurations.update({
        'params_file': str(PIPELINE), 'config': str(MODEL), 'clock': 'fast',
        'bag': str(tmp_path / 'bag')})
    actions = namespace['_nodes'](context)
    executables = [a.node_executable for a in actions if hasattr(a, 'node_executable')]
    assert sorted(executables) == sorted(NODES)

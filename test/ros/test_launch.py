"""
The launch file and config/pipeline.yaml cannot silently rot.

``launch`` and ``launch_ros`` are not installable here, so the launch file runs against
recording stand-ins of the few classes it uses: its description declares ARGUMENTS and its
OpaqueFunction builds the three nodes with qref_ros.ros.launching's parameter sources. Those
sources are then loaded into the real nodes by rclpy, and every value must be declared and
allowed; pipeline.yaml likewise.
"""
from __future__ import annotations

from pathlib import Path
import sys
import types
from typing import Any, Dict, List

import pytest
from qref_ros.config import load_parameter_file
from qref_ros.ros import launching
from qref_ros.ros.nodes import attitude_integrator, drift_evaluator, gyro_emulator
import rclpy
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
import yaml

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / 'launch' / 'qref_pipeline.launch.py'
PIPELINE = ROOT / 'config' / 'pipeline.yaml'
MODEL = ROOT / 'config' / 'paper_fig3.yaml'
MODULES = {'gyro_emulator': gyro_emulator, 'attitude_integrator': attitude_integrator,
           'drift_evaluator': drift_evaluator}
CLASSES = {'gyro_emulator': gyro_emulator.GyroEmulator,
           'attitude_integrator': attitude_integrator.AttitudeIntegrator,
           'drift_evaluator': drift_evaluator.DriftEvaluator}
GIVEN = [
    {},
    {'clock': 'fast', 'dt': '0.1', 'duration': '600', 'bag': 'out/fig3'},
    {'bag': 'out/live', 'overwrite': 'true', 'k3': '0.01', 'algorithm': 'two_sample'},
    {'config': str(ROOT / 'config' / 'paper_fig1.yaml'), 'rate_factor': '2.5'},
    {'model': 'coning', 'half_angle': '0.05', 'coning_rate': '3.0', 'clock': 'realtime'},
]


def _installed(name: str) -> str:
    return str(ROOT / 'config' / name)


class _Recorded:
    """A stand-in launch class: keeps its constructor arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


def _stub_launch(monkeypatch: pytest.MonkeyPatch, values: Dict[str, str]) -> None:
    """Install recording ``launch``, ``launch_ros`` and ament_index stand-ins."""
    class LaunchConfiguration(_Recorded):
        def perform(self, context: Any) -> str:
            return values.get(self.args[0], launching.ARGUMENTS[self.args[0]][0])

    names = {'launch': ['LaunchDescription'],
             'launch.actions': ['DeclareLaunchArgument', 'OpaqueFunction',
                                'RegisterEventHandler', 'Shutdown', 'TimerAction'],
             'launch.event_handlers': ['OnProcessExit'], 'launch.substitutions': [],
             'launch_ros': [], 'launch_ros.actions': ['Node'], 'ament_index_python': [],
             'ament_index_python.packages': []}
    for module_name, classes in names.items():
        module = types.ModuleType(module_name)
        for cls in classes:
            setattr(module, cls, type(cls, (_Recorded,), {}))
        monkeypatch.setitem(sys.modules, module_name, module)
    sys.modules['launch.substitutions'].LaunchConfiguration = LaunchConfiguration
    sys.modules['ament_index_python.packages'].get_package_share_directory = \
        lambda package: str(ROOT)


@pytest.mark.parametrize('given', GIVEN)
def test_the_launch_file_builds_the_three_nodes_from_launching(monkeypatch, given):
    _stub_launch(monkeypatch, given)
    namespace: Dict[str, Any] = {}
    exec(compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), 'exec'), namespace)
    description = namespace['generate_launch_description']()
    actions = description.args[0]
    declared = {a.args[0]: a.kwargs['default_value'] for a in actions[:-1]}
    assert declared == {name: d for name, (d, _) in launching.ARGUMENTS.items()}
    built = actions[-1].kwargs['function'](context=None)
    nodes, handler = built[:3], built[3]
    expected = launching.node_parameters(
        {k: given.get(k, d) for k, (d, _) in launching.ARGUMENTS.items()}, _installed)
    assert [n.kwargs['executable'] for n in nodes] == list(launching.NODES)
    for node in nodes:
        name = node.kwargs['executable']
        assert node.kwargs['name'] == name and node.kwargs['package'] == 'qref_ros'
        assert node.kwargs['parameters'] == expected[name]
    exit_handler = handler.args[0]
    assert exit_handler.kwargs['target_action'] is nodes[2]
    timer = exit_handler.kwargs['on_exit'][0]
    assert timer.kwargs['period'] == float(given.get('linger', '1.0'))


def _load(node: str, sources: List[Any]) -> Dict[str, Any]:
    """Start the real node with the sources (files via --params-file, dicts as overrides)."""
    files = [a for s in sources if isinstance(s, str) for a in ('--params-file', s)]
    overrides = [Parameter(k, value=v) for s in sources if isinstance(s, dict)
                 for k, v in s.items()]
    context = rclpy.context.Context()
    rclpy.init(args=['--ros-args', *files], context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        instance = CLASSES[node](context=context, parameter_overrides=overrides)
        try:
            return {name: instance.get_parameter(name).value for name in instance.values}
        finally:
            instance.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('given', GIVEN[1:3])
def test_launched_nodes_take_their_parameters(tmp_path, given):
    """The real nodes accept every launched value and end with exactly what was given."""
    given = {**given, **({'bag': str(tmp_path / 'bag')} if 'bag' in given else {})}
    sources = launching.node_parameters(given, _installed)
    for node, node_sources in sources.items():
        values = _load(node, node_sources)
        for source in node_sources:
            items = load_parameter_file(source) if isinstance(source, str) else source
            if isinstance(source, str) and source == str(PIPELINE):
                items = yaml.safe_load(PIPELINE.read_text())[node]['ros__parameters']
            for key, value in items.items():
                if not any(isinstance(s, dict) and key in s for s in node_sources[
                        node_sources.index(source) + 1:]):
                    assert values[key] == value, (node, key)


def test_pipeline_yaml_keys_are_declared_parameters_with_allowed_values():
    sections = yaml.safe_load(PIPELINE.read_text())
    assert set(sections) == set(MODULES)
    for node, section in sections.items():
        specs = {spec.name: spec for spec in MODULES[node].SPECS}
        for key, value in section['ros__parameters'].items():
            assert key in specs, f'{node}: {key} is not a declared parameter'
            assert specs[key].check(value) is None, specs[key].check(value)
        # Model parameters belong in the model files, not here.
        assert not set(section['ros__parameters']) & {'model', 'k1', 'k2', 'k3', 'xi', 'eta'}


def test_launch_arguments_cover_every_model_parameter():
    from qref_ros.core.models import PARAMETERS

    assert set(PARAMETERS) | {'model'} <= set(launching.ARGUMENTS)
    assert launching.node_parameters({'k1': '0.5'}, _installed)['gyro_emulator'][2]['k1'] == 0.5

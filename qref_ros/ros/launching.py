"""
What the pipeline's launch file starts, as plain data (launch/qref_pipeline.launch.py).

``launch`` and ``launch_ros`` are not on PyPI, so the decisions live here, where they can be
tested without them: the launch arguments (the model parameters generated from the model
registry) and, from the given arguments, each node's parameter sources.
"""
from __future__ import annotations

from typing import Callable, Dict, List, Tuple, Union

from qref_ros.core.models import PARAMETERS
from qref_ros.ros import topics

NODES = ('drift_evaluator', 'attitude_integrator', 'gyro_emulator')
"""Node names (= executables), in start order."""

ARGUMENTS: Dict[str, Tuple[str, str]] = {
    'params_file': ('', 'node parameter file (default: share/qref_ros/config/pipeline.yaml)'),
    'config': ('', 'model parameter file (default: share/qref_ros/config/paper_fig3.yaml)'),
    'model': ('', "reference model (default: the model file's)"),
    **{p.name: ('', f'{p.description}, {p.unit or "-"} (default: the model file\'s)')
       for p in PARAMETERS.values()},
    'clock': ('', 'realtime (paced by the wall clock) or fast (as fast as the nodes take)'),
    'dt': ('', 'tact, s'),
    'duration': ('', 'model time to publish, s (0 = until Ctrl-C)'),
    'rate_factor': ('', 'realtime only: model seconds per wall second'),
    'algorithm': ('', 'attitude algorithm of the integrator (e.g. third_order)'),
    'bag': ('', 'bag directory the evaluator records (empty: no recording)'),
    'overwrite': ('false', 'replace an existing bag directory'),
    'linger': ('1.0', 's between the emulator finishing and the shutdown'),
}
"""Launch argument → (default, description); an empty default means the parameter files'."""

Source = Union[str, Dict[str, object]]
"""A parameter file path, or a dict of parameters (as launch_ros.actions.Node takes them)."""


def node_parameters(given: Dict[str, str], installed: Callable[[str], str]
                    ) -> Dict[str, List[Source]]:
    """
    Return each node's parameter sources from the launch arguments (empty = not given).

    ``installed(name)`` is the path of ``share/qref_ros/config/<name>``. Later sources win, as
    in launch_ros: the node file, the model file, then what was given on the command line.
    """
    params_file = given.get('params_file') or installed('pipeline.yaml')
    model_file = given.get('config') or installed('paper_fig3.yaml')
    emulator: Dict[str, object] = {}
    for name in ('dt', 'duration', 'rate_factor', *PARAMETERS):
        if given.get(name):
            emulator[name] = float(given[name])
    if given.get('model'):
        emulator['model'] = given['model']
    clock = given.get('clock', '')
    if clock:
        emulator['clock'] = clock
    if clock == 'fast':
        emulator['flow_control_topic'] = topics.DRIFT_ERROR
    bag = given.get('bag', '')
    # Subscriptions to wait for on imu/data_raw, imu/delta_angle, truth/orientation: the
    # integrator takes delta_angle and truth, the evaluator truth and, when recording, all.
    emulator['start_on'] = 'min_subscribers'
    emulator['min_subscribers'] = [1, 2, 2] if bag else [0, 1, 2]
    integrator: Dict[str, object] = {}
    if given.get('algorithm'):
        integrator['algorithm'] = given['algorithm']
    evaluator: Dict[str, object] = {}
    if bag:
        evaluator['bag'] = bag
        evaluator['overwrite'] = given.get('overwrite', '').lower() in ('true', '1', 'yes')
    return {'drift_evaluator': [params_file, evaluator],
            'attitude_integrator': [params_file, integrator],
            'gyro_emulator': [params_file, model_file, emulator]}

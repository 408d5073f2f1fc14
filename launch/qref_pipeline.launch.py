"""
Launch the qref_ros pipeline: gyro_emulator, attitude_integrator and drift_evaluator.

Examples (after ``colcon build`` and ``source install/setup.bash``)::

    ros2 launch qref_ros qref_pipeline.launch.py
    ros2 launch qref_ros qref_pipeline.launch.py clock:=fast duration:=600 dt:=0.1 bag:=out/fig3
    ros2 launch qref_ros qref_pipeline.launch.py bag:=out/live overwrite:=true
    ros2 launch qref_ros qref_pipeline.launch.py config:=/path/to/model.yaml

The node parameters come from ``config/pipeline.yaml`` (argument ``params_file``) and the
model from a model file (argument ``config``, default paper figure 3); the other arguments,
when given, override both. ``clock:=fast`` paces the emulator by ``drift/error`` (nothing is
lost). When the emulator has published ``duration`` it exits and, after ``linger`` seconds
for the tail to be recorded, the launch shuts down: the evaluator finalises its bag on the
SIGINT. ``qref run`` does the same from the command line and also checks the bag is complete.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler,
                            Shutdown, TimerAction)
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'qref_ros'

ARGUMENTS = {
    'params_file': ('', 'node parameter file (default: share/qref_ros/config/pipeline.yaml)'),
    'config': ('', 'model parameter file (default: share/qref_ros/config/paper_fig3.yaml)'),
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


def _given(context, name: str) -> str:
    return LaunchConfiguration(name).perform(context).strip()


def _installed_config(name: str) -> str:
    return os.path.join(get_package_share_directory(PACKAGE), 'config', name)


def _nodes(context, *args, **kwargs):
    """Build the three nodes from the resolved launch arguments."""
    params_file = _given(context, 'params_file') or _installed_config('pipeline.yaml')
    model_file = _given(context, 'config') or _installed_config('paper_fig3.yaml')
    bag = _given(context, 'bag')

    emulator = {}
    for name in ('dt', 'duration', 'rate_factor'):
        if _given(context, name):
            emulator[name] = float(_given(context, name))
    clock = _given(context, 'clock')
    if clock:
        emulator['clock'] = clock
    if clock == 'fast':
        emulator['flow_control_topic'] = 'drift/error'
    # Subscriptions to wait for on imu/data_raw, imu/delta_angle, truth/orientation: the
    # integrator takes delta_angle and truth, the evaluator truth and, when recording, all.
    emulator['min_subscribers'] = [1, 2, 2] if bag else [0, 1, 2]

    integrator = {}
    if _given(context, 'algorithm'):
        integrator['algorithm'] = _given(context, 'algorithm')
    evaluator = {}
    if bag:
        evaluator['bag'] = bag
        evaluator['overwrite'] = _given(context, 'overwrite').lower() in ('true', '1', 'yes')

    emulator_node = Node(package=PACKAGE, executable='gyro_emulator', name='gyro_emulator',
                         output='screen', parameters=[params_file, model_file, emulator])
    nodes = [
        Node(package=PACKAGE, executable='drift_evaluator', name='drift_evaluator',
             output='screen', parameters=[params_file, evaluator]),
        Node(package=PACKAGE, executable='attitude_integrator', name='attitude_integrator',
             output='screen', parameters=[params_file, integrator]),
        emulator_node,
        RegisterEventHandler(OnProcessExit(
            target_action=emulator_node,
            on_exit=[TimerAction(period=float(_given(context, 'linger')),
                                 actions=[Shutdown(reason='gyro_emulator finished')])])),
    ]
    return nodes


def generate_launch_description() -> LaunchDescription:
    """Return the pipeline's launch description."""
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=description)
          for name, (default, description) in ARGUMENTS.items()),
        OpaqueFunction(function=_nodes),
    ])

"""
Launch the qref_ros pipeline: gyro_emulator, attitude_integrator and drift_evaluator.

Examples (after ``colcon build`` and ``source install/setup.bash``)::

    ros2 launch qref_ros qref_pipeline.launch.py
    ros2 launch qref_ros qref_pipeline.launch.py clock:=fast duration:=600 dt:=0.1 bag:=out/fig3
    ros2 launch qref_ros qref_pipeline.launch.py bag:=out/live overwrite:=true k3:=0.01
    ros2 launch qref_ros qref_pipeline.launch.py config:=/path/to/model.yaml

The node parameters come from ``config/pipeline.yaml`` (argument ``params_file``) and the
model from a model file (argument ``config``, default paper figure 3); the other arguments,
when given, override both (qref_ros.ros.launching decides). ``clock:=fast`` paces the emulator by
``drift/error`` (nothing is lost). When the emulator has published ``duration`` it exits and,
after ``linger`` seconds for the tail to be recorded, the launch shuts down: the evaluator
finalises its bag on the SIGINT. ``qref run`` does the same from the command line and also
checks the bag is complete.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler,
                            Shutdown, TimerAction)
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from qref_ros.ros.launching import ARGUMENTS, node_parameters, NODES

PACKAGE = 'qref_ros'


def _installed_config(name: str) -> str:
    return os.path.join(get_package_share_directory(PACKAGE), 'config', name)


def _nodes(context, *args, **kwargs):
    """Build the three nodes from the resolved launch arguments."""
    given = {name: LaunchConfiguration(name).perform(context).strip() for name in ARGUMENTS}
    parameters = node_parameters(given, _installed_config)
    nodes = {name: Node(package=PACKAGE, executable=name, name=name, output='screen',
                        parameters=parameters[name]) for name in NODES}
    return [*nodes.values(), RegisterEventHandler(OnProcessExit(
        target_action=nodes['gyro_emulator'],
        on_exit=[TimerAction(period=float(given['linger']),
                             actions=[Shutdown(reason='gyro_emulator finished')])]))]


def generate_launch_description() -> LaunchDescription:
    """Return the pipeline's launch description."""
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=description)
          for name, (default, description) in ARGUMENTS.items()),
        OpaqueFunction(function=_nodes),
    ])

"""Setup script of the qref_ros ament_python package."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'qref_ros'

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + PACKAGE_NAME + '/config/imu', glob('config/imu/*.yaml')),
        ('share/' + PACKAGE_NAME + '/launch', glob('launch/*.launch.py')),
    ],
    # What the package imports at run time, unpinned: a ROS install provides most of them
    # through rosdep (package.xml) at its own versions. The ROS packages themselves come from
    # the ROS install; a plain pip user takes them from PyPI with the extra: pip install .[pip]
    install_requires=['numpy', 'numba', 'scipy', 'matplotlib', 'PyYAML', 'mcap', 'zstandard',
                      'lz4', 'allantools', 'dask', 'distributed'],
    extras_require={'pip': ['ros-jazzy-rclpy[fastrtps]', 'ros-jazzy-common-interfaces']},
    zip_safe=True,
    maintainer='qref_ros developers',
    maintainer_email='qref_ros@example.org',
    description='Exact reference rotation models as a synthetic strapdown gyro for ROS 2.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'qref = qref_ros.cli.main:main',
            'gyro_emulator = qref_ros.ros.nodes.gyro_emulator:main',
            'attitude_integrator = qref_ros.ros.nodes.attitude_integrator:main',
            'drift_evaluator = qref_ros.ros.nodes.drift_evaluator:main',
        ],
    },
)

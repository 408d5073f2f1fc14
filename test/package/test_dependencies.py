"""package.xml and requirements.txt agree: every runtime requirement reaches a ROS install."""
from __future__ import annotations

from pathlib import Path
import re
import xml.etree.ElementTree as ElementTree

ROOT = Path(__file__).resolve().parents[2]
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'numba': 'python3-numba', 'PyYAML': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'scipy': 'python3-scipy'}
"""Requirement → its rosdep key (each key checked in ros/rosdistro rosdep/python.yaml)."""
PIP_ONLY = {'mcap', 'zstandard', 'lz4', 'allantools', 'dask', 'distributed'}
"""Runtime requirements without a rosdep key: the README's ROS-install lines pip-install them."""
ROS = {'ros-jazzy-rclpy[fastrtps]': 'rclpy', 'ros-jazzy-common-interfaces': 'sensor_msgs'}
"""The PyPI ROS packages and the package.xml dependency that stands for them."""
BUILD = {'setuptools', 'wheel'}


def _runtime_requirements():
    text = (ROOT / 'requirements.txt').read_text()
    runtime = text.split('# test and benchmark tools')[0]
    return [re.split('==', line)[0] for line in runtime.splitlines()
            if line and not line.startswith('#')]


def _exec_depends():
    tree = ElementTree.parse(ROOT / 'package.xml')
    return {e.text for e in tree.getroot().iter('exec_depend')}


def test_every_runtime_requirement_has_its_rosdep_key_or_is_pip_only():
    depends = _exec_depends()
    for requirement in _runtime_requirements():
        if requirement in BUILD or requirement in ROS:
            assert requirement in BUILD or ROS[requirement] in depends, requirement
            continue
        assert requirement in ROSDEP_KEYS or requirement in PIP_ONLY, \
            f'{requirement}: add its rosdep key to package.xml, or list it as pip-only'
        if requirement in ROSDEP_KEYS:
            assert ROSDEP_KEYS[requirement] in depends, requirement


def test_package_xml_has_no_python_key_requirements_txt_lacks():
    python_keys = {d for d in _exec_depends() if d.startswith('python3-')}
    assert python_keys == set(ROSDEP_KEYS.values())


def test_the_readme_pip_installs_the_pip_only_packages():
    readme = (ROOT / 'README.md').read_text()
    line = next(line for line in readme.splitlines() if 'pip install' in line
                and 'mcap' in line)
    assert all(name in line for name in PIP_ONLY), line


def test_the_venv_runs_the_readme_commands():
    """`make venv` puts qref and the node scripts on the venv's PATH and the share files in it."""
    import subprocess
    import sys

    bin_dir = Path(sys.executable).parent
    for name in ('qref', 'gyro_emulator', 'attitude_integrator', 'drift_evaluator'):
        assert (bin_dir / name).is_file(), f'{name} is not on the venv PATH ({bin_dir})'
    share = Path(sys.prefix) / 'share' / 'qref_ros'
    assert (share / 'config' / 'paper_fig3.yaml').is_file()
    assert (share / 'launch' / 'qref_pipeline.launch.py').is_file()
    assert (share / 'package.xml').is_file()
    run = subprocess.run([str(bin_dir / 'qref'), 'eval', '--config', 'paper_fig3', '--dt', '1',
                          '--duration', '100', '--json', '--quiet'], capture_output=True,
                         text=True, cwd='/', timeout=60)
    assert run.returncode == 0, run.stderr
    assert '"k3": 0.005' in run.stdout
    bad = subprocess.run([str(bin_dir / 'gyro_emulator'), '--ros-args', '-p', 'dt:=-1.0'],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and 'dt = -1.0 is not allowed' in bad.stderr

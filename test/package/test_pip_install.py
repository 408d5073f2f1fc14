"""``pip install .[pip]`` into a fresh venv gives a package that runs: commands, nodes, bags."""
from __future__ import annotations

import ast
import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
WHEELS = Path(sys.prefix) / 'wheels'
"""Where ``make venv`` keeps every pinned package as a wheel (no network needed here)."""
ROS = {'ros-jazzy-rclpy', 'ros-jazzy-common-interfaces'}
BUILD = {'setuptools', 'wheel'}


def _setup_keywords() -> dict:
    tree = ast.parse((ROOT / 'setup.py').read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', '') == 'setup')
    return {k.arg: ast.literal_eval(k.value) for k in call.keywords
            if k.arg in ('install_requires', 'extras_require')}


def _runtime_requirements() -> set:
    text = (ROOT / 'requirements.txt').read_text().split('# test and benchmark tools')[0]
    return {re.split(r'[=\[]', line)[0] for line in text.splitlines()
            if line and not line.startswith('#')}


def test_setup_requires_every_runtime_requirement_and_the_ros_wheels_as_an_extra():
    keywords = _setup_keywords()
    assert set(keywords['install_requires']) == _runtime_requirements() - ROS - BUILD
    assert {re.split(r'\[', r)[0] for r in keywords['extras_require']['pip']} == ROS


@pytest.mark.ros
def test_a_pip_install_into_a_fresh_venv_runs_the_commands_and_the_pipeline(tmp_path):
    assert WHEELS.is_dir(), f'{WHEELS} is missing: `make venv` builds it'
    venv = tmp_path / 'venv'
    subprocess.run([sys._base_executable, '-m', 'venv', str(venv)], check=True)
    install = subprocess.run(
        [str(venv / 'bin' / 'pip'), 'install', '-q', '--no-index', '--find-links', str(WHEELS),
         f'{ROOT}[pip]', '-c', str(ROOT / 'constraints.txt')],
        capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    work = tmp_path / 'work'  # not the checkout: the installed files must be enough
    work.mkdir()

    def qref(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(venv / 'bin' / 'qref'), *args], cwd=work, env=env,
                              capture_output=True, text=True, timeout=300)

    where = subprocess.run([str(venv / 'bin' / 'python'), '-c',
                            'import qref_ros; print(qref_ros.__file__)'], cwd=work, env=env,
                           capture_output=True, text=True, check=True)
    assert where.stdout.startswith(str(venv)), where.stdout
    evaluated = qref('eval', '--config', 'paper_fig3', '--dt', '1', '--duration', '100',
                     '--json', '--quiet')
    assert evaluated.returncode == 0 and '"k3": 0.005' in evaluated.stdout, evaluated.stderr
    table = qref('table', '--duration', '200')
    assert table.returncode == 0 and table.stdout.count('harmonic') >= 2, table.stderr
    preset = qref('eval', '--imu', 'adis16448', '--seed', '1', '--dt', '1', '--duration', '100',
                  '--quiet')
    assert preset.returncode == 0, preset.stderr
    run = qref('run', '--dt', '0.01', '--duration', '1', '--bag', str(work / 'bag'), '--quiet')
    assert run.returncode == 0, run.stdout + run.stderr
    assert '/drift/error             100' in run.stdout
    refused = subprocess.run([str(venv / 'bin' / 'gyro_emulator'), '--ros-args', '-p',
                              'dt:=-1.0'], cwd=work, env=env, capture_output=True, text=True,
                             timeout=60)
    assert refused.returncode == 2 and 'dt = -1.0 is not allowed' in refused.stderr

"""
``colcon build`` of this package in a temporary workspace, as a ROS user builds it.

The package's files (what git tracks, plus new files not ignored) are copied into
``<ws>/src/qref_ros``; colcon runs from the virtual environment (PATH first, so its python
builds and runs the package; no --symlink-install, which setuptools >= 80 breaks). Then the
install tree must hold what ``ros2 run`` / ``ros2 launch`` look for, and installed
executables must run from it with ``source install/setup.bash``.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
EXECUTABLES = ('gyro_emulator', 'attitude_integrator', 'drift_evaluator', 'qref')


def _package_files():
    try:
        out = subprocess.run(['git', 'ls-files', '--cached', '--others', '--exclude-standard',
                              '-z'], cwd=ROOT, capture_output=True, check=True, timeout=60)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip('not a git checkout: the package file list comes from git')
    return [name for name in out.stdout.decode().split('\0')
            if name and (ROOT / name).is_file()]


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    if not (BIN / 'colcon').exists():
        pytest.skip('colcon is not installed in this environment')
    ws = tmp_path_factory.mktemp('colcon_ws')
    for name in _package_files():
        target = ws / 'src' / 'qref_ros' / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target)
    env = dict(os.environ, PATH=f'{BIN}{os.pathsep}{os.environ.get("PATH", "")}')
    build = subprocess.run([str(BIN / 'colcon'), 'build', '--event-handlers', 'console_direct-'],
                           cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    return ws


def _installed(ws: Path, command: str) -> subprocess.CompletedProcess:
    """Run ``command`` in bash after sourcing the workspace, from a neutral directory."""
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['PATH'] = f'{BIN}{os.pathsep}{env.get("PATH", "")}'
    script = f'source {ws}/install/setup.bash && {command}'
    return subprocess.run(['bash', '-c', script], cwd=ws.parent, env=env, capture_output=True,
                          text=True, timeout=120)


def test_install_tree(workspace):
    install = workspace / 'install'
    prefix = install / 'qref_ros'
    for name in EXECUTABLES:
        exe = prefix / 'lib' / 'qref_ros' / name
        assert exe.is_file() and os.access(exe, os.X_OK), name
        assert exe.read_text().startswith(f'#!{BIN}/python'), name
    share = prefix / 'share'
    assert (share / 'qref_ros' / 'package.xml').read_text() == (ROOT / 'package.xml').read_text()
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'qref_ros').is_file()
    configs = {p.name for p in (share / 'qref_ros' / 'config').glob('*.yaml')}
    assert configs == {p.name for p in (ROOT / 'config').glob('*.yaml')}
    assert {'pipeline.yaml', 'paper_fig3.yaml'} <= configs
    launches = {p.name for p in (share / 'qref_ros' / 'launch').glob('*.py')}
    assert launches == {'qref_pipeline.launch.py'}
    assert (install / 'setup.bash').is_file()


def test_installed_package_is_the_one_imported(workspace):
    out = _installed(workspace, 'python -c "import qref_ros; print(qref_ros.__file__)"')
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()).is_relative_to(workspace / 'install' / 'qref_ros')


def test_installed_qref_eval_runs(workspace):
    config = workspace / 'install' / 'qref_ros' / 'share' / 'qref_ros' / 'config' / \
        'paper_fig3.yaml'
    out = _installed(workspace, f'{workspace}/install/qref_ros/lib/qref_ros/qref eval '
                                f'--config {config} --dt 0.1 --duration 10 --json')
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert (result['model'], result['algorithm'], result['steps']) == (
        'precession', 'third_order', 100)
    assert result['params'] == {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}


def test_installed_node_refuses_a_bad_parameter(workspace):
    out = _installed(workspace, f'{workspace}/install/qref_ros/lib/qref_ros/gyro_emulator '
                                '--ros-args -p dt:=0.0')
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.strip().startswith('gyro_emulator: error: dt = 0.0 is not allowed')

"""
qref run's process layout (docs/architecture.md, "DDS").

The integrator and the evaluator composed, polled readers, and the Fast DDS profile every
node process uses.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
from typing import Tuple

import pytest
from qref_ros.config import find_config
from qref_ros.ros.nodes.common import DDS_PROFILE_VARIABLES
from qref_ros.runs.pipeline import sensor_readers
from support.bags import bag_counts
from support.domains import node_env
from support.nodes import NodeProcess
import yaml

PROFILE = find_config('fastdds.xml').resolve()
SHOW_PROFILE = ('import os; from qref_ros.ros.nodes.common import use_dds_profile; '
                'use_dds_profile(); print(os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"), '
                'os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE"))')
PUBLISH = ('import rclpy; from std_msgs.msg import String; rclpy.init(); '
           'n = rclpy.create_node("profile_check"); n.create_publisher(String, "x", 10); '
           'n.destroy_node(); rclpy.shutdown()')


def _without_profiles(**extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in DDS_PROFILE_VARIABLES}
    env.update(extra)
    return env


def test_nodes_use_the_package_profile_unless_the_user_names_one(tmp_path):
    ours = subprocess.run([sys.executable, '-c', SHOW_PROFILE], env=_without_profiles(),
                          capture_output=True, text=True, check=True).stdout.split()
    assert ours == [str(PROFILE), str(PROFILE)]
    theirs = tmp_path / 'theirs.xml'
    user = subprocess.run([sys.executable, '-c', SHOW_PROFILE],
                          env=_without_profiles(FASTDDS_DEFAULT_PROFILES_FILE=str(theirs)),
                          capture_output=True, text=True, check=True).stdout.split()
    assert user == ['None', str(theirs)]


def test_fast_dds_accepts_the_profile(tmp_path, domain):
    def log(profile: Path) -> str:
        env = node_env(domain, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
        done = subprocess.run([sys.executable, '-c', PUBLISH], env=env, capture_output=True,
                              text=True, timeout=60)
        return done.stdout + done.stderr  # Fast DDS logs its errors to stdout

    assert 'XML' not in log(PROFILE)
    # The check can fail: Fast DDS reports a profile it cannot parse.
    broken = tmp_path / 'broken.xml'
    broken.write_text(PROFILE.read_text().replace('</profiles>', ''))
    assert 'XML' in log(broken)


def _emulator_transports(domain: int, logs: Path, scope: str,
                         **extra: str) -> Tuple[set, set]:
    """Thread names and UDP addresses of a standalone emulator waiting for subscribers."""
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': scope, 'FASTDDS_BUILTIN_TRANSPORTS': None,
           'FASTRTPS_DEFAULT_PROFILES_FILE': None, 'FASTDDS_DEFAULT_PROFILES_FILE': None,
           **extra}
    emulator = NodeProcess('gyro_emulator', None, domain, logs, env=env)
    try:
        emulator.wait_for_output('waiting for a subscriber')  # the participant exists
        task = Path(f'/proc/{emulator.pid}/task')
        threads = {(t / 'comm').read_text().strip() for t in task.iterdir()}
        inodes = {os.readlink(f'/proc/{emulator.pid}/fd/{fd}')[len('socket:['):-1]
                  for fd in os.listdir(f'/proc/{emulator.pid}/fd')
                  if os.readlink(f'/proc/{emulator.pid}/fd/{fd}').startswith('socket:[')}
        addresses = set()
        for row in Path('/proc/net/udp').read_text().splitlines()[1:]:
            fields = row.split()
            if fields[9] in inodes:
                ip = bytes.fromhex(fields[1].split(':')[0])[::-1]
                addresses.add('.'.join(str(b) for b in ip))
        return threads, addresses
    finally:
        emulator.stop(signal.SIGINT, timeout=30)


@pytest.mark.parametrize('scope', ['OFF', 'LOCALHOST', 'SUBNET'])
def test_the_nodes_talk_udp_only_unless_the_user_chose_transports(scope, domain, tmp_path):
    """
    No shared-memory transport in our nodes: its port health check can sleep 333 ms.

    At LOCALHOST rmw_fastrtps adds shared memory whatever the transports say, so the node
    takes config/fastdds_localhost.xml instead: UDP bound to 127.0.0.1 only.
    """
    ours, addresses = _emulator_transports(domain, tmp_path, scope)
    assert any(name.startswith('dds.udp') for name in ours), ours
    assert not any(name.startswith('dds.shm') for name in ours), ours
    if scope == 'LOCALHOST':
        assert addresses == {'127.0.0.1'}, addresses
    theirs, _ = _emulator_transports(domain, tmp_path, scope,
                                     FASTDDS_BUILTIN_TRANSPORTS='DEFAULT')
    assert any(name.startswith('dds.shm') for name in theirs), theirs


def test_composed_consumers_record_what_arrived_before_sigint(tmp_path, domain):
    """Polled every 30 s: only the drain at close can have taken the 40 tacts."""
    bag = tmp_path / 'bag'
    params = tmp_path / 'consumers.yaml'
    params.write_text(yaml.safe_dump({
        'drift_evaluator': {'ros__parameters': {'bag': str(bag), 'poll_period': 30.0}},
        'attitude_integrator': {'ros__parameters': {'poll_period': 30.0}}}))
    consumers = NodeProcess('consumers', {}, domain, tmp_path,
                            ros_args=['--params-file', str(params)])
    emulator = NodeProcess('gyro_emulator', {
        'clock': 'fast', 'dt': 0.01, 'duration': 0.4, 'start_on': 'min_subscribers',
        'min_subscribers': sensor_readers(composed=True)}, domain, tmp_path)
    try:
        assert emulator.wait(60.0) == 0, emulator.output()
        consumers.signal(signal.SIGINT)
        assert consumers.wait(30.0) == 0, consumers.output()
    finally:
        emulator.stop()
        consumers.stop()
    counts = bag_counts(bag)
    assert counts['/imu/data_raw'] == 40 and counts['/truth/orientation'] == 41
    # The integrator's last estimates, published in its close drain, reached the evaluator.
    assert counts['/attitude/orientation'] == 40 and counts['/drift/error'] == 40
    assert 'attitude_integrator: 40 updates' in consumers.output()


def test_recorder_idle_starts_a_node_and_all_its_threads_at_sched_idle(
        tmp_path, monkeypatch, domain):
    from qref_ros.runs.processes import start_node

    for name, value in node_env(domain).items():
        monkeypatch.setenv(name, value)
    procs = {idle: start_node('gyro_emulator', {'start_on': 'subscriber'},
                              tmp_path / f'{idle}.log', idle=idle) for idle in (False, True)}
    try:
        for idle, proc in procs.items():
            tasks = Path(f'/proc/{proc.pid}/task')
            while len(list(tasks.iterdir())) < 4 and proc.poll() is None:  # DDS threads
                subprocess.run(['sleep', '0.05'])
            assert proc.poll() is None, (tmp_path / f'{idle}.log').read_text()
            policies = {os.sched_getscheduler(int(t.name)) for t in tasks.iterdir()}
            assert policies == {os.SCHED_IDLE if idle else os.SCHED_OTHER}
    finally:
        for proc in procs.values():
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)

"""``qref run --timing``: the pipeline on a faulty sensor completes, its bag has what was sent."""
from __future__ import annotations

import json
import subprocess

import pytest
from qref_ros.bag import read_bag_info
from support import PYTHON
from support.domains import node_env

pytestmark = pytest.mark.ros


def test_qref_run_with_timing_faults_records_what_the_sensor_sent(domain, tmp_path):
    """In fast mode, paced by drift/error: every estimate judged, every sample recorded."""
    faults = tmp_path / 'faults.yaml'
    faults.write_text('seed: 2\ntiming:\n  drop_probability: 0.05\n  burst_size: 2\n'
                      '  delay: 0.02\n  clock_offset: 0.5\n')
    run = subprocess.run([PYTHON, '-m', 'qref_ros', 'run', '--dt', '0.01', '--duration', '3',
                          '--timing', str(faults), '--bag', str(tmp_path / 'bag'), '--quiet'],
                         env=node_env(domain), capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    counts = {name: t.message_count for name, t in read_bag_info(tmp_path / 'bag').topics.items()}
    sent = json.loads((tmp_path / 'bag_logs' / 'gyro_emulator.json').read_text())['timing']
    assert sent['dropped_samples'] > 0 and counts['/truth/orientation'] == 301
    for topic in ('/imu/data_raw', '/imu/delta_angle', '/imu/time_reference'):
        assert counts[topic] == sent['samples_sent'] == 300 - sent['dropped_samples']
    assert counts['/drift/error'] == counts['/attitude/orientation'] > 0

"""``qref run --timing``: the pipeline on a faulty sensor completes, its bag has what was sent."""
from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys

import pytest
from qref_ros.bag import read_bag_info

pytestmark = pytest.mark.ros
_DOMAINS = itertools.count()


def test_qref_run_with_timing_faults_records_what_the_sensor_sent(tmp_path):
    """In fast mode, paced by drift/error: every estimate judged, every sample recorded."""
    faults = tmp_path / 'faults.yaml'
    faults.write_text('seed: 2\ntiming:\n  drop_probability: 0.05\n  burst_size: 2\n'
                      '  delay: 0.02\n  clock_offset: 0.5\n')
    domain = 150 + (os.getpid() * 29 + next(_DOMAINS) * 3) % 80
    run = subprocess.run([sys.executable, '-m', 'qref_ros', 'run', '--dt', '0.01', '--duration',
                          '3', '--timing', str(faults), '--bag', str(tmp_path / 'bag'),
                          '--quiet'], env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    counts = {name: t.message_count for name, t in read_bag_info(tmp_path / 'bag').topics.items()}
    sent = json.loads((tmp_path / 'bag_logs' / 'gyro_emulator.json').read_text())['timing']
    assert sent['dropped_samples'] > 0 and counts['/truth/orientation'] == 301
    for topic in ('/imu/data_raw', '/imu/delta_angle', '/imu/time_reference'):
        assert counts[topic] == sent['samples_sent'] == 300 - sent['dropped_samples']
    assert counts['/drift/error'] == counts['/attitude/orientation'] > 0

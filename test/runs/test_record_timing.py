"""
``qref record --timing``: a bag of what a faulty sensor sent, reproduced bit for bit.

Read back with the ``mcap`` library: each sample logged at its sensor stamp and published at
its release, the time references beside them, the truth per tact; ``--reproduce`` writes every
message again with the same bytes and times, from the run description alone.
"""
from __future__ import annotations

from pathlib import Path
import subprocess
import sys
from typing import Dict, List, Tuple

from mcap.reader import make_reader
from qref_ros.bag.description import bag_description
from qref_ros.stream import cdr, stamping


def _record(*argv: str) -> None:
    run = subprocess.run([sys.executable, '-m', 'qref_ros', 'record', '--quiet', *argv],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr


def _messages(bag: Path) -> Dict[str, List[Tuple[int, int, bytes]]]:
    (file,) = bag.glob('*.mcap')
    out: Dict[str, List[Tuple[int, int, bytes]]] = {}
    with open(file, 'rb') as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            row = (message.log_time, message.publish_time, bytes(message.data))
            out.setdefault(channel.topic, []).append(row)
    return out


def test_a_bag_with_timing_faults_holds_what_was_sent_and_reproduces_bit_for_bit(tmp_path):
    faults = tmp_path / 'faults.yaml'
    faults.write_text('seed: 6\ntiming:\n  stamp_jitter: 3.0e-4\n  drop_probability: 0.05\n'
                      '  duplicate_probability: 0.05\n  burst_size: 3\n  delay: 0.002\n'
                      '  clock_offset: 0.7\n')
    _record('--dt', '0.001', '--duration', '2', '--timing', str(faults), '--start-time',
            '1700000000', '--bag', str(tmp_path / 'src'))
    description = bag_description(tmp_path / 'src')
    assert description.timing['seed'] == 6 and description.timing['burst_size'] == 3
    src = _messages(tmp_path / 'src')
    start = 1_700_000_000_000_000_000
    assert [log for log, _, _ in src['/truth/orientation']] == [
        start + n * 1_000_000 for n in range(2001)]
    samples = src['/imu/delta_angle']
    assert 1800 < len(samples) == len(src['/imu/data_raw']) == len(src['/imu/time_reference'])
    # the delta velocity is the same samples: sent, dropped, repeated and stamped alike
    assert [(log, publish, cdr.header_stamp_ns(data)) for log, publish, data in
            src['/imu/delta_velocity']] == [(log, publish, cdr.header_stamp_ns(data))
                                            for log, publish, data in samples]
    for (log, publish, data), (_, _, reference) in zip(samples, src['/imu/time_reference']):
        stamp = cdr.header_stamp_ns(data)
        stamps, instants = stamping.decode_time_reference([reference])
        assert log == stamp == stamps[0]  # logged at its sensor stamp
        assert publish == instants[0] + 2_000_000  # published at its read-out + the delay
    _record('--reproduce', str(tmp_path / 'src'), '--bag', str(tmp_path / 'again'))
    again = _messages(tmp_path / 'again')
    for topic in ('/imu/data_raw', '/imu/delta_angle', '/imu/delta_velocity',
                  '/imu/time_reference', '/truth/orientation'):
        assert again[topic] == src[topic], topic


def test_an_error_file_with_a_timing_section_gives_both_models(tmp_path):
    """``--imu FILE``: its sensor sections are the error model, its timing: the faults."""
    sensor = tmp_path / 'sensor.yaml'
    sensor.write_text('seed: 4\ngyroscope:\n  noise_density: 1.0e-4\n'
                      'timing:\n  drop_probability: 0.1\n  clock_offset: 0.5\n')
    _record('--dt', '0.01', '--duration', '1', '--imu', str(sensor), '--bag',
            str(tmp_path / 'bag'))
    description = bag_description(tmp_path / 'bag')
    assert description.imu_errors['gyroscope']['noise_density'] == 1e-4
    assert description.imu_errors['seed'] == description.timing['seed'] == 4
    assert description.timing['drop_probability'] == 0.1
    sent = _messages(tmp_path / 'bag')['/imu/delta_angle']
    assert 0 < len(sent) < 100  # some of the 100 tacts dropped
    assert all(cdr.header_stamp_ns(data) - description.start_ns
               >= 500_000_000 for _, _, data in sent)  # the sensor clock half a second ahead

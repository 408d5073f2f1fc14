"""
A standalone gyro_emulator with timing faults, as an outside rclpy subscriber sees it.

Each arriving increment is identified by its value among the exact increments of the run
(core.tacts.GyroStream, bit for bit), so its true tact is known without trusting its stamp;
the stamps, arrivals and counts are then checked against the faults' definitions. The seeds
fix the draws, so every figure here is the same from run to run.

Durations: 5000 tacts with 1 % drops give the share of missing tacts a standard error of
0.14 %, so the 0.6–1.4 % band is 2.8 standard errors each side, and the jitter's σ is
estimated to 1 % against the 25 % allowed. 1000 tacts with 2 % duplicates: a standard error
of 0.44 %, the 1–3 % band 2.3 of them.
"""
from __future__ import annotations

from fractions import Fraction
import json
from pathlib import Path
from typing import Dict, List, Tuple

from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import Imu, TimeReference
from std_msgs.msg import String
from support.nodes import NodeProcess
from support.probe import Probe

pytestmark = pytest.mark.ros

FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
DT_NS = 1_000_000


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _listen(params: Dict[str, object], domain: int, tmp_path: Path, timeout_s: float = 40.0
            ) -> Tuple[Dict[str, List[tuple]], dict, dict]:
    """
    Start the emulator, subscribe before tact 0, take everything it sends.

    Return what came, the run description and the emulator's closing report.
    """
    report = tmp_path / 'emulator.json'
    got: Dict[str, List[tuple]] = {'imu': [], 'delta': [], 'reference': [], 'truth': [],
                                   'description': []}
    with Probe(domain, name='outside_stack', watch=False) as probe:
        qos = QoSProfile(depth=20000)
        for key, kind, topic in (('imu', Imu, 'imu/data_raw'),
                                 ('delta', Vector3Stamped, 'imu/delta_angle'),
                                 ('reference', TimeReference, 'imu/time_reference'),
                                 ('truth', QuaternionStamped, 'truth/orientation')):
            probe.node.create_subscription(kind, topic, lambda m, i, k=key: got[k].append(
                (m, i['received_timestamp'])), qos)
        probe.node.create_subscription(
            String, 'emulator/description', lambda m: got['description'].append(m.data),
            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        emulator = NodeProcess('gyro_emulator', {'dt': 0.001, 'report_file': str(report),
                                                 **params}, domain, tmp_path)
        try:
            probe.wait_for(lambda: emulator.poll() is not None, timeout_s,
                           'the emulator to finish')
            assert emulator.poll() == 0, 'the emulator did not finish cleanly:\n' \
                + emulator.output()
            sent = json.loads(report.read_text())['timing']['samples_sent']
            probe.wait_for(lambda: len(got['delta']) >= sent, 10.0, f'{sent} samples')
        finally:
            emulator.stop()
    return got, json.loads(got['description'][-1]), json.loads(report.read_text())


def _exact_tacts(got: Dict[str, List[tuple]], start_ns: int, steps: int) -> np.ndarray:
    """Identify each arriving increment by its value among the exact ones; check imu alike."""
    stream = GyroStream(make_model('precession', **FIG3), 0.001, start_ns, steps * 0.001)
    exact = stream.batch(1, steps)
    index = {tuple(v): n for n, v in zip(exact.index.tolist(), exact.increment.tolist())}
    assert len(index) == steps
    tacts = []
    for (delta, _), (imu, _) in zip(got['delta'], got['imu']):
        value = (delta.vector.x, delta.vector.y, delta.vector.z)
        assert value in index, 'an increment that is not the exact one of any tact'
        n = index[value]
        tacts.append(n)
        rate = (imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z)
        assert rate == tuple(exact.rate[n - 1]) and _ns(imu.header.stamp) == _ns(
            delta.header.stamp), 'imu/data_raw is not the same exact sample'
    assert len(got['imu']) == len(got['delta'])
    return np.array(tacts)


def test_stamp_jitter_and_drops_seen_by_an_outside_subscriber(domain, tmp_path):
    got, description, report = _listen({'duration': 5.0, 'timing.stamp_jitter': 2e-4,
                                        'timing.drop_probability': 0.01, 'seed': 5}, domain,
                                       tmp_path)
    start = description['start_ns']
    assert description['timing']['seed'] == 5 and description['imu_errors'] is None
    tacts = _exact_tacts(got, start, 5000)
    assert np.all(np.diff(tacts) > 0), 'a sample out of order or twice'
    missing = 1.0 - tacts.size / 5000
    assert 0.006 <= missing <= 0.014, missing
    stamps = np.array([_ns(m.header.stamp) for m, _ in got['delta']])
    scatter = stamps - (start + tacts * DT_NS)
    assert 150e3 <= scatter.std() <= 250e3, scatter.std()
    assert abs(scatter.mean()) < 20e3
    late = int(np.count_nonzero(stamps[1:] < np.maximum.accumulate(stamps)[:-1]))
    assert report['timing'] == {'samples_sent': tacts.size, 'dropped_samples': 5000 - tacts.size,
                                'duplicated_samples': 0, 'late_samples': late}
    print(f'missing {100 * missing:.2f} % of tacts, stamp scatter σ {scatter.std() / 1e3:.1f} '
          f'µs, {late} stamped before an earlier sample')


def test_bursts_duplicates_delay_and_the_clock_seen_by_an_outside_subscriber(domain, tmp_path):
    offset_s, drift_ppm, jump_at_s, jump_s, delay_s = 2.5, 150.0, 0.5, -0.2, 0.03
    got, description, report = _listen({
        'duration': 1.0, 'seed': 8, 'timing.burst_size': 4, 'timing.duplicate_probability': 0.02,
        'timing.delay': delay_s, 'timing.clock_offset': offset_s,
        'timing.clock_drift': drift_ppm, 'timing.clock_jump_at': jump_at_s,
        'timing.clock_jump': jump_s}, domain, tmp_path)
    start = description['start_ns']
    tacts = _exact_tacts(got, start, 1000)
    assert np.all(np.diff(tacts) >= 0) and set(tacts.tolist()) == set(range(1, 1001))
    twice = np.flatnonzero(np.diff(tacts) == 0)
    assert all(got['delta'][i][0] == got['delta'][i + 1][0] for i in twice)
    assert len(twice) == report['timing']['duplicated_samples']
    assert 0.01 <= len(twice) / 1000 <= 0.03, len(twice)
    read = -(-tacts // 4) * 4  # each sample is read out with its burst of 4
    stamps = np.array([_ns(m.header.stamp) for m, _ in got['delta']])
    for n, r, stamp in zip(tacts.tolist(), read.tolist(), stamps.tolist()):
        elapsed = r * DT_NS
        clock = (elapsed + round(Fraction(offset_s) * 10 ** 9)
                 + round(Fraction(drift_ppm) * elapsed / 10 ** 6)
                 + (round(Fraction(jump_s) * 10 ** 9) if elapsed >= jump_at_s * 1e9 else 0))
        assert stamp == start + clock, n
    assert len(set(stamps.tolist())) == 250, 'a burst of 4 not stamped alike'
    # The delay, against what goes out at the same instant: a burst read at tact r is due
    # with the truth of tact r + 30 (t_r + 30 ms, the truth on time), published right after
    # the burst in the same event, so the truth arrives just after the burst's last sample
    # whatever the load, which delays both alike; a delay 1 ms off puts a tact between them.
    arrivals = np.array([a for _, a in got['delta']])
    after_read_ms = (arrivals - (start + read * DT_NS)) * 1e-6
    assert after_read_ms.min() >= delay_s * 1e3, 'a sample went out before its delay'
    steps = round(delay_s * 1e3)
    truth_arrival = {(_ns(m.header.stamp) - start) // DT_NS: a for m, a in got['truth']}
    bursts = [after_read_ms[read == r] for r in range(4, 1001, 4)]
    beside_ms = [(truth_arrival[r + steps] - arrivals[read == r].max()) * 1e-6
                 for r in range(4, 1001 - steps, 4)]
    assert abs(np.median(beside_ms)) < 0.5, np.median(beside_ms)
    spread_ms = [np.ptp(burst) for burst in bursts]
    assert np.median(spread_ms) < 1.0, 'a burst is not released together (bursts are 4 ms apart)'
    pairs = {(_ns(m.header.stamp), _ns(m.time_ref)) for m, _ in got['reference']}
    assert pairs == set(zip(stamps.tolist(), (start + read * DT_NS).tolist()))
    late = int(np.count_nonzero(stamps[1:] < np.maximum.accumulate(stamps)[:-1]))
    assert late == report['timing']['late_samples'] and late >= 190
    print(f'{len(twice)} duplicates, the truth due with a burst arrives {np.median(beside_ms):.3f}'
          f' ms (p50) after it, burst spread p50 {np.median(spread_ms):.3f} ms, {late} late')

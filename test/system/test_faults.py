"""
Faults survived: SIGKILL of the recorder, SIGINT/SIGTERM anywhere, a restarted emulator.

Every node is a real process on a ROS domain of the test's own; a probe node watches the
status topics, so each step waits for a condition (counts recorded, a node matched), not for
a guessed time. Disk-full and stale shared memory are in test_faults_system.py.
"""
from __future__ import annotations

import signal

import numpy as np
import pytest
from qref_ros.bag import iter_messages, read_bag_info
from qref_ros.stream.cdr import decode_trailing
from rosbags.rosbag2 import Reader
from support import FIG3
from support.bags import bag_counts, bag_stamps
from support.nodes import published, qref_process, run_qref, short_lease

pytestmark = pytest.mark.ros

DT = 0.005
DT_NS = 5_000_000
TOPICS = ('/imu/data_raw', '/imu/delta_angle', '/truth/orientation', '/attitude/orientation',
          '/imu/data', '/drift/error')


def _emulator(**extra):
    return {**FIG3, 'clock': 'realtime', 'dt': DT, 'duration': 0.0,
            'start_on': 'min_subscribers', 'min_subscribers': [1, 2, 3],
            **extra}


def _expected(increments: int, truths: int):
    return {t: (truths if t == '/truth/orientation' else increments) for t in TOPICS}


def _start_consumers(probe, start, bag, env=None, **evaluator):
    ev = start('drift_evaluator', {'bag': str(bag), **evaluator}, env=env)
    it = start('attitude_integrator', {})
    probe.wait_for(lambda: probe.number('drift_evaluator', 'publishers attitude/orientation')
                   >= 1 and probe.number('drift_evaluator', 'publishers imu/data') >= 1,
                   what='evaluator matched to the integrator', nodes=[ev, it])
    return ev, it


def _no_traceback(*nodes):
    for node in nodes:
        assert 'Traceback' not in node.output(), node.output()


@pytest.mark.parametrize('flush_period', [0.5])
def test_sigkill_of_the_recorder_costs_at_most_the_flush_period(graph, tmp_path, flush_period):
    domain, probe, start = graph
    bag = tmp_path / 'bag'
    # Killed, it leaves the others' graph when its (short) DDS lease ends, not 20 s later.
    ev, it = _start_consumers(probe, start, bag, env=short_lease(tmp_path),
                              flush_period=flush_period)
    emu = start('gyro_emulator', _emulator())
    probe.wait_for(lambda: probe.recorded('/truth/orientation') >= 3.0 / DT, timeout=60,
                   what='3 s recorded', nodes=[ev, it, emu])
    ev.signal(signal.SIGKILL)
    assert ev.wait() == -signal.SIGKILL
    probe.spin_for(0.05)  # what was in flight when the recorder died has reached the probe
    last_seen_ns = max(probe.truth_stamps)

    repair = run_qref(['bag-repair', str(bag)], domain)
    assert repair.returncode == 0, repair.stderr
    assert 'recovered' in repair.stdout and 'Traceback' not in repair.stderr
    info = run_qref(['bag-info', str(bag)], domain)
    assert info.returncode == 0 and '(complete)' in info.stdout, info.stdout + info.stderr

    counts = bag_counts(bag)
    with Reader(bag) as reader:  # an independent reader opens the repaired bag
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        assert reader.message_count == sum(counts.values())
    truth = bag_stamps(bag, '/truth/orientation')
    start_ns = truth[0]
    # What was kept is every tact from tact 0 on, without a hole.
    assert truth == [start_ns + n * DT_NS for n in range(len(truth))]
    delta = bag_stamps(bag, '/imu/delta_angle')
    assert delta == [start_ns + n * DT_NS for n in range(1, len(delta) + 1)]
    lost_s = (last_seen_ns - truth[-1]) * 1e-9
    print(f'SIGKILL with flush_period {flush_period} s lost the last {lost_s:.3f} s of data '
          f'({len(truth)} truths kept)')
    assert 0.0 <= lost_s <= flush_period + 0.25
    for node in (emu, it):
        node.signal(signal.SIGINT)
        assert node.wait() == 0
    _no_traceback(emu, it)


@pytest.mark.parametrize('signals', [
    (signal.SIGINT, signal.SIGTERM, signal.SIGINT),
    (signal.SIGTERM, signal.SIGINT, signal.SIGTERM)], ids=['int-term-int', 'term-int-term'])
def test_sigint_and_sigterm_to_each_node_give_exit_0_and_a_complete_bag(graph, tmp_path,
                                                                        signals):
    domain, probe, start = graph
    to_emulator, to_integrator, to_evaluator = signals
    bag = tmp_path / 'bag'
    ev, it = _start_consumers(probe, start, bag)
    emu = start('gyro_emulator', _emulator())
    probe.wait_for(lambda: probe.recorded('/drift/error') >= 200, timeout=60,
                   what='200 tacts recorded', nodes=[ev, it, emu])
    emu.signal(to_emulator)
    assert emu.wait() == 0
    counts = published(emu.output())
    assert counts is not None and counts[0] >= 200, emu.output()
    expected = _expected(*counts)
    # "Published counts": the emulator's own tally; the recorder is stopped once it has them.
    probe.wait_for(lambda: all(probe.recorded(t) >= n for t, n in expected.items()),
                   timeout=30, what=f'{expected} recorded', nodes=[ev, it])
    it.signal(to_integrator)
    assert it.wait() == 0
    ev.signal(to_evaluator)
    assert ev.wait() == 0
    _no_traceback(emu, it, ev)
    info = read_bag_info(bag)
    assert info.complete and not info.problems
    in_bag = bag_counts(bag)
    assert {t: in_bag.get(t, 0) for t in TOPICS} == expected
    assert {t: info.topics[t].message_count for t in TOPICS} == expected


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_qref_run_interrupted_exits_128_plus_signal_with_every_published_message(
        graph, tmp_path, signum):
    domain, probe, _ = graph
    bag = tmp_path / 'run'
    proc = qref_process(['run', '--dt', repr(DT), '--duration', '120', '--clock', 'realtime',
                         '--bag', str(bag), '--quiet'], domain)
    try:
        probe.wait_for(lambda: probe.recorded('/drift/error') >= 100, timeout=60,
                       what='qref run recording')
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + signum, err
    assert (f'qref run: interrupted by {signal.Signals(signum).name}; the bag {bag} holds every '
            'message published until then') in err, err
    assert 'Traceback' not in out + err
    log = (tmp_path / 'run_logs' / 'gyro_emulator.log').read_text()
    counts = published(log)
    assert counts is not None and counts[0] >= 100, log
    info = read_bag_info(bag)
    assert info.complete
    in_bag = bag_counts(bag)
    assert {t: in_bag.get(t, 0) for t in TOPICS} == _expected(*counts)


@pytest.mark.parametrize('start_time', ['now', 'reset'])
def test_a_restarted_emulator_is_detected_reported_and_realigned(graph, tmp_path, start_time):
    """
    Two emulator runs one after the other into the same integrator and evaluator.

    ``now``: the second starts at the wall clock (stamps jump ahead by the down time);
    ``reset``: both use one fixed start_time (the stamps jump back to the first run's).
    """
    domain, probe, start = graph
    bag = tmp_path / 'bag'
    ev, it = _start_consumers(probe, start, bag)
    run = _emulator(dt=0.001, duration=1.5)
    if start_time == 'reset':
        run['start_time'] = 1_700_000_000.0
    for _ in range(2):
        emu = start('gyro_emulator', run)
        assert emu.wait(timeout=60) == 0, emu.output()
    tacts = 1500
    probe.wait_for(lambda: probe.recorded('/drift/error') >= 2 * tacts
                   and probe.number('attitude_integrator', 'updates') >= 2 * tacts,
                   timeout=30, what='both runs through', nodes=[ev, it])
    probe.spin_for(1.2)  # one more status of each after the last update
    integrator = probe.status['attitude_integrator']
    evaluator = probe.status['drift_evaluator']
    assert integrator['restart_stamps'] == '1' and integrator['realignments'] == '1'
    assert integrator['reordered_stamps'] == '0' and integrator['gap_stamps'] == '0'
    assert int(evaluator['restarts']) == 1
    assert int(evaluator['matched']) == 2 * tacts
    assert int(evaluator['segment_samples']) == tacts  # the fit restarted with the source
    assert float(evaluator['max_error_rad']) < 1e-12
    for node in (it, ev):
        node.signal(signal.SIGINT)
        assert node.wait() == 0
    assert 'restart at stamp' in it.output()
    errors = [decode_trailing([data], 3)[1][0] for _, _, _, data in
              iter_messages(bag, ['/drift/error'])]
    assert len(errors) == 2 * tacts
    # Both runs, and the second right from its first tact, are integrated from the truth.
    assert np.max(np.abs(errors)) < 1e-12

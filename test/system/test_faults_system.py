"""
The system around the pipeline: a full disk, stale shared memory, fast mode and best effort.

Fast mode must never drop a message (the bag is compared with the core, count and content);
under best_effort QoS messages may be lost and the evaluator must say how many.
"""
from __future__ import annotations

import os
from pathlib import Path
import resource
import signal

import numpy as np
import pytest
from qref_ros.bag import iter_messages, read_bag_info
from qref_ros.bag.series import bag_drift
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream
from qref_ros.stream.cdr import decode_trailing
from support import FIG3
from support.bags import bag_counts, bag_stamps
from support.nodes import published, qref_process, run_qref

pytestmark = pytest.mark.ros

TOPICS = ('/imu/data_raw', '/imu/delta_angle', '/truth/orientation', '/attitude/orientation',
          '/imu/data', '/drift/error')


def _limit_file_size(limit: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG from write(), not a signal
    return apply


def _emulator(**extra):
    return {**FIG3, 'clock': 'realtime', 'dt': 0.001, 'duration': 0.0,
            'start_on': 'min_subscribers', 'min_subscribers': [1, 2, 3],
            **extra}


def test_disk_full_under_the_evaluator_one_line_exit_1_bag_readable(graph, tiny_dir):
    domain, probe, start = graph
    bag = tiny_dir / 'bag'
    # 0.1 s chunks (about 110 kB at 1 kHz): some complete chunks fit in the 200 kB.
    ev = start('drift_evaluator', {'bag': str(bag), 'flush_period': 0.1})
    it = start('attitude_integrator', {})
    probe.wait_for(lambda: probe.number('drift_evaluator', 'publishers attitude/orientation')
                   >= 1, what='evaluator matched', nodes=[ev, it])
    emu = start('gyro_emulator', _emulator())
    assert ev.wait(timeout=60) == 1
    out = ev.output()
    errors = [line for line in out.splitlines() if 'ERROR' in line or 'error' in line]
    assert len(errors) == 1 and 'the disk is full' in errors[0], out
    assert 'Traceback' not in out
    info = run_qref(['bag-info', str(bag)], domain)
    assert info.returncode == 0, info.stderr
    meta = read_bag_info(bag)
    in_bag = bag_counts(bag)
    assert sum(in_bag.values()) > 0
    # What metadata.yaml lists is exactly what the complete chunks hold.
    assert {t: m.message_count for t, m in meta.topics.items() if m.message_count} == in_bag
    for node in (emu, it):
        node.signal(signal.SIGINT)
        assert node.wait() == 0


def test_disk_full_under_qref_run_one_error_line_nonzero_exit(graph, tmp_path):
    """RLIMIT_FSIZE = 3 MB (Fast DDS's 0.5 MB shared-memory segments still fit)."""
    domain, _, _ = graph
    bag = tmp_path / 'run'
    run = run_qref(['run', '--dt', '0.001', '--duration', '60', '--clock', 'realtime',
                    '--bag', str(bag), '--quiet'], domain, timeout=90,
                   preexec_fn=_limit_file_size(3_000_000))
    assert run.returncode == 1, run.stdout + run.stderr
    ours = [line for line in run.stderr.splitlines() if line.startswith('qref run: error:')]
    assert len(ours) == 1, run.stderr
    assert 'drift_evaluator: the file size limit is reached' in ours[0]
    assert 'Traceback' not in run.stdout + run.stderr
    assert read_bag_info(bag).message_count > 0
    assert run_qref(['bag-info', str(bag)], domain).returncode == 0


def test_stale_fast_dds_shared_memory_does_not_stop_the_next_run(graph, tmp_path):
    domain, probe, start = graph
    before = set(os.listdir('/dev/shm')) if os.path.isdir('/dev/shm') else set()
    victim = start('attitude_integrator', {})
    probe.wait_for(lambda: probe.node.count_publishers('attitude/orientation') >= 1,
                   what='integrator up', nodes=[victim])
    victim.signal(signal.SIGKILL)
    assert victim.wait() == -signal.SIGKILL
    left = {n for n in set(os.listdir('/dev/shm')) - before if n.startswith('fastrtps_')} \
        if before or os.path.isdir('/dev/shm') else set()
    print(f'shared-memory files left by the killed node: {sorted(left)}')
    bag = tmp_path / 'after_kill'
    run = run_qref(['run', '--dt', '0.01', '--duration', '2', '--bag', str(bag), '--quiet'],
                   domain)
    assert run.returncode == 0, run.stderr
    assert not _error_lines(run.stderr), run.stderr  # at most the wait for the lease to end
    assert bag_counts(bag)['/drift/error'] == 200


def _error_lines(stderr: str) -> list:
    return [line for line in stderr.replace('\r', '\n').splitlines() if 'error:' in line]


def test_a_pipeline_node_joining_the_domain_stops_the_run_in_one_line(graph, tmp_path):
    """
    Two pipelines in one domain subscribe to each other's topics: the running one stops.

    Left running, it would report success on a bag holding both integrators' estimates (a
    drift of about 5 deg/h instead of 1e-9).
    """
    domain, probe, start = graph
    bag = tmp_path / 'first'
    run = qref_process(['run', '--dt', '0.01', '--duration', '60', '--clock', 'realtime',
                        '--bag', str(bag), '--quiet'], domain)
    try:
        probe.wait_for(lambda: len(probe.truth_stamps) >= 10 or run.poll() is not None,
                       timeout=60, what='tact 0 of qref run')
        assert run.poll() is None, run.communicate()
        start('attitude_integrator', {})
        out, err = run.communicate(timeout=30)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 1, out + err
    lines = _error_lines(err)
    assert len(lines) == 1, err
    for words in ('another pipeline is in this ROS domain', f'ROS_DOMAIN_ID={domain}',
                  '/attitude_integrator x2', str(bag), "may hold the other pipeline's"):
        assert words in lines[0], (words, lines[0])
    assert 'Traceback' not in out + err
    assert run_qref(['bag-info', str(bag)], domain).returncode == 0


def test_a_pipeline_node_already_in_the_domain_refuses_tact_0(graph, tmp_path):
    """A live duplicate that stays past a DDS lease: no tact 0, one line, exit 1."""
    domain, probe, start = graph
    other = start('drift_evaluator', {})
    probe.wait_for(lambda: probe.node.count_subscribers('truth/orientation') >= 2,
                   what='the other evaluator', nodes=[other])
    bag = tmp_path / 'second'
    run = run_qref(['run', '--dt', '0.01', '--duration', '1', '--bag', str(bag), '--quiet'],
                   domain)
    assert run.returncode == 1, run.stdout + run.stderr
    waiting = [line for line in run.stderr.splitlines() if 'waiting up to 25 s' in line]
    assert len(waiting) == 1 and '/drift_evaluator x2' in waiting[0], run.stderr
    lines = _error_lines(run.stderr)
    assert len(lines) == 1 and '/drift_evaluator x2' in lines[0], run.stderr
    assert 'may hold' not in lines[0]
    assert not (tmp_path / 'second_logs' / 'gyro_emulator.log').exists()
    assert other.alive()


@pytest.mark.parametrize('dt, duration', [(0.001, 3.0), (0.0001, 0.4)])
def test_fast_mode_drops_nothing_the_bag_equals_the_core(graph, tmp_path, dt, duration):
    domain, _, _ = graph
    bag = tmp_path / 'fast'
    run = run_qref(['run', '--dt', repr(dt), '--duration', repr(duration), '--clock', 'fast',
                    '--bag', str(bag), '--quiet'], domain)
    assert run.returncode == 0, run.stderr
    steps = round(duration / dt)
    in_bag = bag_counts(bag)
    assert {t: in_bag[t] for t in TOPICS} == {
        t: steps + 1 if t == '/truth/orientation' else steps for t in TOPICS}
    log = (tmp_path / 'fast_logs' / 'gyro_emulator.log').read_text()
    assert published(log) == (steps, steps + 1)
    truth_stamps = bag_stamps(bag, '/truth/orientation')
    params = {k: v for k, v in FIG3.items() if k != 'model'}
    stream = GyroStream(make_model('precession', **params), dt, truth_stamps[0])
    core = stream.batch(1, steps)
    messages = {t: [d for _, _, _, d in iter_messages(bag, [t])] for t in TOPICS}
    stamps, increments = decode_trailing(messages['/imu/delta_angle'], 3)
    np.testing.assert_array_equal(stamps, core.stamp_ns)
    np.testing.assert_array_equal(increments, core.increment)
    stamps, truth = decode_trailing(messages['/truth/orientation'], 4)
    np.testing.assert_array_equal(stamps[1:], core.stamp_ns)
    np.testing.assert_array_equal(truth[1:], np.roll(core.truth, -1, axis=1))  # x, y, z, w
    for topic in ('/attitude/orientation', '/drift/error'):
        stamps, _ = decode_trailing(messages[topic], 4 if 'attitude' in topic else 3)
        np.testing.assert_array_equal(np.sort(stamps), core.stamp_ns)
    # The same processors without DDS: `qref record` from the same start stamp writes the
    # same messages, byte for byte, on every per-tact topic (only the order and the status
    # ticks differ: receive order and wall-clock seconds live, model order offline).
    sec, nanosec = divmod(truth_stamps[0], 10 ** 9)
    offline = tmp_path / 'offline'
    rec = run_qref(['record', '--dt', repr(dt), '--duration', repr(duration), '--bag',
                    str(offline), '--start-time', f'{sec}.{nanosec:09d}', '--quiet'], domain)
    assert rec.returncode == 0, rec.stderr
    for topic in TOPICS:
        live = sorted(zip(bag_stamps(bag, topic), messages[topic]))
        recorded_offline = list(zip(bag_stamps(offline, topic),
                                    [d for _, _, _, d in iter_messages(offline, [topic])]))
        assert live == recorded_offline, topic


def _missing(stamps: np.ndarray, dt_ns: int = 1_000_000, restart_ns: int = 10 ** 9) -> int:
    """Tacts missing between the stamps; a hole of 1 s or more is a restart (not counted)."""
    steps = np.diff(stamps)
    steps = steps[steps < restart_ns]
    return int(np.sum(steps // dt_ns - 1))


def test_best_effort_losses_are_reported_by_the_evaluator(graph, tmp_path):
    """Bursts of 500 tacts into KEEP_LAST 5 best-effort readers: losses are certain."""
    domain, probe, start = graph
    bag = tmp_path / 'lossy'
    qos = {'qos_reliability': 'best_effort', 'qos_depth': 5}
    # reference=stamp: every match is a truth message that arrived (auto would also judge
    # estimates by the model once emulator/description is in, which breaks the count below).
    ev = start('drift_evaluator', {'bag': str(bag), 'reference': 'stamp', **qos})
    it = start('attitude_integrator', qos)
    probe.wait_for(lambda: probe.number('drift_evaluator', 'publishers attitude/orientation')
                   >= 1, what='evaluator matched', nodes=[ev, it])
    emu = start('gyro_emulator', {**FIG3, 'clock': 'fast', 'dt': 0.001, 'duration': 20.0,
                                  'batch': 500, 'start_on': 'min_subscribers',
                                  'min_subscribers': [1, 2, 2], **qos})
    assert emu.wait(timeout=60) == 0
    increments, truths = published(emu.output())
    probe.wait_for(lambda: probe.recorded('/truth/orientation') > 0, what='status')
    probe.spin_for(2.5)  # the evaluator has taken what reached it; two more statuses
    status = probe.status['drift_evaluator']
    for node in (it, ev):
        node.signal(signal.SIGINT)
        assert node.wait() == 0
    truth = np.array(bag_stamps(bag, '/truth/orientation'))
    estimate = np.array(bag_stamps(bag, '/attitude/orientation'))
    assert truth.size < truths, 'no loss happened: the test proves nothing'
    print(f'best effort: {truths} truths published, {truth.size} received, status {status}')
    assert int(status['missing_truth_tacts']) == _missing(truth) > 0
    assert int(status['missing_estimate_tacts']) == _missing(estimate) > 0
    # Every truth that arrived is accounted for: matched, still pending, or unmatched.
    assert (int(status['matched']) + int(status['pending_truth'])
            + int(status['unmatched_truth'])) == truth.size
    assert int(status['matched']) == len(bag_stamps(bag, '/drift/error'))
    assert Path(bag).exists() and read_bag_info(bag).complete
    # The integrator re-aligns across every hole at the truth just before the increments it
    # has, so the estimate stays exact: the largest error is the third-order error of one
    # stretch of at most 20 s at Δt = 1 ms on figure 3 (below 1e-12 rad over the whole run
    # without loss), not an attitude jump from integrating across missing increments. Taken
    # from every recorded drift/error: holes of 1 s or more also start new fit segments.
    drift = bag_drift(bag)
    assert drift is not None and drift.summary.samples == int(status['matched'])
    assert drift.summary.max_error_rad < 1e-9


def test_only_pipeline_names_twice_in_one_namespace_are_duplicates():
    from qref_ros.ros.environment import duplicates

    graph = [('gyro_emulator', '/'), ('gyro_emulator', '/'), ('qref_run_probe', '/'),
             ('attitude_integrator', '/'), ('attitude_integrator', '/robot'),
             ('listener', '/'), ('listener', '/'), ('_drift_evaluator_polled', '/'),
             ('_drift_evaluator_polled', '/'), ('drift_evaluator', '/a'),
             ('drift_evaluator', '/a'), ('drift_evaluator', '/a')]
    assert duplicates(graph) == ['/a/drift_evaluator x3', '/gyro_emulator x2']
    assert duplicates([]) == []


def test_qref_run_judges_the_bag_on_disk_not_only_the_recorders_count(tmp_path, capsys):
    """What the recorder reports written must also be what the bag holds when the run ends."""
    from geometry_msgs.msg import Vector3Stamped
    from qref_ros.bag import BagWriter
    from qref_ros.runs import pipeline
    from rclpy.serialization import serialize_message

    bag = tmp_path / 'changed'
    data = serialize_message(Vector3Stamped())
    with BagWriter(bag) as writer:  # every topic of 3 tacts, /imu/data_raw one short
        for topic, count in pipeline.expected_records(3, 4).items():
            writer.add_topic(topic, 'geometry_msgs/msg/Vector3Stamped')
            for n in range(count - (topic == '/imu/data_raw')):
                writer.write(topic, n, data)
    from qref_ros.runs.processes import RunPaths

    paths = RunPaths(bag, tmp_path, tmp_path / 'plot.png')
    expected = pipeline.expected_records(3, 4)
    assert pipeline._report(paths, 3, [0, 0], True, 0, 0.0, expected) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'holds 2 of the 3 /imu/data_raw messages' in err, err
    assert pipeline._report(paths, 2, [0, 0], True, 0, 0.0, pipeline.expected_records(2, 3)) == 0

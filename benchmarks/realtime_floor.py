"""
The machine's real-time floor: a bare rclpy publisher of the emulator's topics, paced as it is.

The real-time figures of the pipeline (emulator CPU, lateness, what an outside subscriber
sees) are judged against this, measured in the same run: the machine is shared, and its
scheduling jitter differs from day to day (a bare SCHED_FIFO thread sleeping to 1 kHz due
times was late by p99 0.1 ms on one day and 1.4 ms on another, with nothing else running).

One process has the emulator's four sensor publishers (same types, QoS, transports and DDS
profile). Its main thread, at SCHED_FIFO ``priority``, sleeps until each tact is due and
publishes four messages encoded once (only the stamp is patched): no model, no encoding, no
executor. Its DDS threads stay at normal priority, as a plain rclpy publisher's do (the
emulator raises them over UDP, ros/nodes/realtime.py). A second process reads every topic
reliably, draining every 10 ms (as the composed consumers do), and optionally the outside
subscriber of realtime_accuracy reads ``imu/data_raw``. The publisher's CPU is then what
rclpy and DDS cost at this rate, its lateness what the scheduler gives a FIFO thread, and the
outside jitter what any rclpy publisher shows here.

    .venv/bin/python benchmarks/realtime_floor.py [--rate 1000] [--seconds 20] [--priority 20]
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import textwrap
from typing import Dict, List, Optional

import numpy as np

PUBLISHER = textwrap.dedent("""
    import json, os, struct, sys, time
    import numpy as np, rclpy
    from rclpy.serialization import serialize_message
    from qref_ros.ros import topics
    from qref_ros.ros.nodes.common import (message_class, qos_profile, use_dds_profile,
                                           use_udp_only)
    from qref_ros.ros.nodes.gyro_emulator import SENSOR_TOPICS
    rate_hz, seconds, priority, readers = float(sys.argv[1]), float(sys.argv[2]), \\
        int(sys.argv[3]), [int(n) for n in sys.argv[4].split(',')]
    use_udp_only()
    use_dds_profile()
    rclpy.init()
    node = rclpy.create_node('floor_publisher')
    qos = qos_profile({'qos_reliability': topics.QOS_RELIABILITY, 'qos_depth': topics.QOS_DEPTH})
    classes = [message_class(topics.PIPELINE_TOPICS[t]) for t in SENSOR_TOPICS]
    pubs = [node.create_publisher(c, t, qos) for c, t in zip(classes, SENSOR_TOPICS)]
    encoded = [serialize_message(c()) for c in classes]  # stamp: bytes 4-12 after the CDR header
    while any(p.get_subscription_count() < n for p, n in zip(pubs, readers)):
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    scheduling = 'normal'
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            scheduling = f'SCHED_FIFO {priority}'
        except OSError:
            pass
    dt_ns = round(1e9 / rate_hz)
    steps = round(seconds * rate_hz)
    late = np.zeros(steps, dtype=np.int64)
    clock = time.monotonic_ns
    anchor_ns, wall_ns = clock() + 3_000_000, time.time_ns() + 3_000_000
    cpu_start, wall_start = time.process_time(), clock()
    for n in range(steps):
        due_ns = anchor_ns + n * dt_ns
        wait_ns = due_ns - clock()
        if wait_ns > 0:
            time.sleep(wait_ns * 1e-9)
        now = clock()
        stamp_ns = wall_ns + n * dt_ns
        stamp = struct.pack('<iI', stamp_ns // 10 ** 9, stamp_ns % 10 ** 9)
        for pub, data in zip(pubs, encoded):
            pub.publish(data[:4] + stamp + data[12:])
        late[n] = max(0, now - due_ns)
    cpu_s, span_s = time.process_time() - cpu_start, (clock() - wall_start) * 1e-9
    for pub in pubs:
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=2))
    print(json.dumps({'cores': cpu_s / span_s, 'scheduling': scheduling, 'steps': steps,
                      'lateness_us': [float(np.percentile(late, 50)) / 1e3,
                                      float(np.percentile(late, 99)) / 1e3,
                                      float(late.max()) / 1e3]}))
""")
"""The bare publisher: argv rate_hz, seconds, priority, readers per topic (a,b,c,d)."""
READER = textwrap.dedent("""
    import signal, time, rclpy
    from qref_ros.ros import topics
    from qref_ros.ros.nodes.common import message_class, qos_profile, use_dds_profile
    from qref_ros.ros.nodes.gyro_emulator import SENSOR_TOPICS
    use_dds_profile()
    rclpy.init()
    node = rclpy.create_node('floor_reader')
    qos = qos_profile({'qos_reliability': topics.QOS_RELIABILITY, 'qos_depth': topics.QOS_DEPTH})
    subs = [(node.create_subscription(message_class(topics.PIPELINE_TOPICS[t]), t,
                                      lambda m: None, qos, raw=True),
             message_class(topics.PIPELINE_TOPICS[t])) for t in SENSOR_TOPICS]
    stop = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    while not stop:
        time.sleep(0.01)
        for sub, cls in subs:
            while sub.handle.take_message(cls, True) is not None:
                pass
""")
"""The stand-in consumers: one polled reliable reader per sensor topic."""
OUTSIDE_SUBSCRIBER = textwrap.dedent("""
    import signal, sys, numpy as np, rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node('outside_stack')
    got = []
    node.create_subscription(
        Imu, 'imu/data_raw', lambda m, info: got.append(
            (m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec, info['received_timestamp'])),
        qos_profile_sensor_data)
    stop = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
    np.save(sys.argv[1], np.array(got, dtype=np.int64).reshape(-1, 2))
""")
"""An outside stack: best effort on imu/data_raw (as imu_tools subscribes); saves its ages."""


def outside_ages(path: Path) -> Dict[str, float]:
    """Age percentiles (ms) and count of what the outside subscriber received."""
    data = np.load(path) if path.exists() else np.zeros((0, 2), dtype=np.int64)
    if len(data) == 0:
        return {'count': 0, 'p50': float('nan'), 'p99': float('nan'), 'max': float('nan')}
    age_ms = (data[:, 1] - data[:, 0]) * 1e-6
    return {'count': int(len(data)), 'p50': float(np.median(age_ms)),
            'p99': float(np.percentile(age_ms, 99)), 'max': float(age_ms.max())}


def run_floor(rate_hz: float, seconds: float, priority: int, root: Path,
              outside: bool = True) -> Dict[str, object]:
    """Run the bare publisher against the stand-in reader (and the outside subscriber)."""
    ages_file = root / f'floor_{rate_hz:g}hz_outside.npy'
    helpers = [subprocess.Popen([sys.executable, '-c', READER])]
    if outside:
        helpers.append(subprocess.Popen([sys.executable, '-c', OUTSIDE_SUBSCRIBER,
                                         str(ages_file)]))
    readers = [2 if outside else 1, 1, 1, 1]
    try:
        done = subprocess.run([sys.executable, '-c', PUBLISHER, repr(rate_hz), repr(seconds),
                               str(priority), ','.join(map(str, readers))],
                              capture_output=True, text=True, timeout=seconds + 120)
    finally:
        for helper in helpers:
            helper.send_signal(signal.SIGINT)
        for helper in helpers:
            helper.wait(timeout=30)
    if done.returncode != 0:
        raise RuntimeError(f'the floor publisher failed: {done.stderr.strip()[-500:]}')
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result['outside'] = outside_ages(ages_file) if outside else None
    return result


def floor_line(r: Dict[str, object]) -> str:
    """One line of the floor's figures."""
    p50, p99, most = r['lateness_us']
    line = (f'floor (bare rclpy publisher, {r["scheduling"]}): {r["cores"]:.3f} cores, '
            f'lateness p50 {p50:.0f} us, p99 {p99:.0f} us, max {most:.0f} us')
    out = r.get('outside')
    if out:
        line += (f'; outside subscriber {out["count"]} of {r["steps"]}, age p50 '
                 f'{out["p50"]:.3f} ms, jitter p99 - p50 {out["p99"] - out["p50"]:.3f} ms')
    return line


def main(argv: Optional[List[str]] = None) -> int:
    """Measure the floor once and print it."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate', type=float, default=1000.0, help='Hz')
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--priority', type=int, default=20, help='SCHED_FIFO (0 = normal)')
    args = parser.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    with tempfile.TemporaryDirectory(prefix='qref_floor_') as root:
        print(floor_line(run_floor(args.rate, args.seconds, args.priority, Path(root))))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

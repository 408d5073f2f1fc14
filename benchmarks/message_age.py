"""
Age of the emulator's messages at an outside subscriber started after it (stale stamps?).

A standalone real-time gyro_emulator (defaults but ``dt``) is started; after ``--late`` s an
rclpy subscriber on ``imu/data_raw`` (another process's view: this one) takes ``--seconds``
of tacts. Age = the rmw reception time − header stamp. Beside it, ``qref play`` of a bag that
``qref record`` wrote at the same rate (restamped to now, all its topics played), and the same
subscriber's age of a plain rclpy publisher that stamps each message with time.time_ns() just
before publishing: the transport's own floor, in the same run. Prints p50/p99/max of each.

    .venv/bin/python benchmarks/message_age.py [--rate 1000] [--late 3] [--seconds 10]
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from typing import List

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu

BASELINE_PUBLISHER = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node('baseline_pub')
    pub = node.create_publisher(Imu, 'imu/data_raw', QoSProfile(depth=1000))
    period = 1.0 / float(sys.argv[1])
    msg = Imu()
    due = time.monotonic()
    while True:
        due += period
        while time.monotonic() < due:
            pass
        now = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 10 ** 9)
        pub.publish(msg)
""")


def ages(command: List[str], late_s: float, seconds: float, rate: float) -> np.ndarray:
    """Run ``command``, subscribe after ``late_s`` s; return the message age (ms) seen."""
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(late_s)
        context = rclpy.context.Context()
        rclpy.init(context=context)
        node = rclpy.create_node('late_subscriber', context=context)
        got: List[tuple] = []
        node.create_subscription(Imu, 'imu/data_raw',
                                 lambda m, info: got.append((m.header.stamp.sec * 10 ** 9
                                                             + m.header.stamp.nanosec,
                                                             info['received_timestamp'])),
                                 QoSProfile(depth=5000))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        want = int(seconds * rate)
        deadline = time.monotonic() + late_s + seconds + 30
        while len(got) < want and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=15)
    data = np.array(got, dtype=np.int64)
    return (data[:, 1] - data[:, 0]) * 1e-6


def main() -> None:
    """Measure both and print their percentiles."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--late', type=float, default=3.0)
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', '87')
    emulator = [sys.executable, '-m', 'qref_ros.ros.nodes.gyro_emulator', '--ros-args', '-p',
                f'dt:={1.0 / args.rate!r}']
    baseline = [sys.executable, '-c', BASELINE_PUBLISHER, repr(args.rate)]
    folder = tempfile.mkdtemp(prefix='message_age_')
    bag = os.path.join(folder, 'bag')
    subprocess.run([sys.executable, '-m', 'qref_ros', 'record', '--bag', bag, '--dt',
                    repr(1.0 / args.rate), '--duration', repr(float(args.seconds + 10)),
                    '--quiet'], check=True, stdout=subprocess.DEVNULL)
    player = [sys.executable, '-m', 'qref_ros', 'play', bag]
    print(f'load average {os.getloadavg()[0]:.2f}; subscriber {args.late:g} s late, '
          f'{args.seconds:g} s at {args.rate:g} Hz')
    for name, command in (('gyro_emulator', emulator), ('qref play', player),
                          ('baseline rclpy publisher', baseline)):
        age = ages(command, args.late, args.seconds, args.rate)
        print(f'{name:26s} {age.size} messages: age p50 {np.median(age):.3f} ms, '
              f'p99 {np.percentile(age, 99):.3f} ms, max {age.max():.3f} ms')
    print(f'load average {os.getloadavg()[0]:.2f} at the end')


if __name__ == '__main__':
    main()

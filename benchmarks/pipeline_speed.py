"""
Throughput of ``qref run --clock fast`` through the three nodes, beside an rclpy baseline.

Pipeline: tacts per second from emulator start to finish, with the bag checked for zero loss
(every topic holds exactly what was published). Baseline, same run and machine: one rclpy
subscriber on a SingleThreadedExecutor taking Imu messages from an unpaced publisher in
another process (messages received per second), i.e. what one plain rclpy node can take.
Medians over repeats.

    .venv/bin/python benchmarks/pipeline_speed.py [--tacts 10000] [--repeats 3]
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import statistics
import subprocess
import sys
import tempfile
import textwrap

BASELINE_SUBSCRIBER = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node('baseline_sub')
    got = []
    node.create_subscription(Imu, 'baseline', lambda m: got.append(time.monotonic()),
                             QoSProfile(depth=1000))
    deadline = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    span = got[-1] - got[0] if len(got) > 1 else float('nan')
    print(len(got), span)
""")
BASELINE_PUBLISHER = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu
    rclpy.init()
    node = rclpy.create_node('baseline_pub')
    pub = node.create_publisher(Imu, 'baseline', QoSProfile(depth=1000))
    while pub.get_subscription_count() == 0:
        time.sleep(0.01)
    time.sleep(0.5)
    msg = Imu()
    for i in range(int(sys.argv[1])):
        pub.publish(msg)
    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
""")


def baseline(messages: int, env: dict) -> float:
    """Messages per second one SingleThreadedExecutor subscriber took."""
    sub = subprocess.Popen([sys.executable, '-c', BASELINE_SUBSCRIBER, '15'], env=env,
                           stdout=subprocess.PIPE, text=True)
    subprocess.run([sys.executable, '-c', BASELINE_PUBLISHER, str(messages)], env=env,
                   check=True)
    count, span = sub.communicate()[0].split()
    return int(count) / float(span)


def pipeline(tacts: int, dt: float, env: dict, out: Path, separate: bool = False) -> float:
    """Tacts per second of qref run --clock fast; raises if the bag lost anything."""
    bag = out / 'bag'
    result = subprocess.run(
        [sys.executable, '-m', 'qref_ros', 'run', '--config', 'config/paper_fig3.yaml',
         '--dt', repr(dt), '--duration', repr(tacts * dt), '--bag', str(bag), '--overwrite',
         '--quiet', *(['--separate-processes'] if separate else [])],
        env=env, capture_output=True, text=True,
        cwd=Path(__file__).resolve().parents[1])
    if result.returncode != 0:
        raise RuntimeError(f'qref run failed ({result.returncode}): {result.stderr[-2000:]}')
    counts = dict(re.findall(r'^\s+(/\S+)\s+(\d+)$', result.stdout, re.M))
    expected = {'/imu/data_raw': tacts, '/imu/delta_angle': tacts, '/imu/delta_velocity': tacts,
                '/imu/data': tacts, '/truth/orientation': tacts + 1,
                '/attitude/orientation': tacts,
                '/drift/error': tacts}
    lost = {k: (int(counts.get(k, 0)), n) for k, n in expected.items()
            if int(counts.get(k, 0)) != n}
    if lost:
        raise RuntimeError(f'messages lost (recorded, published): {lost}')
    return float(re.search(r'throughput\s+(\d+) tacts/s', result.stdout).group(1))


def main() -> None:
    """Run both measurements, print medians and their ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--tacts', type=int, default=10000)
    parser.add_argument('--dt', type=float, default=0.01)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--separate-processes', action='store_true',
                        help='the integrator and the evaluator in a process each')
    args = parser.parse_args()
    env = {**os.environ, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
           'ROS_DOMAIN_ID': os.environ.get('ROS_DOMAIN_ID', '91')}
    rates, base = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            rates.append(pipeline(args.tacts, args.dt, env, Path(tmp), args.separate_processes))
            base.append(baseline(20000, env))
    pipe_median, base_median = statistics.median(rates), statistics.median(base)
    layout = 'a process each' if args.separate_processes else 'integrator+evaluator composed'
    print(f'pipeline (3 nodes, {layout}, fast, zero loss): median {pipe_median:.0f} tacts/s '
          f'over {args.repeats} runs of {args.tacts} tacts: {[round(r) for r in rates]}')
    print(f'baseline (1 rclpy subscriber, SingleThreadedExecutor): median {base_median:.0f} '
          f'msg/s: {[round(b) for b in base]}')
    print(f'ratio pipeline tacts/s / baseline msg/s: {pipe_median / base_median:.2f} '
          '(each tact is 7 messages through the pipeline)')


if __name__ == '__main__':
    main()

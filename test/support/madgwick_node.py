"""
An outside attitude stack for the HIL tests: the ``ahrs`` package's Madgwick filter as a node.

Subscribes ``imu/data_raw`` and publishes ``imu/data``: the input Imu with the orientation
Madgwick estimates (scalar-first [w, x, y, z] in ahrs, body to earth, earth z up), stamped with
the input's stamp, or with the node's own clock (``--own-clock``), as an EKF would.
``--answer 2/3`` publishes an estimate for only 2 of every 3 samples (a broken stack);
``--offset S`` stamps every estimate S seconds late (a clock that does not match).
"""
from __future__ import annotations

import sys
import time
from typing import Tuple

from ahrs.common.orientation import acc2q
from ahrs.filters import Madgwick
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu


class MadgwickNode(Node):
    """imu/data_raw → ahrs Madgwick.updateIMU → imu/data."""

    def __init__(self, own_clock: bool, answer: Tuple[int, int] = (1, 1),
                 offset_ns: int = 0) -> None:
        super().__init__('madgwick_under_test')
        self.own_clock = own_clock
        self.answer = answer
        self.offset_ns = offset_ns
        self.samples = 0
        self.filter = Madgwick(gain=0.01)
        self.q = None
        self.last_ns = None
        self.pub = self.create_publisher(Imu, 'imu/data', QoSProfile(depth=1000))
        self.create_subscription(Imu, 'imu/data_raw', self.on_imu, QoSProfile(depth=1000))

    def on_imu(self, msg: Imu) -> None:
        stamp_ns = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
        gyr = np.array([msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z])
        acc = np.array([msg.linear_acceleration.x, msg.linear_acceleration.y,
                        msg.linear_acceleration.z])
        if self.q is None:
            self.q = acc2q(acc)  # tilt from gravity, heading zero: the filter's own frame
        else:
            self.q = self.filter.updateIMU(self.q, gyr=gyr, acc=acc,
                                           dt=(stamp_ns - self.last_ns) * 1e-9)
        self.last_ns = stamp_ns
        w, x, y, z = self.q
        out = Imu(header=msg.header, angular_velocity=msg.angular_velocity,
                  linear_acceleration=msg.linear_acceleration)
        out.orientation.w, out.orientation.x, out.orientation.y, out.orientation.z = w, x, y, z
        if self.own_clock:
            now = time.time_ns()
            out.header.stamp.sec, out.header.stamp.nanosec = divmod(now, 10 ** 9)
        if self.offset_ns:
            late = out.header.stamp.sec * 10 ** 9 + out.header.stamp.nanosec + self.offset_ns
            out.header.stamp.sec, out.header.stamp.nanosec = divmod(late, 10 ** 9)
        self.samples += 1
        if (self.samples - 1) % self.answer[1] < self.answer[0]:
            self.pub.publish(out)


def main() -> None:
    """Spin the filter node until SIGINT."""
    rclpy.init()
    args = sys.argv[1:]
    answer = args[args.index('--answer') + 1] if '--answer' in args else '1/1'
    offset = float(args[args.index('--offset') + 1]) if '--offset' in args else 0.0
    node = MadgwickNode('--own-clock' in args, tuple(int(n) for n in answer.split('/')),
                        round(offset * 1e9))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

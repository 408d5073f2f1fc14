"""ROS smoke test: an Imu goes out and comes back in-process over real Fast DDS."""
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu


@pytest.mark.ros
def test_imu_round_trip_over_dds() -> None:
    context = rclpy.context.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node('qref_smoke', context=context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        received = []
        node.create_subscription(Imu, 'imu/data_raw', received.append, qos)
        publisher = node.create_publisher(Imu, 'imu/data_raw', qos)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 20.0
        while publisher.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert publisher.get_subscription_count() == 1, 'subscription never discovered'
        sent = Imu()
        sent.header.frame_id = 'imu_link'
        sent.header.stamp.sec, sent.header.stamp.nanosec = 12, 345
        sent.angular_velocity.x, sent.angular_velocity.y, sent.angular_velocity.z = 0.1, -0.2, 0.3
        sent.orientation_covariance[0] = -1.0
        publisher.publish(sent)
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(received) == 1
        got = received[0]
        assert got.header.frame_id == 'imu_link'
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == (12, 345)
        assert (got.angular_velocity.x, got.angular_velocity.y, got.angular_velocity.z) == (
            0.1, -0.2, 0.3)
        assert got.orientation_covariance[0] == -1.0
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)

"""ROS smoke test: an Imu goes out and comes back in-process over real Fast DDS."""
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu
from support.probe import Probe


@pytest.mark.ros
def test_imu_round_trip_over_dds() -> None:
    with Probe(name='qref_smoke', watch=False) as probe:
        node = probe.node
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        received = []
        node.create_subscription(Imu, 'imu/data_raw', received.append, qos)
        publisher = node.create_publisher(Imu, 'imu/data_raw', qos)
        probe.wait_for(lambda: publisher.get_subscription_count() > 0, timeout=20.0,
                       what='the subscription to be discovered')
        assert publisher.get_subscription_count() == 1, 'subscription never discovered'
        sent = Imu()
        sent.header.frame_id = 'imu_link'
        sent.header.stamp.sec, sent.header.stamp.nanosec = 12, 345
        sent.angular_velocity.x, sent.angular_velocity.y, sent.angular_velocity.z = 0.1, -0.2, 0.3
        sent.orientation_covariance[0] = -1.0
        publisher.publish(sent)
        probe.wait_for(lambda: received, timeout=20.0, what='the Imu')
        assert len(received) == 1
        got = received[0]
        assert got.header.frame_id == 'imu_link'
        assert (got.header.stamp.sec, got.header.stamp.nanosec) == (12, 345)
        assert (got.angular_velocity.x, got.angular_velocity.y, got.angular_velocity.z) == (
            0.1, -0.2, 0.3)
        assert got.orientation_covariance[0] == -1.0

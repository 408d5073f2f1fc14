"""
drift_evaluator over DDS: every estimate type, the model from emulator/description, refusals.

One rclpy context per test (a support.probe.Probe); the evaluator and the test's node share
its executor; discovery is waited for before anything is published.
"""
from __future__ import annotations

from typing import Any, List

from geometry_msgs.msg import (PoseStamped, PoseWithCovarianceStamped, QuaternionStamped,
                               Vector3Stamped)
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from qref_ros.checks import Refusal
from qref_ros.core import quaternion as quat
from qref_ros.core.description import RunDescription
from qref_ros.core.models import make_model
from qref_ros.ros.nodes.common import LATCHED
from qref_ros.ros.nodes.drift_evaluator import DriftEvaluator
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Imu
from std_msgs.msg import String
from support.probe import Probe

pytestmark = pytest.mark.ros

FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
START_NS = 1_700_000_000_000_000_000
DESCRIPTION = RunDescription('precession', FIG3, 0.01, START_NS, 60.0)
N = 50


def _orientation(msg: Any, type_name: str) -> Any:
    if type_name == 'Imu':
        return msg.orientation
    if type_name == 'QuaternionStamped':
        return msg.quaternion
    if type_name == 'PoseStamped':
        return msg.pose.orientation
    return msg.pose.pose.orientation  # PoseWithCovarianceStamped, Odometry


CLASSES = {'Imu': Imu, 'QuaternionStamped': QuaternionStamped, 'PoseStamped': PoseStamped,
           'PoseWithCovarianceStamped': PoseWithCovarianceStamped, 'Odometry': Odometry}


@pytest.fixture
def probe():
    """Give the test a node of its own ('stack') in a context of its own."""
    with Probe(name='stack', watch=False) as p:
        yield p


def _spin_until(probe: Probe, done, what: str) -> None:
    probe.wait_for(done, timeout=20.0, what=what, period=0.02)


@pytest.mark.parametrize('type_name', sorted(CLASSES))
def test_every_estimate_type_is_judged_at_its_own_stamp(probe, type_name):
    """Off-grid stamps (a 7 ms offset): the truth comes from the described model."""
    evaluator = probe.add(DriftEvaluator(context=probe.context, parameter_overrides=[
        Parameter('estimate_topic', value='stack/estimate'),
        Parameter('estimate_type', value=type_name)]))
    test = probe.node
    description = test.create_publisher(String, 'emulator/description', LATCHED)
    estimates = test.create_publisher(CLASSES[type_name], 'stack/estimate',
                                      QoSProfile(depth=1000))
    errors: List[Vector3Stamped] = []
    test.create_subscription(Vector3Stamped, 'drift/error', errors.append,
                             QoSProfile(depth=1000))
    _spin_until(probe, lambda: estimates.get_subscription_count() >= 1
                and description.get_subscription_count() >= 1
                and test.count_publishers('drift/error') >= 1, 'discovery')
    description.publish(String(data=DESCRIPTION.to_json()))
    _spin_until(probe, lambda: evaluator.core.model is not None, 'the model')
    stamps = START_NS + 7_000_000 + np.arange(N) * 20_000_000
    truth = make_model('precession', **FIG3).quaternion((stamps - START_NS) * 1e-9)
    rng = np.random.default_rng(len(type_name))
    phi = rng.normal(size=(N, 3)) * 1e-3
    q = quat.multiply(quat.from_rotation_vector(phi), truth)
    for stamp, (w, x, y, z) in zip(stamps.tolist(), q):
        msg = CLASSES[type_name]()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10 ** 9)
        o = _orientation(msg, type_name)
        o.w, o.x, o.y, o.z = float(w), float(x), float(y), float(z)
        estimates.publish(msg)
    _spin_until(probe, lambda: len(errors) == N, 'the errors')
    got = np.array([[e.vector.x, e.vector.y, e.vector.z] for e in errors])
    got_stamps = [e.header.stamp.sec * 10 ** 9 + e.header.stamp.nanosec for e in errors]
    assert got_stamps == stamps.tolist()
    np.testing.assert_allclose(got, phi, rtol=0, atol=1e-14)
    status = evaluator.status()
    assert status.matched == status.estimates == N and status.pending_estimate == 0


@pytest.mark.parametrize('topic', ['truth/orientation', 'imu/data_raw', 'imu/delta_angle'])
def test_the_truth_or_the_sensor_is_refused_as_an_estimate(probe, topic):
    with pytest.raises(Refusal,
                       match=f"^estimate_topic = '{topic}' is not allowed: it is the truth or "
                       'the sensor'):
        DriftEvaluator(context=probe.context, parameter_overrides=[
            Parameter('estimate_topic', value=topic)])

"""
The three nodes in one process over real DDS: their messages equal the core's numbers.

Each test has its own rclpy Context (no signal handlers) and one SingleThreadedExecutor with
the nodes and a collector node (a support.probe.Probe). Discovery is waited for (matched
publisher and subscription counts) before the emulator joins the executor, so nothing is
published into an unmatched graph; then the executor spins until the emulator is done and
everything has arrived.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Dict, List

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, Vector3Stamped
import numpy as np
import pytest
from qref_ros.checks import Refusal
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.drift import drift_rate, error_vector, RAD_S_TO_DEG_H
from qref_ros.core.models import make_model
from qref_ros.core.tacts import GyroStream
from qref_ros.ros.nodes import attitude_integrator, drift_evaluator, gyro_emulator
from qref_ros.ros.nodes.attitude_integrator import AttitudeIntegrator
from qref_ros.ros.nodes.drift_evaluator import DriftEvaluator
from qref_ros.ros.nodes.gyro_emulator import GyroEmulator
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from support.probe import Probe

pytestmark = pytest.mark.ros

EPS = np.finfo(float).eps
START_S = 1_700_000_000.25
START_NS = 1_700_000_000_250_000_000
"""start_time as the node takes it (s) and the stamp of tact 0 it must give (exact ns)."""
FIG3 = {'model': 'precession', 'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}
CONING = {'model': 'coning', 'half_angle': 0.3, 'coning_rate': 3.0}
TIMEOUT_S = 30.0
SETTLE_S = 0.3
"""Extra spinning after the expected counts arrived, to catch any message too many."""

RELIABLE = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
TOPICS = {'imu/data_raw': Imu, 'imu/delta_angle': Vector3Stamped,
          'truth/orientation': QuaternionStamped, 'attitude/orientation': QuaternionStamped,
          'imu/data': Imu, 'drift/error': Vector3Stamped, 'drift/status': DiagnosticArray,
          'attitude/status': DiagnosticArray, '/clock': Clock}


def _overrides(values: Dict[str, Any]) -> List[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


def _stamp(msg: Any) -> int:
    stamp = msg.clock if isinstance(msg, Clock) else msg.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _vec(v: Any) -> List[float]:
    return [v.x, v.y, v.z]


def _quat(q: Any) -> List[float]:
    """Scalar-first quaternion from ROS (x, y, z, w)."""
    return [q.w, q.x, q.y, q.z]


class Graph(Probe):
    """The probe as a collector of every pipeline topic, the nodes under test in its context."""

    def __init__(self) -> None:
        super().__init__(name='collector', watch=False)
        self.got: Dict[str, List[Any]] = {topic: [] for topic in TOPICS}
        self.subscriptions = {
            topic: self.node.create_subscription(kind, topic, self.got[topic].append, RELIABLE)
            for topic, kind in TOPICS.items()}

    def make(self, factory: Callable[..., Any], values: Dict[str, Any]) -> Any:
        """Create a node in this context; it joins the executor with ``start``."""
        return self.add(factory(context=self.context, parameter_overrides=_overrides(values)),
                        spin=False)

    def spin_until(self, done: Callable[[], bool], timeout_s: float = TIMEOUT_S) -> None:
        """Spin until ``done()`` or fail at the deadline."""
        self.wait_for(done, timeout=timeout_s, what='the messages', period=0.01)

    def spin_for(self, seconds: float, period: float = 0.01) -> None:
        """Spin for ``seconds`` whatever happens."""
        super().spin_for(seconds, period)

    def discovered(self, publishers: List[Any], subscriptions: List[Any]) -> None:
        """
        Wait until the graph is matched, without spinning nodes not yet started.

        ``publishers``: (publisher, subscriptions it must see); ``subscriptions``: (subscription,
        publishers it must see). Discovery runs in the DDS threads, so the wait is just a poll.
        """
        def matched() -> bool:
            return (all(p.get_subscription_count() >= n for p, n in publishers)
                    and all(s.get_publisher_count() >= n for s, n in subscriptions))
        deadline = time.monotonic() + TIMEOUT_S
        while not matched():
            assert time.monotonic() < deadline, 'discovery timed out'
            time.sleep(0.01)


@pytest.fixture
def graph():
    """Give the test a Graph on this process's domain, closed at the end."""
    with Graph() as g:
        yield g


def _emulator_values(model: Dict[str, Any], dt: float, duration: float,
                     **extra: Any) -> Dict[str, Any]:
    return {**model, 'clock': 'fast', 'dt': dt, 'duration': duration, 'start_time': START_S,
            'batch': 20, 'start_on': 'min_subscribers', **extra}


def _core_stream(model: Dict[str, Any], dt: float, duration: float) -> GyroStream:
    params = {k: v for k, v in model.items() if k != 'model'}
    return GyroStream(make_model(model['model'], **params), dt, START_NS, duration)


def _stepper_bound(steps: int) -> np.ndarray:
    """Stepper vs batch: rounding, 4 ε per update accumulated (core/test_algorithms.py)."""
    return 4 * EPS * np.arange(1, steps + 1)[:, None]


def test_emulator_alone_publishes_the_core_stream(graph):
    dt, duration = 0.01, 0.6
    steps = 60
    emulator = graph.make(GyroEmulator, _emulator_values(CONING, dt, duration,
                                                         min_subscribers=[1, 1, 1]))
    subs = graph.subscriptions
    graph.discovered(
        [(emulator.imu_pub, 1), (emulator.delta_pub, 1), (emulator.truth_pub, 1),
         (emulator.clock_pub, 1)],
        [(subs['imu/data_raw'], 1), (subs['imu/delta_angle'], 1),
         (subs['truth/orientation'], 1), (subs['/clock'], 1)])
    graph.start(emulator)
    got = graph.got
    graph.spin_until(lambda: emulator.finished and len(got['truth/orientation']) == steps + 1
                     and len(got['imu/delta_angle']) == steps
                     and len(got['imu/data_raw']) == steps)
    graph.spin_for(SETTLE_S)
    assert len(got['imu/data_raw']) == steps
    assert len(got['imu/delta_angle']) == steps
    assert len(got['truth/orientation']) == steps + 1
    assert emulator.status().published_tacts == steps

    stamps = START_NS + np.arange(steps + 1) * 10_000_000
    assert [_stamp(m) for m in got['truth/orientation']] == stamps.tolist()
    assert [_stamp(m) for m in got['imu/delta_angle']] == stamps[1:].tolist()
    assert [_stamp(m) for m in got['imu/data_raw']] == stamps[1:].tolist()

    # The same doubles as the core computes (the CDR carries them bit for bit).
    core = _core_stream(CONING, dt, duration)
    batch = core.batch(1, steps)
    assert np.array_equal([_vec(m.vector) for m in got['imu/delta_angle']], batch.increment)
    assert np.array_equal([_vec(m.angular_velocity) for m in got['imu/data_raw']], batch.rate)
    assert np.array_equal([_vec(m.linear_acceleration) for m in got['imu/data_raw']],
                          batch.specific_force)
    truth = got['truth/orientation']
    assert np.array_equal([_quat(m.quaternion) for m in truth[1:]], batch.truth)
    assert np.array_equal(_quat(truth[0].quaternion), core.initial_truth())
    # (x, y, z, w) order: coning's Λ has λ1 = 0 and λ0 = cos(α/2) constant.
    assert all(m.quaternion.x == 0.0 and m.quaternion.w == np.cos(0.15) for m in truth)
    assert {m.header.frame_id for m in got['imu/data_raw']} == {'imu_link'}
    assert {m.header.frame_id for m in truth} == {'odom'}

    # /clock in fast mode: model time, never ahead of what was published, ends at the end.
    clocks = [_stamp(m) for m in got['/clock']]
    assert clocks and clocks == sorted(clocks) and set(clocks) <= set(stamps.tolist())
    assert clocks[-1] == stamps[-1]


def _integrator_graph(graph, values: Dict[str, Any], emulator_values: Dict[str, Any]):
    integrator = graph.make(AttitudeIntegrator, values)
    emulator = graph.make(GyroEmulator, emulator_values)
    subs = graph.subscriptions
    graph.discovered(
        [(emulator.imu_pub, 1), (emulator.delta_pub, 1), (emulator.truth_pub, 2),
         (integrator.attitude_pub, 1), (integrator.imu_pub, 1)],
        [(subs['attitude/orientation'], 1), (subs['imu/data'], 1),
         (subs['truth/orientation'], 1)])
    graph.start(integrator)
    graph.start(emulator)
    return integrator, emulator


@pytest.mark.parametrize('algorithm', ['third_order', 'two_sample'])
def test_integrator_equals_the_core_batch(graph, algorithm):
    dt, duration = 0.01, 0.8
    steps = 80
    integrator, emulator = _integrator_graph(
        graph, {'algorithm': algorithm},
        _emulator_values(FIG3, dt, duration, min_subscribers=[1, 2, 2]))
    alg = make_algorithm(algorithm)
    updates = steps // alg.samples_per_update
    got = graph.got
    graph.spin_until(lambda: emulator.finished and len(got['attitude/orientation']) == updates
                     and len(got['imu/data']) == updates)
    graph.spin_until(lambda: any(
        kv.key == 'updates' and kv.value == str(updates)
        for m in got['attitude/status'] for kv in m.status[0].values), timeout_s=5.0)
    assert len(got['attitude/orientation']) == updates

    core = _core_stream(FIG3, dt, duration)
    expected = alg.integrate(core.batch(1, steps).increment, core.initial_truth())
    attitude = np.array([_quat(m.quaternion) for m in got['attitude/orientation']])
    assert np.all(np.abs(attitude - expected) <= _stepper_bound(updates))
    update_stamps = START_NS + np.arange(1, updates + 1) * alg.samples_per_update * 10_000_000
    assert [_stamp(m) for m in got['attitude/orientation']] == update_stamps.tolist()

    # imu/data: the update's Imu with the orientation filled (imu_filter_madgwick's output).
    imu = got['imu/data']
    assert [_stamp(m) for m in imu] == update_stamps.tolist()
    assert np.array_equal([_quat(m.orientation) for m in imu], attitude)
    assert all(m.linear_acceleration_covariance[0] == -1.0 for m in imu)

    status = {kv.key: kv.value for kv in got['attitude/status'][-1].status[0].values}
    assert status['algorithm'] == algorithm
    assert (status['first_stamps'], status['next_stamps']) == ('1', str(steps - 1))
    for key in ('gap_stamps', 'duplicate_stamps', 'reordered_stamps', 'restart_stamps',
                'realignments', 'missing_tacts'):
        assert status[key] == '0', key


def test_integrator_imu_input_uses_rate_times_stamp_interval(graph):
    # dt = 0.02 s: the integrator has no dt parameter, so only the stamps can tell it.
    dt, duration = 0.02, 1.2
    steps = 60
    integrator, emulator = _integrator_graph(
        graph, {'input': 'imu'}, _emulator_values(CONING, dt, duration,
                                                  min_subscribers=[2, 1, 2]))
    got = graph.got
    graph.spin_until(lambda: emulator.finished and len(got['attitude/orientation']) == steps
                     and len(got['imu/data']) == steps)
    graph.spin_for(SETTLE_S)
    assert len(got['attitude/orientation']) == steps

    raw = got['imu/data_raw']
    rate = np.array([_vec(m.angular_velocity) for m in raw])
    interval_s = np.diff([_stamp(m) for m in got['truth/orientation']]) * 1e-9
    core = _core_stream(CONING, dt, duration)
    expected = make_algorithm('third_order').integrate(rate * interval_s[:, None],
                                                       core.initial_truth())
    attitude = np.array([_quat(m.quaternion) for m in got['attitude/orientation']])
    assert np.all(np.abs(attitude - expected) <= _stepper_bound(steps))
    # ω·Δt is θ* to rounding (θ*/Δt·Δt), so the estimate is the delta-angle one to rounding.
    exact = make_algorithm('third_order').integrate(core.batch(1, steps).increment,
                                                    core.initial_truth())
    assert np.all(np.abs(attitude - exact) <= 2 * _stepper_bound(steps))

    # imu/data is the input Imu with the orientation filled in.
    out = got['imu/data']
    assert [_stamp(m) for m in out] == [_stamp(m) for m in raw]
    assert np.array_equal([_vec(m.angular_velocity) for m in out], rate)
    assert np.array_equal([_vec(m.linear_acceleration) for m in out],
                          [_vec(m.linear_acceleration) for m in raw])
    assert np.array_equal([_quat(m.orientation) for m in out], attitude)


@pytest.mark.parametrize('estimate_topic, estimate_type, frame', [
    ('attitude/orientation', 'QuaternionStamped', 'inertial'),
    ('imu/data', 'Imu', 'body'),
])
def test_three_nodes_drift_error_equals_the_core(graph, estimate_topic, estimate_type, frame):
    dt, duration = 0.01, 1.5
    steps = 150
    evaluator = graph.make(DriftEvaluator, {'estimate_topic': estimate_topic,
                                            'estimate_type': estimate_type, 'frame': frame})
    integrator = graph.make(AttitudeIntegrator, {})
    emulator = graph.make(GyroEmulator, _emulator_values(
        FIG3, dt, duration, min_subscribers=[1, 2, 3], flow_control_topic='drift/error',
        flow_control_window=40))
    subs = graph.subscriptions
    estimate_pub = (integrator.attitude_pub if estimate_type == 'QuaternionStamped'
                    else integrator.imu_pub)
    graph.discovered(
        [(emulator.imu_pub, 1), (emulator.delta_pub, 2), (emulator.truth_pub, 3),
         (estimate_pub, 2), (evaluator.error_pub, 2), (evaluator.status_pub, 1)],
        [(subs['attitude/orientation'], 1), (subs['imu/data'], 1), (subs['drift/error'], 1),
         (evaluator.subscriptions_by_topic[estimate_topic], 1)])
    for node in (evaluator, integrator, emulator):
        graph.start(node)
    got = graph.got

    def final_status() -> Dict[str, str]:
        for msg in reversed(got['drift/status']):
            values = {kv.key: kv.value for kv in msg.status[0].values}
            if values.get('matched') == str(steps):
                return values
        return {}
    graph.spin_until(lambda: emulator.finished and len(got['drift/error']) == steps)
    graph.spin_until(lambda: bool(final_status()), timeout_s=5.0)
    assert len(got['drift/error']) == steps

    truth = {_stamp(m): _quat(m.quaternion) for m in got['truth/orientation']}
    estimate = got[estimate_topic]
    q_est = np.array([_quat(m.orientation if estimate_type == 'Imu' else m.quaternion)
                      for m in estimate])
    q_ref = np.array([truth[_stamp(m)] for m in estimate])
    errors = np.array([_vec(m.vector) for m in got['drift/error']])
    stamps = [_stamp(m) for m in got['drift/error']]
    assert stamps == [_stamp(m) for m in estimate]
    assert {m.header.frame_id for m in got['drift/error']} == {frame}
    # The node calls error_vector per message; the same call on the same doubles here.
    expected = np.array([error_vector(a, b, frame) for a, b in zip(q_est, q_ref)])
    assert np.array_equal(errors, expected)
    # And from scratch: the core batch attitude against the model's truth. The estimate is
    # the batch's to 4ε per update (quaternion units); φ ≈ 2·(vector part of δΛ), so 2× that.
    core = _core_stream(FIG3, dt, duration)
    batch = core.batch(1, steps)
    q_batch = make_algorithm('third_order').integrate(batch.increment, core.initial_truth())
    scratch = error_vector(q_batch, batch.truth, frame)
    assert np.all(np.abs(errors - scratch) <= 2 * _stepper_bound(steps) + 4 * EPS * abs(scratch))

    status = final_status()
    for key in ('unmatched_truth', 'unmatched_estimate', 'restarts', 'missing_truth_tacts',
                'missing_estimate_tacts'):
        assert status[key] == '0', key
    # truth tact 0 has no estimate: it waits in the buffer (pending), it is not lost.
    assert status['pending_truth'] == '1' and status['pending_estimate'] == '0'
    assert status['segment_samples'] == str(steps)
    assert float(status['publishers truth/orientation']) == 1.0
    assert float(status['publishers ' + estimate_topic]) == 1.0
    norm = np.linalg.norm(errors, axis=1)
    assert float(status['max_error_rad']) == pytest.approx(norm.max(), rel=4 * EPS)
    t = (np.array(stamps) - stamps[0]) * 1e-9
    slope = drift_rate(t, errors)
    # Normal equations vs the core's line fit: both exact up to rounding of sums over n
    # samples of |φ|, i.e. n·ε·max|φ| per second of fit length.
    tolerance = steps * EPS * norm.max() / t[-1]
    for axis, value in zip('xyz', slope):
        assert abs(float(status[f'drift_rate_{axis}_rad_s']) - value) <= tolerance
    assert float(status['drift_rate_deg_h']) == pytest.approx(
        np.linalg.norm(slope) * RAD_S_TO_DEG_H, rel=1e-9, abs=tolerance * RAD_S_TO_DEG_H)


def test_bad_parameters_are_refused_at_start_and_at_run_time(graph):
    with pytest.raises(Refusal, match=r'^dt = -0\.1 is not allowed: must be a double in'):
        graph.make(GyroEmulator, {'dt': -0.1})
    with pytest.raises(Refusal, match=r"^algorithm = 'nope' is not allowed: must be one"):
        graph.make(AttitudeIntegrator, {'algorithm': 'nope'})
    with pytest.raises(ValueError, match=r"^bag_topics = 'x' is not allowed"):
        graph.make(DriftEvaluator, {'bag': '/tmp/never_written', 'bag_topics': ['x']})
    emulator = graph.make(GyroEmulator, {'clock': 'realtime', 'rate_factor': 1.0,
                                         'duration': 0.001, 'dt': 0.001})
    result = emulator.set_parameters([Parameter('rate_factor', value=0.0)])[0]
    assert not result.successful and 'rate_factor' in result.reason and '0.001' in result.reason
    assert emulator.get_parameter('rate_factor').value == 1.0
    assert emulator.set_parameters([Parameter('rate_factor', value=2.0)])[0].successful
    assert emulator.values['rate_factor'] == 2.0
    result = emulator.set_parameters([Parameter('dt', value=0.01)])[0]
    assert not result.successful and 'read-only' in result.reason


@pytest.mark.parametrize('module, node_class, values', [
    (gyro_emulator, GyroEmulator, {'clock': 'realtime', 'duration': 0.001}),
    (attitude_integrator, AttitudeIntegrator, {}),
    (drift_evaluator, DriftEvaluator, {}),
])
def test_every_parameter_is_declared_with_its_descriptor(graph, module, node_class, values):
    node = graph.make(node_class, values)
    for spec in module.SPECS:
        descriptor = node.describe_parameter(spec.name)
        assert descriptor.description == spec.description, spec.name
        assert descriptor.read_only == spec.read_only, spec.name
        if isinstance(spec.default, float) and spec.low is not None:
            assert descriptor.floating_point_range[0].from_value == spec.low, spec.name
        if spec.choices:
            assert descriptor.additional_constraints == spec.allowed(), spec.name
    builtin = {'use_sim_time', 'start_type_description_service'}
    assert {name for name in node._parameters if name not in builtin} == {
        spec.name for spec in module.SPECS}

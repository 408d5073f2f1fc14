"""
What only gyro_emulator needs: its IMU error and timing parameters, its start gate, its status.

``imu_errors:=FILE|PRESET`` loads an IMU description in any dialect (told by its content, or
by ``imu_format``) or a preset of config/imu (qref_ros.imu.files); the nested parameters
(``gyroscope.noise_density``, …, ``seed``, ``magnetic_field``) are declared from
``imu.files.imu_parameters()`` with descriptors, and those given override the file's values.
Neither given: an ideal sensor (docs/imu-errors.md).
``lever_arm`` given overrides the file's ``lever_arm``. The timing faults (``timing.<key>``,
imu.timing) come from the error file's ``timing:`` section and the ``timing.<key>`` parameters
given, seeded by ``seed``; none: every sample on time, once, stamped exactly. The status goes
out once a second on ``emulator/status`` and ``/diagnostics`` (``Reports``), on the steady
clock: the emulator is the source of model time, so it never runs on sim time.
"""
from __future__ import annotations

from dataclasses import asdict
import time
from typing import Any, Callable, Collection, List, Mapping, Optional, Tuple, Union

from qref_ros.checks import Refusal
from qref_ros.core.kinematics import check_lever_arm, LeverArm, NO_LEVER_ARM
from qref_ros.imu.files import (config_from_parameters, imu_parameters, load_imu_errors,
                                load_lever_arm, load_timing)
from qref_ros.imu.sensor_errors import ImuErrorConfig
from qref_ros.imu.timing import DESCRIPTIONS, timing_keys, TimingConfig, UNITS
from qref_ros.ros import topics
from qref_ros.ros.nodes.common import publisher
from qref_ros.ros.nodes.fast import FastLoop
from qref_ros.ros.nodes.parameters import Spec
from qref_ros.ros.nodes.realtime import RealtimeLoop
from qref_ros.stream.health import EmulatorHealth, Progress
from qref_ros.stream.pacing import StartPolicy
from qref_ros.stream.status import diagnostics_cdr, EmulatorStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

SOURCE = 'imu_errors'
LEVER_ARM = 'lever_arm'
FORMAT = 'imu_format'
WAIT_LOG_PERIOD_S = 3.0
REPORT_PERIOD_S = 1.0


class StartGate:
    """
    When tact 0 may go (a StartPolicy, settled), with what the emulator logs around it.

    While waiting, ``ready`` logs what is missing every WAIT_LOG_PERIOD_S. ``started`` keeps
    the start line and ``log_start`` says it once: in real time the node calls it from its
    1 Hz report, because the first log call in the publishing thread can take tens of
    milliseconds, and every tact of that time would go out late.
    """

    def __init__(self, policy: StartPolicy, log: Callable[[str], None]) -> None:
        self.policy, self.log = policy, log
        self.waiting_for = ''
        self._logged_at = 0.0
        self._ready_since: Optional[float] = None
        self._start_line = ''

    def ready(self, matched: Tuple[int, ...], flow_topic: str, flow_publishers: int) -> bool:
        """Whether tact 0 may go, given the matched subscriptions and flow-topic publishers."""
        self.waiting_for = self.policy.waiting_for(matched, flow_topic, flow_publishers)
        now = time.monotonic()
        if self.waiting_for and now - self._logged_at >= WAIT_LOG_PERIOD_S:
            self._logged_at = now
            self.log(f'waiting for {self.waiting_for} before tact 0')
        self._ready_since = None if self.waiting_for else (self._ready_since or now)
        return self._ready_since is not None and now - self._ready_since >= self.policy.settle_s

    def started(self, line: str) -> None:
        """Tact 0 went out: nothing is awaited any more; keep ``line`` for ``log_start``."""
        self.waiting_for, self._start_line = '', line

    def log_start(self) -> None:
        """Log the start line once (nothing before tact 0 or after the first call)."""
        if self._start_line:
            self.log(self._start_line)
            self._start_line = ''


def steady_clock() -> Clock:
    """Return the clock of the emulator's timers: steady, whatever use_sim_time says."""
    return Clock(clock_type=ClockType.STEADY_TIME)


class Reports:
    """
    The emulator's status at REPORT_PERIOD_S on emulator/status and /diagnostics.

    Judged by stream.health once per report; stamped with the system clock. ``close`` sends
    the last one (ERROR when stopped before the planned end) and lets subscribers take it.
    """

    def __init__(self, node: Node, status: Callable[..., EmulatorStatus],
                 on_tick: Callable[[], None]) -> None:
        self.node, self.status, self.on_tick = node, status, on_tick
        self.health = EmulatorHealth()
        self.status_pub = publisher(node, topics.EMULATOR_STATUS, topics.STATUS_DEPTH)
        self.diagnostics_pub = publisher(node, topics.DIAGNOSTICS, topics.STATUS_DEPTH)
        node.create_timer(REPORT_PERIOD_S, self.tick, clock=steady_clock())
        if node.get_parameter('use_sim_time').value:
            node.get_logger().warn('use_sim_time is true, but gyro_emulator is the source of '
                                   'model time (/clock in fast mode): it keeps to the wall clock')

    def publish(self, status: EmulatorStatus) -> None:
        """Publish ``status`` on both topics."""
        stamp = time.time_ns()
        self.status_pub.publish(status.cdr(stamp))
        self.diagnostics_pub.publish(diagnostics_cdr(
            stamp, [status.diagnostic(self.node.get_name())]))

    def tick(self) -> None:
        """Once a period: the caller's tick, then the judged status."""
        self.on_tick()
        self.publish(self.status(self.health))

    def close(self) -> EmulatorStatus:
        """Publish the closing status and return it (for the report file)."""
        status = self.status(self.health, stopping=True)
        if self.node.context.ok():
            self.publish(status)
        return status


def lever_arm_of(values: Mapping[str, Any], given: Collection[str]) -> LeverArm:
    """Return ``lever_arm`` when given, else the imu_errors file's, else the centre."""
    if LEVER_ARM in given:
        return check_lever_arm(list(values[LEVER_ARM]), LEVER_ARM)
    source = values.get(SOURCE, '')
    found = load_lever_arm(source) if source else None
    return found if found is not None else NO_LEVER_ARM


def imu_specs() -> List[Spec]:
    """Return ``imu_errors`` and every nested error parameter, generated from imu_config."""
    from qref_ros.imu.dialects import NAMES

    specs = [Spec(SOURCE, '', 'IMU error model: a description file (any dialect of '
                  'docs/imu-errors.md) or a preset (config/imu: ideal, adis16448, stim300, '
                  'tactical, consumer); empty and no <sensor>.<key> parameter given: an ideal '
                  'sensor'),
             Spec(FORMAT, '', "the dialect of imu_errors' file (empty: told by its content)",
                  choices=('',) + NAMES),
             Spec(LEVER_ARM, list(NO_LEVER_ARM), 'where the IMU sits from the rotation '
                  "centre, body axes, m (not given: the imu_errors file's lever_arm, else 0)")]
    for p in imu_parameters():
        specs.append(Spec(p.name, p.default, p.description, low=p.low, high=p.high,
                          lengths=p.lengths, choices=p.choices))
    return specs


def imu_error_config(values: Mapping[str, Any],
                     given: Collection[str]) -> Optional[ImuErrorConfig]:
    """
    Return the error model of the declared ``values``; None for an ideal sensor.

    ``given`` names the parameters set on the command line or in a parameter file: only they
    override the file's values. Raises ValueError naming the parameter as the user wrote it.
    """
    flat = {p.name: values[p.name] for p in imu_parameters() if p.name in given}
    source = values.get(SOURCE, '')
    if not source and set(flat) <= {'seed'}:  # a seed alone (of the timing faults) draws no errors
        return None
    base = None
    if source:
        try:
            base = load_imu_errors(source, dialect=values.get(FORMAT) or None)
        except ValueError as error:
            text = str(error)
            raise ValueError(f'{SOURCE}{text[3:]}' if text.startswith('imu ') else text) \
                from None
    return config_from_parameters(flat, base)


TIMING = 'timing.'
"""Prefix of the timing parameters."""
TIMING_LIMITS = {'stamp_jitter': (0.0, None), 'drop_probability': (0.0, 1.0),
                 'drop_burst_length': (0.0, None), 'duplicate_probability': (0.0, 1.0),
                 'burst_size': (1, None), 'delay': (0.0, None), 'clock_jump_at': (0.0, None)}
"""The ranges a descriptor can say; TimingConfig checks the rest (and these again)."""


def timing_specs() -> List[Spec]:
    """Return the ``timing.<key>`` parameters, generated from imu.timing."""
    specs = []
    for key, default in timing_keys():
        low, high = TIMING_LIMITS.get(key, (None, None))
        unit = f', {UNITS[key]}' if UNITS[key] else ''
        specs.append(Spec(TIMING + key, default, f'timing fault: {DESCRIPTIONS[key]}{unit}',
                          low=low, high=high))
    return specs


def timing_config(values: Mapping[str, Any], given: Collection[str]) -> Optional[TimingConfig]:
    """
    Return the timing faults of the declared ``values``; None when no fault is on.

    The error file's ``timing:`` section (``imu_errors``), then the ``timing.<key>``
    parameters given; seeded by ``seed`` when given, else by the file's seed. Raises a
    Refusal naming the parameter.
    """
    flat = {key: values[TIMING + key] for key, _ in timing_keys() if TIMING + key in given}
    source = values.get(SOURCE, '')
    base = load_timing(source, description=True) if source else None
    if base is None and not flat:
        return None
    seed = values['seed'] if 'seed' in given else base.seed if base else 0
    try:
        config = TimingConfig.from_mapping({**(base.to_mapping() if base else {}), **flat,
                                            'seed': seed})
    except Refusal as refused:
        raise refused.named({key: TIMING + key for key, _ in timing_keys()}) from None
    return None if config.is_ideal else config


def sensor_specs() -> List[Spec]:
    """Return the sensor's parameters: the IMU error model's and the timing faults'."""
    return imu_specs() + timing_specs()


def sensor_models(values: Mapping[str, Any], given: Collection[str]
                  ) -> Tuple[Optional[ImuErrorConfig], Optional[TimingConfig]]:
    """Return the IMU error model and the timing faults of the declared ``values``."""
    return imu_error_config(values, given), timing_config(values, given)


def timing_topics(timing: Optional[TimingConfig]) -> Tuple[str, ...]:
    """Topics published beside the sensor's with timing faults: imu/time_reference."""
    return () if timing is None else (topics.TIME_REFERENCE,)


def sensor_line(errors: Optional[ImuErrorConfig], timing: Optional[TimingConfig]) -> str:
    """Say in the configuration line what the sensor is."""
    return (f'sensor={"ideal" if errors is None else "with errors"}'
            + ('' if timing is None else ', timing faults on'))


def loop_status(loop: Union[FastLoop, RealtimeLoop], clock: str, finished: bool,
                waiting_for: str, health: Optional[EmulatorHealth] = None,
                stopping: bool = False, model: str = '') -> EmulatorStatus:
    """
    Return what emulator/status, /diagnostics and the report file carry, from the loop.

    With ``health`` the status is judged against the previous report (stream.health; call it
    once per report); ``stopping``: the node is closing.
    """
    started = loop.started_ns
    published = max(0, loop.next_index - 1)
    status = EmulatorStatus(clock, published, published + 1 if started else 0, finished,
                            (time.monotonic_ns() - started) * 1e-9 if started else 0.0,
                            waiting_for, model=model)
    status.lateness = loop.lateness.summary() if loop.lateness else {}
    status.scheduling = loop.scheduling
    faults = loop.core.faults
    if faults is not None:
        status.timing = asdict(faults.counts)
    if health is not None:
        progress = _progress(loop, stopping)
        judged = health.judge(progress)
        status.level, status.rate_hz = judged.level, judged.rate_hz
        status.summary = (f'waiting for {waiting_for}' if waiting_for and not started
                          else judged.message)
        status.late_tacts, status.expected_rate_hz = (progress.late_tacts,
                                                      progress.expected_rate_hz)
    return status


def _progress(loop: Union[FastLoop, RealtimeLoop], stopping: bool) -> Progress:
    """Where ``loop`` stands now, for stream.health."""
    now = time.monotonic_ns()
    done = loop.core.done(loop.next_index)
    last_sent = loop.last_sent
    if isinstance(loop, RealtimeLoop):
        schedule = loop.schedule
        overdue = (now - schedule.due_ns(loop.next_index * loop.core.dt_ns)
                   if schedule is not None and loop.next_index and not done else 0)
        expected = loop.rate_factor * 1e9 / loop.core.dt_ns
    else:
        overdue = now - last_sent[1] if loop.started_ns and not done else 0
        expected = 0.0
    return Progress(now, bool(loop.started_ns), bool(loop.started_ns) and done, last_sent,
                    loop.lateness.over_limit if loop.lateness else 0, overdue, expected,
                    loop.error or '', stopping)

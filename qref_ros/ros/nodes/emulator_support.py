"""
What only gyro_emulator needs: its IMU error and timing parameters, its start gate, its status.

``imu_errors:=FILE|PRESET`` loads an error file, a Kalibr imu.yaml or a preset of config/imu
(qref_ros.imu.files); the nested parameters (``gyroscope.noise_density``, …, ``seed``,
``magnetic_field``) are declared from ``imu.files.imu_parameters()`` with descriptors, and
those given override the file's values. Neither given: an ideal sensor (docs/imu-errors.md).
The timing faults (``timing.<key>``, imu.timing) come from the error file's ``timing:``
section and the ``timing.<key>`` parameters given, seeded by ``seed``; none: every sample on
time, once, stamped exactly.
"""
from __future__ import annotations

from dataclasses import asdict
import time
from typing import Any, Callable, Collection, List, Mapping, Optional, Tuple, Union

from qref_ros.checks import Refusal
from qref_ros.imu.files import (config_from_parameters, imu_parameters, load_imu_errors,
                                load_timing)
from qref_ros.imu.sensor_errors import ImuErrorConfig
from qref_ros.imu.timing import DESCRIPTIONS, timing_keys, TimingConfig, UNITS
from qref_ros.ros import topics
from qref_ros.ros.nodes.fast import FastLoop
from qref_ros.ros.nodes.parameters import Spec
from qref_ros.ros.nodes.realtime import RealtimeLoop
from qref_ros.stream.pacing import StartPolicy
from qref_ros.stream.status import EmulatorStatus

SOURCE = 'imu_errors'
WAIT_LOG_PERIOD_S = 3.0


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


def imu_specs() -> List[Spec]:
    """Return ``imu_errors`` and every nested error parameter, generated from imu_config."""
    specs = [Spec(SOURCE, '', 'IMU error model: an error file, a Kalibr imu.yaml or a preset '
                  '(config/imu: ideal, adis16448, stim300, tactical, consumer); empty and no '
                  '<sensor>.<key> parameter given: an ideal sensor')]
    for p in imu_parameters():
        specs.append(Spec(p.name, p.default, p.description, low=p.low, high=p.high))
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
            base = load_imu_errors(source)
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
    base = load_timing(source) if source else None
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
                waiting_for: str) -> EmulatorStatus:
    """Return what emulator/status and the report file carry, from the publishing loop."""
    started = loop.started_ns
    published = max(0, loop.next_index - 1)
    status = EmulatorStatus(clock, published, published + 1 if started else 0, finished,
                            (time.monotonic_ns() - started) * 1e-9 if started else 0.0,
                            waiting_for)
    status.lateness = loop.lateness.summary() if loop.lateness else {}
    status.scheduling = loop.scheduling
    faults = loop.core.faults
    if faults is not None:
        status.timing = asdict(faults.counts)
    return status

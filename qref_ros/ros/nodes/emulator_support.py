"""
What only gyro_emulator needs: its IMU error parameters, its start gate, its status.

``imu_errors:=FILE|PRESET`` loads an IMU description in any dialect (told by its content, or
by ``imu_format``) or a preset of config/imu (qref_ros.imu.files); the nested parameters
(``gyroscope.noise_density``, …, ``seed``, ``magnetic_field``) are declared from
``imu.files.imu_parameters()`` with descriptors, and those given override the file's values.
Neither given: an ideal sensor (docs/imu-errors.md).
"""
from __future__ import annotations

import time
from typing import Any, Callable, Collection, List, Mapping, Optional, Tuple, Union

from qref_ros.imu.files import config_from_parameters, imu_parameters, load_imu_errors
from qref_ros.imu.sensor_errors import ImuErrorConfig
from qref_ros.ros.nodes.fast import FastLoop
from qref_ros.ros.nodes.parameters import Spec
from qref_ros.ros.nodes.realtime import RealtimeLoop
from qref_ros.stream.pacing import StartPolicy
from qref_ros.stream.status import EmulatorStatus

SOURCE = 'imu_errors'
FORMAT = 'imu_format'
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
    from qref_ros.imu.dialects import NAMES

    specs = [Spec(SOURCE, '', 'IMU error model: a description file (any dialect of '
                  'docs/imu-errors.md) or a preset (config/imu: ideal, adis16448, stim300, '
                  'tactical, consumer); empty and no <sensor>.<key> parameter given: an ideal '
                  'sensor'),
             Spec(FORMAT, '', "the dialect of imu_errors' file (empty: told by its content)",
                  choices=('',) + NAMES)]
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
    if not source and not flat:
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
    return status

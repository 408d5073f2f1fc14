"""
What only gyro_emulator needs: its IMU error parameters, and its status from its loop.

``imu_errors:=FILE|PRESET`` loads an error file, a Kalibr imu.yaml or a preset of config/imu
(qref_ros.imu_config); the nested parameters (``gyroscope.noise_density``, …, ``seed``,
``magnetic_field``) are declared from ``imu_config.imu_parameters()`` with descriptors, and
those given override the file's values. Neither given: an ideal sensor (docs/imu-errors.md).
"""
from __future__ import annotations

import time
from typing import Any, Collection, List, Mapping, Optional, Union

from qref_ros.core.sensor_errors import ImuErrorConfig
from qref_ros.core.status import EmulatorStatus
from qref_ros.imu_config import config_from_parameters, imu_parameters, load_imu_errors
from qref_ros.nodes.fast import FastLoop
from qref_ros.nodes.parameters import Spec
from qref_ros.nodes.realtime import RealtimeLoop

SOURCE = 'imu_errors'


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
    if not source and not flat:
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

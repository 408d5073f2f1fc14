"""
The emulator's /diagnostics as a ROS tool reads it: levels change when it is slowed or stopped.

A real-time gyro_emulator at 100 Hz, unbounded; a probe on /diagnostics. The emulator process
is frozen (SIGSTOP) for longer than a second, as a starved machine would hold it, then
resumed: the tacts due meanwhile go out late (the absolute schedule), and its status turns
WARN (tacts late by more than one tact period) before it is OK again. A SIGINT before the end
of its run is a stop: its last status is ERROR.
"""
from __future__ import annotations

import os
import signal
import time
from typing import Dict, List

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from support import FIG3
from support.nodes import NodeProcess
from support.probe import Probe

pytestmark = pytest.mark.ros

NAME = 'gyro_emulator: imu stream'
FREEZE_S = 1.5
"""Longer than one report period, so the freeze falls into a window of its own."""
OK, WARN, ERROR = 0, 1, 2


def _level(status) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


@pytest.fixture
def emulator(domain, tmp_path):
    probe = Probe(domain, watch=False)
    seen: List[Dict[str, object]] = []

    def take(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == NAME:
                seen.append({'level': _level(status), 'message': status.message,
                             'hardware_id': status.hardware_id,
                             **{kv.key: kv.value for kv in status.values}})

    probe.node.create_subscription(DiagnosticArray, '/diagnostics', take, 100)
    node = NodeProcess('gyro_emulator', {**FIG3, 'dt': 0.01, 'clock': 'realtime',
                                         'start_on': 'now'}, domain, tmp_path)
    yield probe, node, seen
    node.stop()
    probe.close()


def _wait(probe: Probe, node: NodeProcess, seen: List[Dict[str, object]], since: int,
          condition, what: str, timeout: float = 15.0, running: bool = True) -> int:
    """
    Spin until a status after index ``since`` meets ``condition``; return its index.

    ``running``: fail as soon as the node has exited.
    """
    found: List[int] = []

    def met() -> bool:
        found[:] = [i for i in range(since, len(seen)) if condition(seen[i])][:1]
        return bool(found)

    probe.wait_for(met, timeout, f'a status {what} after {since}', [node] if running else ())
    return found[0]


def test_a_frozen_emulator_warns_then_recovers_and_a_stopped_one_is_an_error(emulator):
    probe, node, seen = emulator
    on_time = _wait(probe, node, seen, 0, lambda s: s['level'] == OK
                    and abs(float(s['rate_hz']) - 100.0) < 10.0, 'publishing at 100 Hz')
    assert seen[on_time]['hardware_id'] == 'qref_ros/precession'
    assert seen[on_time]['expected_rate_hz'] == '100.0'
    before = int(seen[on_time]['late_tacts'])  # a loaded machine may have made a few late
    os.kill(node.proc.pid, signal.SIGSTOP)
    time.sleep(FREEZE_S)  # the stimulus itself: the process is held, nothing to wait for
    os.kill(node.proc.pid, signal.SIGCONT)
    late = _wait(probe, node, seen, on_time + 1, lambda s: s['level'] == WARN,
                 'WARN after the freeze')
    assert int(seen[late]['late_tacts']) > before, seen[late]
    assert 'late by more than one tact period' in seen[late]['message']
    # Between: at most an ERROR "stalled" if a report ran before the overdue tacts went out.
    assert all(s['level'] == ERROR and s['message'].startswith('stalled')
               for s in seen[on_time + 1:late]), seen[on_time + 1:late]
    again = _wait(probe, node, seen, late + 1, lambda s: s['level'] == OK, 'OK again')
    # The overdue tacts may go out over two windows (late, or a catch-up rate): WARN both.
    assert all(s['level'] == WARN for s in seen[late:again]), seen[late:again]
    # Every tact due in the freeze went out late (≈ FREEZE_S·100 Hz); OK again with that
    # tally: late_tacts counts, the level judges the last window only.
    assert int(seen[again]['late_tacts']) - before >= 100, seen[again]
    node.signal(signal.SIGINT)
    stopped = _wait(probe, node, seen, again + 1, lambda s: s['level'] != OK, 'at the stop',
                    running=False)  # the node exits after its last status
    assert seen[stopped]['level'] == ERROR
    assert seen[stopped]['message'].startswith('stopped after'), seen[stopped]
    assert node.wait() == 0

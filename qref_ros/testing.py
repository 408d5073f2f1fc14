"""
Judge your own attitude estimator from your own pytest suite, over real DDS.

    from qref_ros.testing import hil_session

    def test_my_filter_keeps_the_tilt(tmp_path):
        with hil_session(bag=tmp_path / 'bag', duration=10.0, alignment='gravity') as session:
            filter_process = start_my_filter()          # publishes imu/data from imu/data_raw
            report = session.run()
        assert report.tilt_error_deg_max < 0.5

``session.run()`` waits for the estimator's publisher and sensor subscription, runs the exact
reference model through gyro_emulator (real time by default) and returns a qref_ros.runs.hil
HilReport: estimates, tilt and heading error, total error angle, drift rate, latency, and the
verdict against ``thresholds``. The ROS domain is the environment's (ROS_DOMAIN_ID); set one
of your test's own. ``qref hil`` is the same from the command line.
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Dict, Iterator, Optional

from qref_ros.runs.hil import HilOptions, HilReport, HilSession
from qref_ros.runs.settings import make_run

__all__ = ['HilReport', 'HilSession', 'hil_session']


@contextmanager
def hil_session(bag: Path, *, estimate_topic: str = 'imu/data', estimate_type: str = 'Imu',
                model: str = 'precession', params: Optional[Dict[str, float]] = None,
                dt: float = 0.01, duration: float = 10.0, alignment: str = 'gravity',
                clock: str = 'realtime', wait_s: float = 30.0,
                thresholds: Optional[Dict[str, float]] = None,
                overwrite: bool = False) -> Iterator[HilSession]:
    """Start the evaluator; yield the session whose ``run()`` judges your estimator."""
    options = HilOptions(estimate_topic=estimate_topic, estimate_type=estimate_type,
                         alignment=alignment, wait_s=wait_s, clock=clock, bag=Path(bag),
                         overwrite=overwrite, thresholds=dict(thresholds or {}))
    with HilSession(make_run(model, params, dt, duration), options) as session:
        yield session

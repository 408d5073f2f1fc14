"""
Judge your own attitude estimator from your own pytest suite, over real DDS: ``qref hil``.

    from qref_ros.testing import hil_session

    def test_my_filter_keeps_the_tilt(tmp_path):
        with hil_session(tmp_path / 'bag', duration=10.0, alignment='gravity',
                         imu='consumer', seed=1) as session:
            filter_process = start_my_filter()          # publishes imu/data from imu/data_raw
            report = session.run()
        assert report.passed, report.verdict()

``hil_session`` takes the options of ``qref hil`` under the same names (``--max-tilt-deg`` is
``thresholds={'max_tilt_deg': …}``, ``--rate-factor`` is ``rate_factor``) and checks them the
same way before anything starts (a Refusal, a ValueError, names the bad one). ``session.run()``
waits for the estimator's publisher and sensor subscription, runs the exact reference model
through gyro_emulator (real time by default) and returns the HilReport ``qref hil`` writes:
the tacts answered, the error figures, the latency, and the verdict against the thresholds
(``report.passed``, ``report.verdict()``). It raises HilFailed, whose message is the verdict,
when nothing could be judged (no estimator came). The ROS domain is the environment's
(ROS_DOMAIN_ID): give each test one of its own.
"""
from __future__ import annotations

import argparse
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping, Optional, Sequence, Union

from qref_ros.checks import named_path, Refusal
from qref_ros.cli.settings import option, resolve_imu, resolve_lever_arm, resolve_run
from qref_ros.core.algorithms import DEFAULT_ALGORITHM
from qref_ros.core.codes import FRAMES
from qref_ros.core.kinematics import check_lever_arm
from qref_ros.core.models import PARAMETERS
from qref_ros.imu.files import parameters_from_config
from qref_ros.imu.sensor_errors import ImuErrorConfig
from qref_ros.imu.timing import TimingConfig
from qref_ros.runs.hil import DEFAULT_THRESHOLDS, HilFailed, HilOptions, HilReport, HilSession
from qref_ros.runs.settings import DEFAULT_MODEL

__all__ = ['HilFailed', 'HilReport', 'HilSession', 'hil_session']

PathLike = Union[str, Path]


@contextmanager
def hil_session(bag: Optional[PathLike] = None, *, estimate_topic: str = 'imu/data',
                estimate_type: str = 'Imu', alignment: str = 'gravity', wait: float = 30.0,
                clock: str = 'realtime', rate_factor: float = 1.0,
                config: Optional[PathLike] = None, model: Optional[str] = None,
                params: Optional[Mapping[str, float]] = None, dt: Optional[float] = None,
                duration: Optional[float] = None, frame: Optional[str] = None,
                imu: Union[None, str, ImuErrorConfig] = None, seed: Optional[int] = None,
                lever_arm: Optional[Sequence[float]] = None,
                thresholds: Optional[Mapping[str, float]] = None,
                report: Optional[PathLike] = None, overwrite: bool = False,
                recorder_idle: bool = False,
                timing: Union[None, PathLike, Mapping[str, Any], TimingConfig] = None,
                play: Optional[PathLike] = None) -> Iterator[HilSession]:
    """
    Check everything, start the evaluator; yield the session whose ``run()`` judges yours.

    ``bag`` None: a fresh bag under out/ (as ``qref hil``). ``config``: a ROS 2 parameter file
    (a paper case: ``'paper_fig3'``); ``model``, ``params`` (k1 …), ``dt``, ``duration`` and
    ``frame`` override it; defaults as ``qref hil`` (Δt 0.01 s here, 10 s of model time).
    ``imu``: an error file, a preset name or an ImuErrorConfig; ``seed`` replaces its seed;
    ``lever_arm`` (x, y, z, m, body axes) places the IMU off the rotation centre.
    ``timing``: the sensor's timing faults, a file with a ``timing:`` section, that section
    as a mapping (``{'stamp_jitter': 2e-4, …}``) or a TimingConfig; seeded by ``seed``, else
    by the error model's seed, else its own. ``play``: a bag written by qref_ros played to the
    estimator instead of the emulator (its run description gives the model; not with
    ``imu``, ``timing`` or clock fast). ``thresholds`` add to (or replace) the default ones
    (DEFAULT_THRESHOLDS).
    """
    settings = _run_settings(config, model, params, dt, duration, frame)
    errors = _imu_errors(imu, seed, config, timing)
    faults = _timing(timing, seed if seed is not None else errors.seed if errors else None)
    mounting = _lever_arm(lever_arm, imu, config)
    names = {name: f'thresholds[{name!r}]' for name in (thresholds or {})}
    try:
        options = HilOptions(
            estimate_topic=estimate_topic, estimate_type=estimate_type, alignment=alignment,
            wait_s=wait, clock=clock, rate_factor=rate_factor,
            bag=None if bag is None else named_path('bag', str(bag)), overwrite=overwrite,
            thresholds={**DEFAULT_THRESHOLDS, **(thresholds or {})},
            report=None if report is None else named_path('report', str(report)),
            emulator_extra={**({} if errors is None else parameters_from_config(errors)),
                            **mounting},
            recorder_idle=recorder_idle, timing=faults,
            play=None if play is None else named_path('play', str(play)))
    except Refusal as refused:
        raise refused.named({**names, 'wait_s': 'wait'}) from None
    with HilSession(settings, options) as session:
        yield session


def _run_settings(config: Optional[PathLike], model: Optional[str],
                  params: Optional[Mapping[str, float]], dt: Optional[float],
                  duration: Optional[float], frame: Optional[str]) -> object:
    """Resolve the run as ``qref hil`` does (defaults < config < the values given)."""
    unknown = sorted(set(params or {}) - set(PARAMETERS))
    if unknown:
        raise Refusal(f'params[{unknown[0]!r}]',
                      rule=f'not a model parameter; they are {", ".join(PARAMETERS)}')
    args = argparse.Namespace(
        config=None if config is None else str(config), model=model, dt=dt, duration=duration,
        frame=frame, algorithm=None, normalize=None, **dict.fromkeys(PARAMETERS))
    for name, value in (params or {}).items():
        setattr(args, name, value)
    args.run_defaults = {'model': DEFAULT_MODEL, 'algorithm': DEFAULT_ALGORITHM, 'dt': 0.01,
                         'duration': 10.0, 'frame': FRAMES[0], 'normalize': False}
    try:
        return resolve_run(args, stamped=True)
    except Refusal as refused:
        spelled = {option(name): f'params[{name!r}]' for name in PARAMETERS}
        spelled.update({option(name): name for name in ('model', 'dt', 'duration', 'frame')})
        raise refused.named(spelled) from None


def _timing(timing: Union[None, PathLike, Mapping[str, Any], TimingConfig],
            seed: Optional[int]) -> Optional[TimingConfig]:
    """Return the timing faults given (None when none is on), seeded as ``hil_session`` says."""
    from qref_ros.imu.files import load_timing

    if timing is None:
        return None
    if isinstance(timing, TimingConfig):
        config: Optional[TimingConfig] = timing
    elif isinstance(timing, Mapping):
        try:
            config = TimingConfig.from_mapping(timing)
        except Refusal as refused:
            raise refused.named({key: f'timing[{key!r}]' for key in timing}) from None
    else:
        config = load_timing(named_path('timing', str(timing)))
        if config is None:
            raise Refusal('timing', str(timing), 'the file has no timing: section')
    if config is None or config.is_ideal:
        return None
    return config if seed is None else config.with_seed(seed)


def _lever_arm(lever_arm: Optional[Sequence[float]], imu: Union[None, str, ImuErrorConfig],
               config: Optional[PathLike]) -> Mapping[str, object]:
    """Return the emulator's ``lever_arm``: the one given, else the error file's (none: {})."""
    if lever_arm is not None:
        found = check_lever_arm(list(lever_arm), 'lever_arm')
    else:
        found = resolve_lever_arm(argparse.Namespace(
            lever_arm=None, imu=imu if isinstance(imu, str) else None,
            config=None if config is None else str(config)))
    return {'lever_arm': list(found)} if any(found) else {}


def _imu_errors(imu: Union[None, str, ImuErrorConfig], seed: Optional[int],
                config: Optional[PathLike], timing: object) -> Optional[ImuErrorConfig]:
    """
    Return the sensor's error model: ``imu`` itself, or what its file or preset says.

    ``seed`` without an error model is allowed when ``timing`` is given (it seeds the faults).
    """
    if isinstance(imu, ImuErrorConfig):
        return imu if seed is None else imu.with_seed(seed)
    args = argparse.Namespace(imu=imu, seed=seed, timing=timing,
                              config=None if config is None else str(config))
    try:
        return resolve_imu(args)
    except Refusal as refused:
        raise refused.named({'--imu': 'imu', '--seed': 'seed'}) from None

"""
Parameter sweeps: grids of values, the cases of their product, one pure function per case.

A case is a model with its parameters, an algorithm, Δt, span and error frame. ``run_case``
turns it into results by ``run_experiment`` alone (the call ``qref eval`` makes), so a case's
results depend only on its parameters, not on the process or machine that ran it. A grid is
``START:STOP:NUM`` (NUM values from START to STOP inclusive, ``numpy.linspace``) or a comma
list. This module imports no executor library; qref_ros.studies.engine provides the executors.
"""
from __future__ import annotations

from concurrent.futures import as_completed, Executor, Future
from dataclasses import dataclass
import itertools
import math
from typing import Callable, Dict, List, Mapping, Sequence, Tuple

import numpy as np
from qref_ros.checks import Refusal, refuse
from qref_ros.core.algorithms import ALGORITHMS, make_algorithm
from qref_ros.core.drift import check_frame, growth_ratio
from qref_ros.core.experiment import check_run_length, run_experiment
from qref_ros.core.models import make_model, model_entry, PARAMETERS, ReferenceModel

GRID_NAMES: Tuple[str, ...] = (*(name for name in PARAMETERS if name != 'eta'), 'dt')
"""Settings a sweep may vary; η follows ξ as +√(1 − ξ²)."""

DERIVED_ETA = 'eta'
GRID_RULE = 'must be START:STOP:NUM (NUM >= 1 values, STOP >= START) or a comma list of numbers'
MAX_CASES = 1_000_000
"""Most cases one sweep may have."""

RATE_SAMPLES = 4097
"""|ω| is sampled at most this many times over a run for ``max_rate_rad_s``."""

PARAMETER_COLUMNS: Tuple[str, ...] = ('model', *PARAMETERS, 'algorithm', 'dt', 'duration',
                                      'frame', 'normalize')
RESULT_COLUMNS: Tuple[str, ...] = ('drift_rate_deg_h', 'drift_rate_x', 'drift_rate_y',
                                   'drift_rate_z', 'harmonic_amplitude_rad', 'max_error_rad',
                                   'growth_ratio', 'max_rate_rad_s')
COLUMNS = PARAMETER_COLUMNS + RESULT_COLUMNS
"""Columns of results.csv: the case's parameters, then its results (drift_rate_x/y/z rad/s)."""


@dataclass(frozen=True)
class Case:
    """One run of a sweep: everything its results depend on."""

    model: str
    params: Tuple[Tuple[str, float], ...]
    """(name, value) of every model parameter, in the model's order."""
    algorithm: str
    dt: float
    duration: float
    frame: str = 'inertial'
    normalize: bool = False

    def reference_model(self) -> ReferenceModel:
        """Return the case's model."""
        return make_model(self.model, **dict(self.params))

    def cells(self) -> Tuple[str, ...]:
        """Return the parameter columns as written in results.csv (floats by repr)."""
        params = dict(self.params)
        return (self.model, *(repr(params[n]) if n in params else '' for n in PARAMETERS),
                self.algorithm, repr(self.dt), repr(self.duration), self.frame,
                'true' if self.normalize else 'false')


@dataclass(frozen=True)
class CaseResult:
    """What a case gives: the drift summary's numbers, the growth ratio and the peak rate."""

    drift_rate_deg_h: float
    drift_rate_rad_s: Tuple[float, float, float]
    harmonic_amplitude_rad: float
    max_error_rad: float
    growth_ratio: float
    max_rate_rad_s: float

    def cells(self) -> Tuple[str, ...]:
        """Return the result columns as written in results.csv (repr of each float)."""
        return tuple(repr(v) for v in (self.drift_rate_deg_h, *self.drift_rate_rad_s,
                                       self.harmonic_amplitude_rad, self.max_error_rad,
                                       self.growth_ratio, self.max_rate_rad_s))


def peak_rate(model: ReferenceModel, duration: float) -> float:
    """
    Largest |ω(t)| over [0, duration], rad/s, sampled at RATE_SAMPLES evenly spaced instants.

    Runs of fewer steps are sampled more finely than their tacts; the value never exceeds
    ``model.harmonics.rate_bound()`` (where the model has harmonics).
    """
    t = np.linspace(0.0, float(duration), RATE_SAMPLES)
    return float(np.max(np.linalg.norm(model.angular_velocity(t), axis=-1)))


def run_case(case: Case) -> CaseResult:
    """Run one case: ``run_experiment`` exactly as ``qref eval`` calls it, then the peak rate."""
    model = case.reference_model()
    algorithm = make_algorithm(case.algorithm, normalize=case.normalize)
    s = run_experiment(model, algorithm, case.dt, case.duration, frame=case.frame).summary
    return CaseResult(s.drift_rate_deg_h, s.drift_rate_rad_s, s.harmonic_amplitude_rad,
                      s.max_error_rad, growth_ratio(s), peak_rate(model, case.duration))


def run_cases(cases: Sequence[Case]) -> List[CaseResult]:
    """Run a batch of cases in order (one task of an executor)."""
    return [run_case(case) for case in cases]


def _grid_number(name: str, text: str, whole: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise refuse(name, whole, GRID_RULE) from None
    if not math.isfinite(value):
        raise refuse(name, whole, 'values must be finite numbers')
    return value


def parse_grid(name: str, text: str) -> Tuple[float, ...]:
    """Return the values of a grid option ``name`` (e.g. '--k1'); ValueError if bad or empty."""
    parts = text.split(':')
    if len(parts) == 3:
        start, stop = (_grid_number(name, p, text) for p in parts[:2])
        try:
            num = int(parts[2])
        except ValueError:
            raise refuse(name, text, 'NUM of START:STOP:NUM must be an integer >= 1') from None
        if num < 1:
            raise refuse(name, text, 'NUM of START:STOP:NUM must be an integer >= 1 (an empty '
                         'grid has no cases)')
        if num > 1 and stop < start:
            raise refuse(name, text, 'STOP of START:STOP:NUM must be >= START when NUM > 1')
        values = tuple(float(v) for v in np.linspace(start, stop, num))
    elif len(parts) == 1:
        items = [item.strip() for item in text.split(',')]
        if all(item == '' for item in items):
            raise refuse(name, text, f'an empty grid has no cases; {GRID_RULE}')
        if any(item == '' for item in items):
            raise refuse(name, text, f'a comma list may not have empty items; {GRID_RULE}')
        values = tuple(_grid_number(name, item, text) for item in items)
    else:
        raise refuse(name, text, GRID_RULE)
    if len(set(values)) != len(values):
        raise refuse(name, text, 'the values must be distinct (each case runs once)')
    return values


def parse_algorithms(text: str) -> Tuple[str, ...]:
    """Return the algorithms of a comma list, or all of the registry for 'all'."""
    if text.strip() == 'all':
        return tuple(ALGORITHMS)
    names = tuple(item.strip() for item in text.split(','))
    if all(name == '' for name in names):
        raise refuse('algorithm', text, 'an empty list has no cases; must be a comma list of '
                     f'{", ".join(ALGORITHMS)}, or all')
    for name in names:
        if name not in ALGORITHMS:
            raise refuse('algorithm', name, f'must be one of {", ".join(ALGORITHMS)} (or all)')
    if len(set(names)) != len(names):
        raise refuse('algorithm', text, 'the names must be distinct (each case runs once)')
    return names


def eta_of(xi: float) -> float:
    """η = +√(1 − ξ²) of a swept ξ."""
    return math.sqrt(max(0.0, 1.0 - xi * xi))


def grid_cases(model: str, params: Mapping[str, float], axes: Mapping[str, Sequence[float]],
               algorithms: Sequence[str], dt: float, duration: float,
               frame: str = 'inertial', normalize: bool = False) -> List[Case]:
    """
    Return the Cartesian product of the axes as cases, the last axis varying fastest.

    ``params`` and ``dt`` are the settings not swept; ``axes`` maps grid names (model
    parameters, 'dt') to their values; ξ on an axis sets η = +√(1 − ξ²). Every value is
    checked against its parameter's rule first; ValueError names the first bad one.
    """
    entry = model_entry(model)
    frame = check_frame(frame)
    for name in axes:
        if name != 'dt' and name not in entry.parameter_names:
            raise Refusal(name, rule=f'model {model!r} has no such parameter (its parameters '
                                     f'are {", ".join(entry.parameter_names)})')
        if name == DERIVED_ETA:
            raise ValueError('eta is not swept: sweeping xi sets eta = +sqrt(1 - xi²)')
    for name, values in axes.items():
        if name != 'dt':
            for value in values:
                PARAMETERS[name].check(value)
    dts = tuple(axes.get('dt', (dt,)))
    for step in dts:
        for algorithm in algorithms:
            check_run_length(algorithm, step, duration)
    model_axes = [name for name in entry.parameter_names if name in axes]
    count = math.prod(len(axes[name]) for name in model_axes) * len(algorithms) * len(dts)
    if count > MAX_CASES:
        raise ValueError(f'the grid has {count:,} cases; at most {MAX_CASES:,} are allowed in '
                         'one sweep')
    cases = []
    for values in itertools.product(*(axes[name] for name in model_axes), algorithms, dts):
        chosen: Dict[str, float] = dict(zip(model_axes, values))
        if 'xi' in chosen:
            chosen[DERIVED_ETA] = eta_of(chosen['xi'])
        merged = {name: float(chosen.get(name, params[name])) for name in entry.parameter_names}
        cases.append(Case(model, tuple(merged.items()), str(values[-2]), float(values[-1]),
                          float(duration), frame, bool(normalize)))
    if cases:
        cases[0].reference_model()  # the settings not swept, with the first of each axis
    return cases


RowsDone = Callable[[Sequence[Tuple[Case, CaseResult]]], None]
"""Called with each finished batch of (case, result), in the order batches finish."""


def run_sweep(cases: Sequence[Case], executor: Executor, rows_done: RowsDone,
              batch_size: int = 1) -> None:
    """
    Run ``cases`` on ``executor`` in batches; report each batch as it finishes.

    Pending batches are cancelled if this is interrupted (a signal) or a case fails.
    """
    futures: Dict[Future, Sequence[Case]] = {}
    try:
        for first in range(0, len(cases), batch_size):
            batch = list(cases[first:first + batch_size])
            futures[executor.submit(run_cases, batch)] = batch
        for future in as_completed(futures):
            rows_done(list(zip(futures[future], future.result())))
    finally:
        for future in futures:
            future.cancel()


def batch_size_for(cases: int, workers: int, per_worker: int = 8, largest: int = 16) -> int:
    """Cases per task: about ``per_worker`` tasks per worker, at most ``largest`` cases each."""
    return max(1, min(largest, cases // max(1, workers * per_worker)))

"""
The worst motion of the precession family (3) for one algorithm: the largest drift rate.

Over a box of (k1, k2, k3, ξ), η = +√(1 − ξ²), SciPy's differential evolution maximises the
drift rate in deg/h (it minimises −drift), its generations evaluated through an executor's
``map`` (``updating='deferred'``), then a bounded Nelder–Mead refinement starts from the best
member. Every evaluation is studies.sweep.run_case of the case, so the answer depends only on the
settings and the seed, not on where the cases ran. The first population is a seeded Latin
hypercube whose first members are the given starting points (the paper's cases inside the box),
so the answer is at least as bad as each of them.

Cases that break a bound get a positive objective, worse than any admissible case (whose
objective is ≤ 0), growing with the excess: |ω| above ``max_rate_rad_s`` anywhere in the run,
or a max error above 0.9π, where φ wraps and the LS drift fit means nothing.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from qref_ros.checks import refuse
from qref_ros.core.drift import WRAP_WARNING_RAD
from qref_ros.core.models import MODELS
from qref_ros.studies.sweep import Case, CaseResult, eta_of, run_case

MODEL = 'precession'
SEARCH_NAMES: Tuple[str, ...] = ('k1', 'k2', 'k3', 'xi')
DEFAULT_BOUNDS: Mapping[str, Tuple[float, float]] = {
    'k1': (-0.03, 0.03), 'k2': (-0.05, 0.05), 'k3': (-0.05, 0.05), 'xi': (-1.0, 1.0)}
"""A box holding the paper's four cases (|k| ≤ 0.045 rad/s, 0 ≤ ξ ≤ 40/41)."""

POPULATION_PER_DIMENSION = 10
REFINE_SHARE = 0.2
"""Share of the evaluations kept for the local refinement."""
PENALTY = 1.0
"""Objective of a case at a bound; more beyond it (admissible cases have −drift ≤ 0)."""

Map = Callable[[Callable[[np.ndarray], float], Iterable[np.ndarray]], Iterable[float]]
"""map(function, points): an executor's map, or the built-in one."""

BOUNDS_RULE = 'must be NAME=LO:HI pairs joined by commas, NAME one of k1, k2, k3, xi'


def parse_bounds(text: str) -> Dict[str, Tuple[float, float]]:
    """Return the box of ``--bounds`` (missing names keep their defaults); ValueError if bad."""
    bounds = dict(DEFAULT_BOUNDS)
    seen = set()
    for item in text.split(','):
        name, equals, interval = item.strip().partition('=')
        name = name.strip()
        parts = interval.split(':')
        if not equals or name not in SEARCH_NAMES or len(parts) != 2 or name in seen:
            raise refuse('bounds', text, BOUNDS_RULE + ', each at most once')
        seen.add(name)
        try:
            low, high = (float(p) for p in parts)
        except ValueError:
            raise refuse('bounds', text, f'{name}: LO and HI must be numbers') from None
        parameter = MODELS[MODEL].parameters[MODELS[MODEL].parameter_names.index(name)]
        for value in (low, high):
            parameter.check(value)
        if not low <= high:
            raise refuse('bounds', text, f'{name}: LO must be <= HI')
        bounds[name] = (low, high)
    return bounds


@dataclass(frozen=True)
class Objective:
    """−drift rate of a point of the box (k1, k2, k3, ξ order of ``names``), or a penalty."""

    names: Tuple[str, ...]
    """The parameters that vary, in the order of a point's coordinates."""
    fixed: Tuple[Tuple[str, float], ...]
    """The box's parameters of zero width, held at their value."""
    algorithm: str
    dt: float
    duration: float
    max_rate_rad_s: Optional[float] = None

    def case(self, point: Sequence[float]) -> Case:
        """Return the precession case of a point, η = +√(1 − ξ²)."""
        values = {**dict(self.fixed), **{n: float(x) for n, x in zip(self.names, point)}}
        values['eta'] = eta_of(values['xi'])
        params = tuple((name, values[name]) for name in MODELS[MODEL].parameter_names)
        return Case(MODEL, params, self.algorithm, self.dt, self.duration)

    def value(self, result: CaseResult) -> float:
        """Return −drift (deg/h) of an admissible result, else PENALTY plus the excess."""
        excess = 0.0
        if self.max_rate_rad_s is not None and result.max_rate_rad_s > self.max_rate_rad_s:
            excess += result.max_rate_rad_s / self.max_rate_rad_s - 1.0
        if result.max_error_rad > WRAP_WARNING_RAD:
            excess += result.max_error_rad / WRAP_WARNING_RAD - 1.0
        if excess > 0.0 or not math.isfinite(result.drift_rate_deg_h):
            return PENALTY + excess
        return -result.drift_rate_deg_h

    def admissible(self, result: CaseResult) -> bool:
        """Return whether a result keeps within the rate bound and away from the wrap."""
        return self.value(result) <= 0.0

    def exclusion(self, result: CaseResult) -> Optional[str]:
        """
        Return why a result is not admissible, None when it is.

        ``'rate'``: |ω| above ``max_rate_rad_s`` somewhere in the run; ``'wrap'``: a max error
        above WRAP_WARNING_RAD (0.9π); ``'nonfinite'``: a drift rate that is not finite. The
        first that applies, in that order.
        """
        if self.max_rate_rad_s is not None and result.max_rate_rad_s > self.max_rate_rad_s:
            return 'rate'
        if result.max_error_rad > WRAP_WARNING_RAD:
            return 'wrap'
        if not math.isfinite(result.drift_rate_deg_h):
            return 'nonfinite'
        return None

    def __call__(self, point: np.ndarray) -> float:
        """Run the point's case and return its objective."""
        return self.value(run_case(self.case(point)))


@dataclass(frozen=True)
class Search:
    """How the search went: the best point, its objective and the evaluations it took."""

    point: Tuple[float, ...]
    value: float
    evaluations: int
    generations: int


Progress = Callable[[int, int], None]
"""progress(evaluations done, max_evaluations)."""


class _CountingMap:
    """An executor's map that counts the points it evaluated (and reports progress)."""

    def __init__(self, map_fn: Map, total: int, progress: Optional[Progress]) -> None:
        self.map_fn = map_fn
        self.total = total
        self.progress = progress
        self.count = 0

    def __call__(self, function: Callable[[np.ndarray], float],
                 points: Iterable[np.ndarray]) -> List[float]:
        items = list(points)
        values = list(self.map_fn(function, items))
        self.count += len(items)
        if self.progress is not None:
            self.progress(self.count, self.total)
        return values


def plan(free: int, max_evaluations: int) -> Tuple[int, int, int]:
    """Return (population, generations, refinement evaluations) for a budget; ValueError."""
    population = max(5, POPULATION_PER_DIMENSION * free)
    refine = int(REFINE_SHARE * max_evaluations)
    generations = (max_evaluations - refine - 1) // population - 1
    if generations < 1 or refine < free + 1:
        least = math.ceil((2 * population + 1) / (1.0 - REFINE_SHARE)) + 1
        raise refuse('max_evaluations', max_evaluations, f'must be >= {least} for {free} free '
                     f'parameters (two generations of {population}, the refinement and the '
                     'final evaluation)')
    return population, generations, refine


def first_population(bounds: np.ndarray, population: int, seed: int,
                     starts: Sequence[Sequence[float]]) -> np.ndarray:
    """Return a seeded Latin hypercube over ``bounds`` (d, 2), its first members ``starts``."""
    from scipy.stats import qmc

    unit = qmc.LatinHypercube(d=bounds.shape[0], rng=np.random.default_rng(seed)).random(
        population)
    points = bounds[:, 0] + unit * (bounds[:, 1] - bounds[:, 0])
    for row, start in enumerate(starts[:population]):
        points[row] = start
    return points


@dataclass(frozen=True)
class Refinement:
    """Nelder–Mead within a box from a start, run in one process: one task of an executor."""

    objective: Objective
    box: Tuple[Tuple[float, float], ...]
    max_evaluations: int

    def __call__(self, start: Sequence[float]) -> Tuple[Tuple[float, ...], float, int]:
        """Return the best point, its objective and the evaluations made."""
        from scipy.optimize import minimize

        low, high = np.array(self.box).T
        x0 = np.asarray(start, dtype=float)
        width = high - low
        steps = np.where(x0 + 0.05 * width <= high, 0.05, -0.05) * width  # inside the box
        simplex = np.vstack([x0, x0 + np.diag(steps)])
        used = 0

        def one(point: np.ndarray) -> float:
            nonlocal used
            used += 1
            return self.objective(np.clip(point, low, high))

        result = minimize(one, x0, method='Nelder-Mead', bounds=self.box,
                          options={'maxfev': self.max_evaluations, 'initial_simplex': simplex,
                                   'xatol': 1e-9, 'fatol': 0.0})
        return (tuple(float(x) for x in np.clip(result.x, low, high)), float(result.fun),
                used)


def search(objective: Objective, bounds: Mapping[str, Tuple[float, float]], seed: int,
           max_evaluations: int, map_fn: Map = map,
           starts: Sequence[Sequence[float]] = (), progress: Optional[Progress] = None
           ) -> Search:
    """
    Minimise ``objective`` over its names' ``bounds``: differential evolution, then Nelder–Mead.

    Each generation is one ``map_fn`` call; the refinement is one task of it (its evaluations
    are serial, so they run where the task runs). At most ``max_evaluations`` - 1 evaluations
    (one is left for the caller's final run of the answer); ``starts`` join the first
    population.
    """
    from scipy.optimize import differential_evolution

    box = np.array([bounds[name] for name in objective.names], dtype=float)
    population, generations, _ = plan(len(objective.names), max_evaluations)
    counting = _CountingMap(map_fn, max_evaluations, progress)
    init = first_population(box, population, seed, starts)
    evolved = differential_evolution(
        objective, [tuple(b) for b in box], maxiter=generations, init=init, rng=seed,
        updating='deferred', workers=counting, polish=False, tol=1e-3)
    best_point = tuple(float(x) for x in evolved.x)
    best_value = float(evolved.fun)
    budget = max_evaluations - counting.count - 1  # the final evaluation of the answer
    refine = Refinement(objective, tuple((float(lo), float(hi)) for lo, hi in box), budget)
    point, value, used = list(map_fn(refine, [best_point]))[0]
    counting.count += used
    if progress is not None:
        progress(counting.count, max_evaluations)
    if value < best_value:
        best_point, best_value = point, value
    return Search(best_point, best_value, counting.count, int(evolved.nit))

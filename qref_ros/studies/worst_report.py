"""
The worst motion beside the paper's four cases: what ``qref worst`` and summary.md report.

The search (studies.worst) starts from the paper's cases that lie in the box (η's sign aside: the
case with −η is the same motion seen in body axes turned by π about z, so its drift is the
same; figure 6's case has η = −9/41) and evaluates every paper case the same way after it.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from qref_ros.checks import refuse
from qref_ros.core.algorithms import ALGORITHMS
from qref_ros.core.drift import WRAP_WARNING_RAD
from qref_ros.core.experiment import check_run_length
from qref_ros.studies.paper import paper_cases
from qref_ros.studies.sweep import Case, CaseResult, run_case
from qref_ros.studies.worst import (Map, MODEL, Objective, plan, Progress, Search, search,
                                    SEARCH_NAMES)


@dataclass(frozen=True)
class WorstSettings:
    """What a worst-case search depends on (with the seed, all of its answer)."""

    algorithm: str
    dt: float
    duration: float
    bounds: Mapping[str, Tuple[float, float]]
    max_rate_rad_s: Optional[float]
    seed: int
    max_evaluations: int

    def objective(self) -> Objective:
        """Return the objective: the box's parameters of non-zero width vary."""
        names = tuple(n for n in SEARCH_NAMES if self.bounds[n][0] < self.bounds[n][1])
        fixed = tuple((n, self.bounds[n][0]) for n in SEARCH_NAMES if n not in names)
        return Objective(names, fixed, self.algorithm, float(self.dt), float(self.duration),
                         self.max_rate_rad_s)

    def check(self) -> None:
        """Refuse bad settings (ValueError naming the option) before any run."""
        if self.algorithm not in ALGORITHMS:
            raise refuse('algorithm', self.algorithm, f'must be one of {", ".join(ALGORITHMS)}')
        check_run_length(self.algorithm, self.dt, self.duration)
        free = len(self.objective().names)
        if not free:
            raise refuse('bounds', {k: list(v) for k, v in self.bounds.items()},
                         'at least one of k1, k2, k3, xi must have LO < HI')
        plan(free, self.max_evaluations)


def _inside(params: Mapping[str, float], bounds: Mapping[str, Tuple[float, float]]) -> bool:
    return all(lo <= params[name] <= hi for name, (lo, hi) in bounds.items())


def _summary(result: CaseResult) -> Dict[str, Any]:
    return {'drift_rate_deg_h': result.drift_rate_deg_h,
            'harmonic_amplitude_rad': result.harmonic_amplitude_rad,
            'growth_ratio': result.growth_ratio, 'max_error_rad': result.max_error_rad,
            'max_rate_rad_s': result.max_rate_rad_s}


EXCLUSIONS: Tuple[str, ...] = ('box', 'rate', 'wrap', 'nonfinite')
"""Why a case is excluded (``excluded_by``), the first that applies in this order."""


def excluded_by(inside: bool, objective: Objective, result: CaseResult) -> Optional[str]:
    """
    Return why a case is excluded from the search's answer, None when it is not.

    ``'box'``: its parameters lie outside the box searched; else Objective.exclusion's reason:
    ``'rate'`` (|ω| above ``--max-rate``), ``'wrap'`` (max error above 0.9π) or
    ``'nonfinite'`` (a drift rate that is not finite).
    """
    return 'box' if not inside else objective.exclusion(result)


def exclusion_text(reason: Optional[str], max_rate: Optional[float]) -> str:
    """Return a case's ``excluded_by`` in words ('' for None), with no ``|`` (a table cell's)."""
    if reason is None:
        return ''
    return {'box': 'outside the box',
            'rate': f'excluded by the rate bound: peak rate above {max_rate or 0.0:g} rad/s',
            'wrap': f'excluded by the π-wrap rule: max error above '
                    f'{WRAP_WARNING_RAD / math.pi:.1f}π',
            'nonfinite': 'excluded: drift rate not finite'}[reason]


def find_worst(settings: WorstSettings, map_fn: Map = map,
               progress: Optional[Progress] = None) -> Dict[str, Any]:
    """
    Search for the worst motion and evaluate the paper's cases; return the report.

    Keys: ``worst`` (k1, k2, k3, xi, eta, drift_rate_deg_h, harmonic_amplitude_rad,
    growth_ratio, max_error_rad, max_rate_rad_s, admissible, excluded_by), ``evaluations``
    (runs of the search, the final run of the answer included), ``generations``,
    ``paper_cases`` (figure 5–8, parameters, the same results, inside_bounds, admissible,
    excluded_by, worst_to_case) and the settings. ``excluded_by`` is None or one of
    EXCLUSIONS (``excluded_by``). ``map_fn`` is an executor's map (default: this process,
    one case at a time).
    """
    settings.check()
    objective = settings.objective()
    cases = [c for c in paper_cases() if c.model_name == MODEL]
    inside = [_inside(c.params, settings.bounds) for c in cases]
    starts = [tuple(c.params[n] for n in objective.names) for c, ok in zip(cases, inside) if ok]
    found: Search = search(objective, settings.bounds, settings.seed, settings.max_evaluations,
                           map_fn, starts, progress)
    worst_case = objective.case(found.point)
    paper = [Case(MODEL, tuple(c.params.items()), settings.algorithm, objective.dt,
                  objective.duration) for c in cases]
    results: List[CaseResult] = list(map_fn(run_case, [worst_case, *paper]))
    worst = results[0]
    return {
        'worst': {**dict(worst_case.params), **_summary(worst),
                  'admissible': objective.admissible(worst),
                  'excluded_by': objective.exclusion(worst)},
        'evaluations': found.evaluations + 1, 'generations': found.generations,
        'paper_cases': [
            {'figure': c.figure + 4, **c.params, **_summary(r), 'inside_bounds': ok,
             'admissible': objective.admissible(r),
             'excluded_by': excluded_by(ok, objective, r),
             'worst_to_case': worst.drift_rate_deg_h / r.drift_rate_deg_h
             if r.drift_rate_deg_h > 0 else math.inf}
            for c, ok, r in zip(cases, inside, results[1:])],
        'algorithm': settings.algorithm, 'dt': objective.dt, 'duration': objective.duration,
        'bounds': {n: list(settings.bounds[n]) for n in SEARCH_NAMES},
        'max_rate': settings.max_rate_rad_s, 'seed': settings.seed,
        'max_evaluations': settings.max_evaluations}


def at_edges(report: Mapping[str, Any], share: float = 1e-3) -> Sequence[str]:
    """Return the names whose worst value lies within ``share`` of the box width of a bound."""
    names = []
    for name, (lo, hi) in report['bounds'].items():
        value = report['worst'][name]
        if hi > lo and min(value - lo, hi - value) <= share * (hi - lo):
            names.append(name)
    return names

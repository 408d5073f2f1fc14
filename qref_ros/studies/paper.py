"""
The paper's four cases (Plaksiy 2013, figures 1–8), the reproduction's settings and its table.

Figures 1–4 show the body rates of four parameter sets (config/paper_figN.yaml); figures 5–8
the drift error of the third-order algorithm (9), (10) on the same sets. The paper gives
neither Δt nor the span; ``DEFAULT_DT_S`` and ``DEFAULT_DURATION_S`` are the reproduction's
(why: the ``summary.md`` that ``qref figures`` writes). The growth ratio
|drift|·T / harmonic amplitude answers the paper's "growing or harmonic" (docs/studies.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

from qref_ros.config import find_config, load_parameter_file
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.drift import DriftSummary, growth_ratio
from qref_ros.core.experiment import run_experiment
from qref_ros.core.models import make_model, model_parameter_names, ReferenceModel

DEFAULT_DT_S = 0.1
"""Tact of the reproduction, s (why: summary.md)."""
DEFAULT_DURATION_S = 2000.0
"""Span, s: a few periods of the slowest rate harmonic (628 s)."""
PAPER_ALGORITHM = 'third_order'
GROWING_RATIO = 5.0
"""drift·T / harmonic amplitude above this: the error grows (drift dominates the plot)."""
HARMONIC_RATIO = 2.0
"""drift·T / harmonic amplitude below this: the error looks harmonic."""
PAPER_MAX_RATE_RAD_S = 0.04
"""Peak |ω| of the cases of figures 7 and 8: the rate bound of the worst-case search."""


@dataclass(frozen=True)
class PaperCase:
    """One parameter set of the paper: rate figure ``figure`` and drift figure ``figure + 4``."""

    figure: int
    model_name: str
    params: Dict[str, float]

    def model(self) -> ReferenceModel:
        """Return the reference model of this case."""
        return make_model(self.model_name, **self.params)

    def label(self) -> str:
        """Parameters as text, e.g. ``k1=-0.015, …, ξ=0.6, η=0.8``."""
        names = {'xi': 'ξ', 'eta': 'η'}
        return ', '.join(f'{names.get(k, k)}={v:.6g}' for k, v in self.params.items())


def paper_case(figure: int) -> PaperCase:
    """Return the case of paper figure 1–8 (5–8 reuse 1–4) from config/paper_figN.yaml."""
    number = (figure - 1) % 4 + 1
    values = load_parameter_file(find_config(f'paper_fig{number}.yaml'))
    name = str(values['model'])
    return PaperCase(number, name, {k: float(values[k]) for k in model_parameter_names(name)})


def paper_cases() -> List[PaperCase]:
    """Return the four cases of figures 1–4."""
    return [paper_case(figure) for figure in (1, 2, 3, 4)]


def verdict(summary: DriftSummary) -> str:
    """Return 'growing', 'harmonic' or 'mixed' from the growth ratio."""
    return ratio_verdict(growth_ratio(summary))


def ratio_verdict(ratio: float) -> str:
    """Return 'growing', 'harmonic' or 'mixed' for a growth ratio."""
    if ratio > GROWING_RATIO:
        return 'growing'
    return 'harmonic' if ratio < HARMONIC_RATIO else 'mixed'


@dataclass(frozen=True)
class TableRow:
    """Drift of one algorithm on one paper case."""

    case: PaperCase
    algorithm: str
    dt: float
    duration: float
    summary: DriftSummary


def drift_table(algorithms: Sequence[str], dt: float, duration: float,
                cases: Optional[Sequence[PaperCase]] = None) -> List[TableRow]:
    """Run every algorithm on every case; raise ValueError for bad dt or duration."""
    rows = []
    for case in cases or paper_cases():
        model = case.model()
        for name in algorithms:
            result = run_experiment(model, make_algorithm(name), dt, duration)
            rows.append(TableRow(case, name, dt, duration, result.summary))
    return rows

"""
What one run is: the model, the algorithm, the tact and the span, resolved and checked.

``qref eval``, ``record``, ``run`` and ``hil`` build it from their options (cli.settings), and
qref_ros.testing from Python values (``make_run``). ``Spelling`` remembers how the user gave
each setting, so a refusal found later (by a node's own check, in ``qref run``) names the
option or the --config key the user wrote.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Optional

from qref_ros.checks import Refusal, refuse
from qref_ros.core.algorithms import CoefficientAlgorithm, DEFAULT_ALGORITHM, make_algorithm
from qref_ros.core.codes import FRAMES
from qref_ros.core.drift import check_frame
from qref_ros.core.models import make_model, MODELS, ReferenceModel
from qref_ros.core.timegrid import steps_for, tact_ns

DEFAULT_MODEL = 'precession'


@dataclass(frozen=True)
class Spelling:
    """How the user gave each run setting: an option, a --config file, or not at all."""

    options: Dict[str, str] = field(default_factory=dict)
    """Setting → its option (``dt`` → ``--dt``), for every setting not from the file."""
    config: Optional[str] = None
    """The --config file, when one was given."""
    from_config: frozenset = frozenset()
    """Settings taken from the --config file."""

    def label(self, name: str) -> str:
        """Return how the user gives ``name``: ``--dt``, or ``dt`` when it came from the file."""
        return self.options.get(name, name)

    def error(self, error: ValueError) -> ValueError:
        """Return ``error`` naming its setting as the user gave it (an option, the file)."""
        if not isinstance(error, Refusal):
            return error
        if self.config is not None and error.name in self.from_config:
            return error.within(f'--config {self.config!r}')
        return error.named(self.options)


@dataclass(frozen=True)
class RunSettings:
    """Resolved and validated run options."""

    model_name: str
    params: Dict[str, float]
    model: ReferenceModel
    algorithm: CoefficientAlgorithm
    dt: float
    duration: float
    frame: str
    steps: int
    spelling: Spelling = field(default_factory=Spelling)
    """How each setting was given, to name it so in a later refusal (qref run's nodes)."""


def make_run(model: str = DEFAULT_MODEL, params: Optional[Dict[str, float]] = None,
             dt: float = 0.01, duration: float = 10.0, algorithm: str = DEFAULT_ALGORITHM,
             normalize: bool = False, frame: str = FRAMES[0]) -> RunSettings:
    """Build RunSettings from Python values (registry defaults for parameters not given)."""
    if model not in MODELS:
        raise refuse('model', model, f'must be one of {", ".join(MODELS)}')
    values = {**MODELS[model].defaults(), **(params or {})}
    built = make_model(model, **values)
    tact_ns(dt)
    return RunSettings(model, dict(built.params), built,
                       make_algorithm(algorithm, normalize=normalize), float(dt),
                       float(duration), check_frame(frame), steps_for(dt, duration))

"""
What only drift_evaluator needs besides its node: its parameters, its warnings, its bag's end.

qref run and qref hil check their evaluator's parameters with the same table before they start
it (runs.processes.check_nodes), so a bad value is refused before anything runs.
"""
from __future__ import annotations

from typing import Any, Dict, List, Optional, Tuple, TYPE_CHECKING

from qref_ros.checks import Refusal, refuse
from qref_ros.core.algorithms import ALGORITHMS
from qref_ros.core.reference import ALIGNMENTS
from qref_ros.ros import topics
from qref_ros.ros.nodes.parameters import qos_specs, Spec
from qref_ros.stream.processors.evaluator import REFERENCES

if TYPE_CHECKING:
    from qref_ros.bag.recorder import Recorder
    from qref_ros.core.description import RunDescription
    from qref_ros.stream.processors import EvaluatorCore
    from qref_ros.stream.status import EvaluatorStatus

SPECS: List[Spec] = [
    Spec('estimate_topic', topics.ATTITUDE, 'attitude estimate to judge'),
    Spec('estimate_type', 'QuaternionStamped', 'type of estimate_topic',
         choices=tuple(topics.ESTIMATE_TYPES)),
    Spec('truth_topic', topics.TRUTH, 'exact attitude (QuaternionStamped)'),
    Spec('frame', 'inertial', 'error frame: inertial (Λ_est ∘ Λ̃_ref) or body (Λ̃_ref ∘ Λ_est)',
         choices=('inertial', 'body')),
    Spec('reference', REFERENCES[0], 'truth of an estimate: auto (the truth message of its stamp '
         'on the tact grid, else the model at its own stamp), stamp, or model',
         choices=REFERENCES),
    Spec('alignment', ALIGNMENTS[0], 'estimate frame: none (ours), initial (the offset at the '
         'first estimate removed), gravity (only the vertical shared)', choices=ALIGNMENTS),
    Spec('bag', '', 'bag directory to record (empty: no recording)'),
    Spec('algorithm', '', "the algorithm that made the estimates, for the bag's run description "
         '(empty: not said, e.g. an outside stack)', choices=('', *ALGORITHMS)),
    Spec('normalize', False, "whether that algorithm renormalises, for the bag's description"),
    Spec('bag_topics', list(topics.DEFAULT_BAG_TOPICS),
         'topics to record (pipeline topic names)'),
    Spec('overwrite', False, 'replace an existing bag directory'),
    Spec('compression', 'none', 'MCAP chunk compression', choices=('none', 'zstd', 'lz4')),
    Spec('flush_period', 1.0, 'seconds of data a SIGKILL can cost at most (chunk period)',
         low=0.01, high=3600.0),
    Spec('buffer_limit', 10000, 'stamps buffered per stream while waiting for a match',
         low=1, high=10 ** 7),
    Spec('restart_after', 1.0, 'a truth stamp jump of this many seconds is a restart',
         low=0.0, high=1e9, low_open=True),
    *qos_specs(),
    Spec('report_file', '', 'write the closing report (JSON: the last drift status) here'),
]


def check_values(values: Dict[str, Any]) -> Optional[Refusal]:
    """Return the refusal of parameters that are each allowed but not together, or None."""
    if values.get('estimate_topic') in (values.get('truth_topic', topics.TRUTH), topics.IMU_RAW,
                                        topics.DELTA_ANGLE):
        return refuse('estimate_topic', values['estimate_topic'],
                      "it is the truth or the sensor; judge an estimator's output")
    return None


def status_warnings(core: EvaluatorCore, status: EvaluatorStatus) -> List[Tuple[str, str]]:
    """Return the (key, text) warnings a status calls for: a clock mismatch, no model yet."""
    warnings = []
    if status.outside_span:
        warnings.append(('clock', f"{status.outside_span} estimates stamped outside the truth's "
                         f'span (the latest {core.last_outside_ns * 1e-9:+.3f} s off): the '
                         "estimator's clock does not match the emulator's"))
    if status.pending_estimate and core.model is None and core.reference != 'stamp':
        warnings.append(('model', f'{status.pending_estimate} estimates wait: no truth message '
                         f'of their stamps and no model yet (from {topics.EMULATOR_DESCRIPTION})'))
    return warnings


def finish_bag(recorder: Recorder, description: Optional[RunDescription]) -> None:
    """Store the bag's outcome (the tacts it holds, why it ended) when it is described; close."""
    from qref_ros.core.description import outcome_of

    counts = recorder.counts
    tacts = counts.get(topics.absolute(topics.DELTA_ANGLE),
                       counts.get(topics.absolute(topics.IMU_RAW)))
    if description is not None and tacts is not None and not recorder.error:
        recorder.finish(outcome_of(description, tacts))
    recorder.close()

"""
What only drift_evaluator needs besides its node: its parameter table and its joint checks.

qref run and qref hil check their evaluator's parameters with the same table before they start
it (runs.processes.check_nodes), so a bad value is refused before anything runs.
"""
from __future__ import annotations

from typing import Any, Dict, List, Optional

from qref_ros.checks import Refusal, refuse
from qref_ros.core.algorithms import ALGORITHMS
from qref_ros.core.reference import ALIGNMENTS
from qref_ros.ros import topics
from qref_ros.ros.nodes.parameters import qos_specs, Spec
from qref_ros.stream.processors.evaluator import REFERENCES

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

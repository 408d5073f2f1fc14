"""
``qref hil --play BAG``: a recorded qref_ros bag in place of the emulator.

The bag's sensor topics, its truth and (under timing faults) its time references are played
by bag_player (ros.nodes.bag_player), restamped to now; its run description, moved by the
same offset, gives the evaluator the exact model, so the stack's estimates are judged at
their new stamps as against a live emulator. A bag with timing faults is played by its sent
times, so each sample goes out when the sensor released it.
"""
from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from qref_ros.checks import refuse
from qref_ros.ros import topics

PLAYED = (topics.IMU_RAW, topics.DELTA_ANGLE, topics.MAGNETIC_FIELD, topics.TRUTH,
          topics.TIME_REFERENCE)
"""What the stack and the evaluator are played, when the bag holds it."""
PLAYER = 'bag_player'


@dataclass(frozen=True)
class PlaySource:
    """A bag to play into a stack under test: what it holds and what produced it."""

    bag: Path
    topics: Tuple[str, ...]
    """The topics of PLAYED the bag holds (relative names)."""
    timed: bool
    """The run that wrote it had timing faults (its description says so)."""


def play_source(bag: Path) -> PlaySource:
    """Check a ``--play`` bag before anything starts: readable, ours, with a sensor and truth."""
    from qref_ros.bag import read_bag_info
    from qref_ros.bag.description import bag_description
    from qref_ros.bag.errors import BagError

    try:
        info = read_bag_info(bag)
        description = bag_description(bag)
    except BagError as error:
        raise refuse('--play', str(bag), str(error)) from None
    if description is None:
        raise refuse('--play', str(bag), 'the bag has no run description: only a bag written by '
                     'qref_ros gives the truth of the estimates')
    held = tuple(t for t in PLAYED if info.topics.get(topics.absolute(t)) is not None
                 and info.topics[topics.absolute(t)].message_count > 0)
    if topics.TRUTH not in held or not set(held) & {topics.IMU_RAW, topics.DELTA_ANGLE}:
        raise refuse('--play', str(bag), f'the bag must hold {topics.TRUTH} and '
                     f'{topics.IMU_RAW} or {topics.DELTA_ANGLE}')
    return PlaySource(Path(bag), held, description.timing is not None)


def player_parameters(source: PlaySource, rate_factor: float, min_subscribers: Sequence[int],
                      report: Path, priority: int) -> Dict[str, object]:
    """Return bag_player's parameters for a stack under test."""
    return {'input_bag': str(source.bag), 'topics': [topics.absolute(t) for t in source.topics],
            'message_order': 'sent' if source.timed else 'received',
            'rate_factor': rate_factor, 'start_on': 'min_subscribers',
            'min_subscribers': list(min_subscribers), 'realtime_priority': priority,
            'report_file': str(report)}


def played(report: Path, source: PlaySource) -> Tuple[int, Optional[Dict[str, int]]]:
    """Return the tacts the player sent, and under timing faults the samples it sent."""
    try:
        counts: Dict[str, Any] = json.loads(report.read_text(encoding='utf-8'))['played']
    except (OSError, ValueError, KeyError):
        return 0, ({'samples_sent': 0} if source.timed else None)
    raw = int(counts.get(topics.absolute(topics.IMU_RAW), 0))
    delta = int(counts.get(topics.absolute(topics.DELTA_ANGLE), raw))
    if not source.timed:
        return delta, None
    truths = int(counts.get(topics.absolute(topics.TRUTH), 1))
    return max(0, truths - 1), {'samples_sent': raw or delta}


def evaluator_topics(source: Optional[PlaySource], timed: bool) -> List[str]:
    """Return what the evaluator records beside the hil topics: the time references."""
    return [topics.TIME_REFERENCE] if timed or (source is not None and source.timed) else []

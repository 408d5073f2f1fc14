"""
The drift a bag recorded on /drift/error: its exact summary and a series to plot.

Two streaming passes over /drift/error (bag.batches: chunk by chunk), in memory that does not
grow with the bag: the first accumulates the least-squares sums (core.drift.DriftAccumulator,
centred on the middle of the span, as the offline chain does) and keeps every k-th sample for
the plot; the second, with the fitted line, finds the harmonic amplitude. Time runs from tact
0: the run description's start stamp, else the first /truth/orientation stamp, else the bag's
first message.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional, Tuple

import numpy as np
from numpy.typing import NDArray
from qref_ros.bag.batches import topic_batches
from qref_ros.bag.description import bag_description
from qref_ros.bag.reader import BagInfo, read_bag_info
from qref_ros.core.drift import DriftAccumulator, DriftSummary
from qref_ros.stream import cdr

ERROR_TOPIC = '/drift/error'
TRUTH_TOPIC = '/truth/orientation'
INCREMENT_TOPIC = '/imu/delta_angle'
SERIES_POINTS = 4000
"""About this many samples of the series are kept for the plot (every k-th, and the last)."""


@dataclass(frozen=True)
class BagDrift:
    """The drift summary of a bag's /drift/error series and a decimated copy of it."""

    summary: DriftSummary
    frame_id: str
    t: NDArray[np.float64]
    """Times of the kept samples, s since tact 0."""
    errors: NDArray[np.float64]
    """φ at those times, (k, 3) rad."""


def _start_ns(path: str | Path, info: BagInfo) -> int:
    """Return the stamp of tact 0 (module docstring)."""
    try:
        description = bag_description(path)
    except (ValueError, OSError):
        description = None
    if description is not None:
        return int(description.start_ns)
    for _, times, _ in topic_batches(path, [TRUTH_TOPIC], info):
        if times:
            return min(times)
    return info.start_ns


def _errors(path: str | Path, info: BagInfo
            ) -> Iterator[Tuple[NDArray[np.int64], NDArray[np.float64], str]]:
    """Yield (stamps ns, φ (n, 3), frame) of /drift/error, chunk by chunk."""
    for _, _, messages in topic_batches(path, [ERROR_TOPIC], info):
        if messages:
            stamps, errors = cdr.decode_vector3_stamped(messages)
            yield stamps, errors, cdr.frame_id(messages[0])


def bag_drift(path: str | Path, info: Optional[BagInfo] = None) -> Optional[BagDrift]:
    """
    Return the drift summary of the whole recorded /drift/error series; None below 2 errors.

    ``steps`` counts /imu/delta_angle when recorded (else the errors); ``duration`` is the
    last error's time since tact 0. ``info``: the bag's read_bag_info, when the caller has it.
    """
    info = info if info is not None else read_bag_info(path)
    topic = info.topics.get(ERROR_TOPIC)
    count = topic.message_count if topic is not None else 0
    if count < 2:
        return None
    start = _start_ns(path, info)
    t_center = ((info.start_ns + info.end_ns) / 2 - start) * 1e-9
    accumulator = DriftAccumulator(t_center)
    stride = max(1, -(-count // SERIES_POINTS))
    kept_t, kept_e = [], []
    seen, frame, last_t, last_e = 0, '', 0.0, np.zeros(3)
    for stamps, errors, frame_id in _errors(path, info):
        t = (stamps - start).astype(np.float64) * 1e-9
        accumulator.add(t, errors)
        keep = (np.arange(seen, seen + len(t)) % stride) == 0
        kept_t.append(t[keep])
        kept_e.append(errors[keep])
        seen += len(t)
        frame, last_t, last_e = frame or frame_id, float(t[-1]), errors[-1]
    if not accumulator.can_fit():
        return None
    peak = 0.0
    for stamps, errors, _ in _errors(path, info):
        peak = max(peak, accumulator.residual_peak((stamps - start) * 1e-9, errors))
    increments = info.topics.get(INCREMENT_TOPIC)
    steps = increments.message_count if increments is not None else accumulator.count
    series_t, series_e = np.concatenate(kept_t), np.concatenate(kept_e)
    if series_t[-1] != last_t:
        series_t, series_e = np.append(series_t, last_t), np.vstack([series_e, last_e])
    return BagDrift(accumulator.summary(peak, steps=steps or accumulator.count,
                                        duration=last_t), frame, series_t, series_e)

"""The drift series a bag recorded on /drift/error, and its exact drift summary."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import numpy as np
from numpy.typing import NDArray
from qref_ros.bag.reader import iter_messages, read_bag_info
from qref_ros.core.drift import DriftSummary, summarize
from qref_ros.stream import cdr


@dataclass(frozen=True)
class BagDrift:
    """The drift summary of a bag's /drift/error series."""

    summary: DriftSummary
    frame_id: str


@dataclass(frozen=True)
class BagErrorSeries:
    """The recorded /drift/error series: time since the bag's first stamp, φ, frame."""

    t: NDArray[np.float64]
    errors: NDArray[np.float64]
    frame_id: str
    increments: int
    """Number of /imu/delta_angle messages recorded (0 when that topic is not in the bag)."""
    end_s: float


def bag_error_series(path: str | Path) -> Optional[BagErrorSeries]:
    """
    Read /drift/error (and count /imu/delta_angle); None when fewer than 2 errors.

    Time runs from the first /truth/orientation stamp (tact 0), or from the bag's first log
    time when the truth is not recorded.
    """
    info = read_bag_info(path)
    wanted = {'/drift/error', '/imu/delta_angle', '/truth/orientation'}
    messages: List[bytes] = []
    increments = 0
    truth_start: Optional[int] = None
    for topic, _, log_ns, data in iter_messages(path, wanted):
        if topic == '/drift/error':
            messages.append(data)
        elif topic == '/imu/delta_angle':
            increments += 1
        else:
            truth_start = log_ns if truth_start is None else min(truth_start, log_ns)
    start_ns = info.start_ns if truth_start is None else truth_start
    if len(messages) < 2:
        return None
    stamps, errors = cdr.decode_vector3_stamped(messages)
    t = (stamps - start_ns).astype(np.float64) * 1e-9
    return BagErrorSeries(t, errors, cdr.frame_id(messages[0]), increments,
                          float((stamps[-1] - start_ns) * 1e-9))


def bag_drift(path: str | Path) -> Optional[BagDrift]:
    """
    Exact drift summary (core.drift.summarize) of the whole recorded /drift/error series.

    Time is the stamp minus the bag's first stamp (tact 0); ``steps`` counts
    /imu/delta_angle when recorded. None when fewer than 2 errors were recorded.
    """
    series = bag_error_series(path)
    if series is None:
        return None
    summary = summarize(series.t, series.errors,
                        steps=series.increments or series.t.size, duration=series.end_s)
    return BagDrift(summary, series.frame_id)

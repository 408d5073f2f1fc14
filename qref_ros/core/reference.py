"""
The truth an estimate is judged against: the model at any stamp, and the frame alignment.

An outside estimator need not stamp its estimates at the emulator's tacts (it may run at
another rate, or stamp with its own clock), nor share our reference frame (ENU, NED, its own
initial heading). ``ModelTruth`` gives the exact Λ_ref at any stamp from the run description;
``Alignment`` maps the estimator's frame onto ours (docs/conventions.md, drift).
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.checks import refuse
from qref_ros.core import quaternion as quat
from qref_ros.core.description import RunDescription
from qref_ros.core.timegrid import NS_PER_S, tact_ns

FloatArray = NDArray[np.float64]
SPAN_MARGIN_NS = NS_PER_S
"""Stamps this close outside the run's span are judged (the model holds there too)."""
ALIGNMENTS = ('none', 'initial', 'gravity')
"""none: the estimate is in our reference frame; initial: the constant frame offset at the
first estimate is removed; gravity: only the vertical is shared (tilt judged, heading free)."""


class ModelTruth:
    """Λ_ref(t) of a described run at any stamp, exact at the tacts (as the emulator's)."""

    def __init__(self, description: RunDescription) -> None:
        self.description = description
        self.model = description.reference_model()
        self.dt = float(description.dt)
        self.dt_ns = tact_ns(description.dt)
        self.start_ns = int(description.start_ns)
        self.end_ns: Optional[int] = (self.start_ns + round(description.duration * NS_PER_S)
                                      if description.duration > 0 else None)

    def at(self, stamps_ns: ArrayLike) -> FloatArray:
        """Λ_ref (n, 4) at stamps (n,): n·Δt at a tact (bit-identical to the truth topic)."""
        offset = np.asarray(stamps_ns, dtype=np.int64) - self.start_ns
        index, rest = np.divmod(offset, self.dt_ns)
        t = np.where(rest == 0, index * self.dt, offset * 1e-9)
        return self.model.quaternion(t)

    def outside(self, stamps_ns: ArrayLike) -> NDArray[np.int64]:
        """
        Return the signed ns by which each stamp lies outside the run's span (0 inside).

        The span is widened by SPAN_MARGIN_NS on each side: an estimator's latency is not a
        clock mismatch.
        """
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        before = np.minimum(stamps - (self.start_ns - SPAN_MARGIN_NS), 0)
        after = (np.maximum(stamps - (self.end_ns + SPAN_MARGIN_NS), 0)
                 if self.end_ns is not None else np.zeros_like(stamps))
        return before + after


class Alignment:
    """Maps estimates into our reference frame, fixed at the first estimate judged."""

    def __init__(self, kind: str = 'none') -> None:
        if kind not in ALIGNMENTS:
            raise refuse('alignment', kind, f'must be one of {", ".join(ALIGNMENTS)}')
        self.kind = kind
        self.offset: Optional[FloatArray] = None
        """C with Λ_aligned = C ∘ Λ_est, set at the first estimate (identity for none)."""

    def apply(self, q_est: ArrayLike, q_ref: ArrayLike) -> FloatArray:
        """Return C ∘ Λ_est for a batch; C is fixed from the batch's first pair if not yet."""
        q_est = np.asarray(q_est, dtype=float)
        if self.kind == 'none' or not len(q_est):
            return q_est
        if self.offset is None:
            self.offset = self._fit(q_est[0], np.asarray(q_ref, dtype=float)[0])
        return quat.multiply(self.offset, q_est)

    def _fit(self, q_est: FloatArray, q_ref: FloatArray) -> FloatArray:
        """Fit the frame offset at one pair: all of it (initial), or its heading (gravity)."""
        offset = quat.multiply(q_ref, quat.conjugate(q_est))
        if self.kind == 'initial':
            return quat.normalize(offset)
        # gravity: the estimator's world vertical is ±z (ENU up, NED down); turn it onto +z,
        # then remove only the rotation about z (the free heading) that remains.
        up_body = quat.rotate(quat.conjugate(q_ref), [0.0, 0.0, 1.0])
        up_world = quat.rotate(q_est, up_body)
        flip = (np.array([0.0, 1.0, 0.0, 0.0]) if up_world[2] < 0.0
                else np.array([1.0, 0.0, 0.0, 0.0]))
        twist = quat.multiply(q_ref, quat.conjugate(quat.multiply(flip, q_est)))
        heading = quat.normalize(np.array([twist[0], 0.0, 0.0, twist[3]]))
        return quat.multiply(heading, flip)

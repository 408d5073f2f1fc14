"""IntegratorCore on a stream that loses its first messages: the tact it judges steps by."""
from __future__ import annotations

import numpy as np
from qref_ros.core.algorithms import make_algorithm
from qref_ros.core.drift import error_vector
from qref_ros.core.models import make_model
from qref_ros.core.tacts import StreamBatch
from qref_ros.stream.processors import EmulatorCore, IntegratorCore

START_NS = 1_700_000_000_000_000_000
FIG3 = {'k1': -0.015, 'k2': 0.025, 'k3': 0.005, 'xi': 0.6, 'eta': 0.8}


def _tacts(count: int) -> StreamBatch:
    core = EmulatorCore(make_model('precession', **FIG3), 0.01, start_ns=START_NS)
    return core.batch(1, count).tacts


def _largest_error(core: IntegratorCore, tacts: StreamBatch, received: np.ndarray) -> float:
    """Truth of every tact, the increments of ``received`` only; the largest |φ| published."""
    core.take_truth(tacts.stamp_ns, tacts.truth)
    out = core.take_increments(tacts.stamp_ns[received], tacts.increment[received],
                               ['imu_link'] * int(received.sum()))
    assert out.stamps.size > 0
    truth = tacts.truth[np.searchsorted(tacts.stamp_ns, out.stamps)]
    return float(np.max(np.linalg.norm(error_vector(out.quaternions, truth, 'inertial'), axis=1)))


def test_a_lossy_start_with_the_described_tact_re_aligns_at_every_hole():
    tacts = _tacts(60)
    received = np.ones(60, dtype=bool)
    received[[1, 3, 5, 7]] = False  # tacts 1, 3, 5 and 7 arrive: steps of 2Δt at first
    learnt = IntegratorCore(make_algorithm('first_order'))
    described = IntegratorCore(make_algorithm('first_order'))
    described.set_tact(10_000_000)  # Δt of emulator/description
    lossless = IntegratorCore(make_algorithm('first_order'))
    own_error = _largest_error(lossless, tacts, np.ones(60, dtype=bool))
    # Learnt from the first steps, the tact is 2Δt until a step of Δt comes: the missing
    # increments are integrated across and the attitude is off by a tact's rotation
    # (|ω|Δt ≈ 3e-4 rad here), far above the algorithm's own error (about 3e-10 rad).
    assert _largest_error(learnt, tacts, received) > 1e3 * own_error
    # With Δt known every hole is a gap, re-aligned at the truth before it: what is left is
    # the algorithm's own error over a shorter run than the lossless one.
    assert _largest_error(described, tacts, received) <= own_error
    assert described.status().realignments == 4

"""
Offline runs: model increments (8) → algorithm → error against Λ(t) (3) → drift, in chunks.

Memory is bounded by the chunk, not the run. The run has ``steps = round(duration/dt)``
increments (``duration`` must be a whole number of ``dt`` to 1e-9 relative, so a typo is not
silently rounded away); step j covers [t_{j−1}, t_j], t_j = j·dt, and update m ends at
t = m·N·dt (N = samples_per_update; a trailing partial window is not evaluated). The error is
sampled at every update; the LS fit uses those samples (t = 0, where the error is exactly zero,
is not one of them).

The harmonic amplitude needs the fitted line, which is known only at the end. It is exact: runs
of up to ``STORED_UPDATES_LIMIT`` updates keep their error series (≤ 48 MB) and measure it
afterwards; longer runs regenerate the series deterministically (same chunks, same kernels,
bit-identical) in a second pass. The second pass roughly doubles the time of long runs.

For the models of qref_ros.core.models (precession, three_frequency, coning) the increments and
Λ(t) are computed by compiled kernels with the same formulas (tests hold them equal to the numpy
models to rounding); any other model is sampled through its numpy interface.

With gyroscope errors (``gyro_errors``: qref_ros.imu.chain.GyroErrorChain, docs/imu-errors.md)
the chain samples the exact increments and Λ(t_j) of a chunk (``_kernels.sample``), corrupts
the increments with the gyroscope's errors (the emulator's gyro bytes), runs the compiled
recursion on them (``_kernels.advance``) and measures the error against the exact Λ.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import numbers
import time
from typing import Any, Callable, List, Optional, Protocol, Tuple, Union

import numpy as np
from numpy.typing import NDArray
from qref_ros.checks import refuse
from qref_ros.core import _kernels
from qref_ros.core.algorithms import AttitudeAlgorithm, CoefficientAlgorithm, make_algorithm
from qref_ros.core.codes import FRAME_CODES
from qref_ros.core.drift import check_frame, DriftAccumulator, DriftSummary
from qref_ros.core.ideal_imu import STANDARD_GRAVITY
from qref_ros.core.models import pack, PackedModel, ReferenceModel
from qref_ros.core.timegrid import steps_for

FloatArray = NDArray[np.float64]

DEFAULT_CHUNK_STEPS = 1 << 14
"""Increments per chunk: about 1.5 MB of working arrays, cache-resident."""

PHASE_TABLE_SIZE = 1024
"""Compiled model samplers call trig once per this many steps (see _kernels)."""

STORED_UPDATES_LIMIT = 1 << 21
"""Runs with more updates than this take a second pass for the harmonic amplitude."""

Progress = Callable[[int, int], None]
"""progress(done, total), in increments processed (a two-pass run counts both passes)."""

KernelModel = Tuple[int, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
"""The ``model`` argument group of the kernels: code, k, params, table, half, anchor."""


class ErrorChain(Protocol):
    """
    Gyroscope errors on the exact increments, as ``run_experiment`` drives them.

    qref_ros.imu.chain.GyroErrorChain is the one implementation (the emulator's error model,
    the same bytes for the same seed); the core only drives it, so it imports no IMU code.
    """

    def prepare(self, dt: float, gravity: float) -> None:
        """Set the tact and the gravity its g-sensitivity sees; load its compiled loop."""

    def restart(self, chunk: int, chunks: int = 0) -> None:
        """Start the error streams afresh; keep restart points when ``chunks`` > 0."""

    def keep(self, start: int, state: Any) -> None:
        """At a segment's first step: keep the algorithm's state."""

    def advance(self, alg: CoefficientAlgorithm, state: Any, model: ReferenceModel,
                source: Optional[KernelModel], start: int, n: int,
                out: FloatArray) -> Tuple[FloatArray, FloatArray]:
        """Run steps start+1 … start+n; return Λ_est and the exact Λ_ref at each update."""

    def bound(self, first: int, step_time: float, phi: FloatArray) -> None:
        """Add a chunk's φ to its segment's bounds."""

    def residual_peak(self, alg: CoefficientAlgorithm, model: ReferenceModel,
                      source: Optional[KernelModel], used: int, frame: int,
                      step_time: float, t_center: float, line: FloatArray) -> float:
        """Largest ‖φ − line‖² of the run (a pruned second pass)."""


@dataclass(frozen=True)
class ExperimentResult:
    """Summary of one run, its optional decimated error series, and its speed."""

    summary: DriftSummary
    t: Optional[FloatArray]
    """Times of the series samples, s, or None."""

    error: Optional[FloatArray]
    """Error vector φ at those times, (k, 3) rad, or None."""

    elapsed_s: float
    steps_per_s: float
    passes: int
    """1, or 2 when the harmonic amplitude took a second pass."""


def _check_chunk(chunk_steps: object, n_window: int) -> int:
    if (isinstance(chunk_steps, bool) or not isinstance(chunk_steps, numbers.Integral)
            or chunk_steps < 1):
        raise refuse('chunk_steps', chunk_steps, 'must be an integer >= 1')
    return max(n_window, int(chunk_steps) // n_window * n_window)


def kernel_model(packed: PackedModel, dt: float) -> KernelModel:
    """
    Return the kernels' argument group of a packed model: its constants and phase tables.

    table[m] = e^{i k m dt}, m < PHASE_TABLE_SIZE, as (m, f, cos|sin); half = e^{−i k dt/2}
    (f, 2); anchor is the kernels' scratch for e^{i k t} at the table's start.
    """
    k = packed.k
    arg = np.outer(np.arange(PHASE_TABLE_SIZE) * dt, k)
    table = np.ascontiguousarray(np.stack([np.cos(arg), np.sin(arg)], axis=-1))
    half = np.ascontiguousarray(np.stack([np.cos(0.5 * k * dt), -np.sin(0.5 * k * dt)],
                                         axis=-1))
    return (packed.code, k, packed.params, table, half, np.empty((k.shape[0], 2)))


def check_run_length(algorithm: Union[str, CoefficientAlgorithm], dt: float,
                     duration: float) -> int:
    """Return the updates of ``algorithm`` over ``duration`` s at ``dt``; refuse fewer than 2."""
    alg = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
    updates = steps_for(dt, duration) // alg.samples_per_update
    if updates < 2:
        raise refuse('duration', duration,
                     f'gives {updates} updates of {alg.name!r} at dt = {dt!r}; the drift fit '
                     'needs at least 2')
    return updates


def run_experiment(model: ReferenceModel, algorithm: Union[str, AttitudeAlgorithm], dt: float,
                   duration: float, frame: str = 'inertial',
                   chunk_steps: int = DEFAULT_CHUNK_STEPS, series_points: Optional[int] = None,
                   progress: Optional[Progress] = None,
                   compiled: bool = True,
                   gyro_errors: Optional[ErrorChain] = None,
                   gravity: float = STANDARD_GRAVITY) -> ExperimentResult:
    """
    Run ``algorithm`` on ``model``'s increments over ``duration`` s at tact ``dt`` s.

    ``algorithm`` is an algorithm object or a registry name. ``series_points`` asks for a
    decimated error series of about that many samples (every ⌈updates/series_points⌉-th update
    and the last). ``compiled=False`` samples even the known models through their numpy
    methods (for tests). ``gyro_errors`` (qref_ros.imu.chain.GyroErrorChain) corrupts the
    increments with a gyroscope error model (the emulator's bytes for the same seed;
    ``gravity`` sets the specific force its g-sensitivity sees); the error is still taken
    against the exact Λ. Raises ValueError naming a bad parameter.
    """
    alg = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
    if not isinstance(alg, CoefficientAlgorithm):
        raise refuse('algorithm', algorithm,
                     'must be a registry name or an object from make_algorithm')
    updates = check_run_length(alg, dt, duration)
    steps = steps_for(dt, duration)
    dt = float(dt)
    frame_code = FRAME_CODES[check_frame(frame)]
    n_window = alg.samples_per_update
    chunk = _check_chunk(chunk_steps, n_window)
    if series_points is not None and (isinstance(series_points, bool) or not isinstance(
            series_points, numbers.Integral) or series_points < 1):
        raise refuse('series_points', series_points, 'must be an integer >= 1 or None')
    used = updates * n_window
    step_time = n_window * dt
    t_center = 0.5 * (1 + updates) * step_time
    packed = pack(model, dt) if compiled else None
    source = kernel_model(packed, dt) if packed is not None else None
    stride = max(1, -(-updates // series_points)) if series_points else 0
    gyro = gyro_errors
    if gyro is not None:
        gyro.prepare(dt, gravity)
    store = updates <= STORED_UPDATES_LIMIT
    passes = 1 if store else 2
    # Progress counts the first pass only for a run with IMU errors: its second pass runs
    # again only the segments that can hold the largest residual (the ErrorChain).
    total = used * (1 if store or gyro is not None else 2)

    begin = time.perf_counter()
    acc = DriftAccumulator(t_center)
    stored: List[FloatArray] = []
    series_t: List[FloatArray] = []
    series_e: List[FloatArray] = []
    line = np.zeros((2, 3))

    def sweep(first_pass: bool) -> float:
        state = alg.start(model.quaternion(0.0))
        q_buf = np.empty((chunk // n_window, 4))
        ref_buf = np.empty((chunk // n_window, 4))
        phi_buf = np.empty((chunk // n_window, 3))
        peak = 0.0
        if gyro is not None:
            gyro.restart(chunk, -(-used // chunk) if first_pass and not store else 0)
        for start in range(0, used, chunk):
            n = min(chunk, used - start)
            first = start // n_window
            if gyro is not None:
                gyro.keep(start, state)
                q_est, q_ref = gyro.advance(alg, state, model, source, start, n, q_buf)
            elif source is None:
                q_est = alg.advance(state, model.increments(dt, n, start=start),
                                    out=q_buf[:n // n_window])
                ends = np.arange(first + 1, first + 1 + n // n_window) * n_window
                q_ref = np.ascontiguousarray(model.quaternion(ends * dt))
            else:
                count, state.pending = _kernels.advance_model(
                    source, start, n, dt, alg.kernel_args, state.quaternion, state.history,
                    state.pending, q_buf, ref_buf)
                state.updates += count
                q_est, q_ref = q_buf[:count], ref_buf[:count]
            if first_pass:
                phi = phi_buf[:q_est.shape[0]]
                _kernels.accumulate(q_est, q_ref, frame_code, first, step_time, t_center,
                                    acc.sums, phi)
                acc.final = phi[-1].copy()
                if store:
                    stored.append(phi.copy())
                elif gyro is not None:
                    gyro.bound(first, step_time, phi)
                if stride:
                    m = np.arange(first + 1, first + 1 + phi.shape[0])
                    keep = (m % stride == 0) | (m == updates)
                    series_t.append(m[keep] * step_time)
                    series_e.append(phi[keep])
            else:
                peak = max(peak, _kernels.residual_peak(q_est, q_ref, frame_code, first,
                                                        step_time, t_center, line))
            if progress is not None:
                progress(start + n + (0 if first_pass else used), total)
        return peak

    sweep(True)
    line[0], line[1] = acc.fit()
    if store:
        peak = 0.0
        first = 0
        for phi in stored:
            peak = max(peak, _kernels.max_residual(phi, first, step_time, t_center, line))
            first += phi.shape[0]
        stored.clear()
    elif gyro is not None:
        peak = gyro.residual_peak(alg, model, source, used, frame_code, step_time, t_center,
                                  line)
    else:
        peak = sweep(False)
    summary = acc.summary(math.sqrt(peak), steps=steps, duration=steps * dt)
    elapsed = time.perf_counter() - begin
    return ExperimentResult(
        summary=summary,
        t=np.concatenate(series_t) if stride else None,
        error=np.concatenate(series_e) if stride else None,
        elapsed_s=elapsed, steps_per_s=steps / elapsed if elapsed > 0 else math.inf,
        passes=passes)

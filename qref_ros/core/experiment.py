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
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import numbers
import time
from typing import Callable, Dict, List, Optional, Tuple, Union

import numpy as np
from numpy.typing import NDArray

from qref_ros.core import _kernels
from qref_ros.core.algorithms import AttitudeAlgorithm, CoefficientAlgorithm, make_algorithm
from qref_ros.core.drift import check_frame, DriftAccumulator, DriftSummary
from qref_ros.core.models import ConingModel, finite_real, PrecessionModel, ReferenceModel
from qref_ros.core.models import ThreeFrequencyModel

FloatArray = NDArray[np.float64]

DEFAULT_CHUNK_STEPS = 1 << 14
"""Increments per chunk: about 1.5 MB of working arrays, cache-resident."""

PHASE_TABLE_SIZE = 1024
"""Compiled model samplers call trig once per this many steps (see _kernels)."""

STORED_UPDATES_LIMIT = 1 << 21
"""Runs with more updates than this take a second pass for the harmonic amplitude."""

DURATION_TOLERANCE = 1e-9
"""Allowed relative mismatch |steps·dt − duration| / duration."""

Progress = Callable[[int, int], None]
"""progress(done, total), in increments processed (a two-pass run counts both passes)."""


@dataclass(frozen=True)
class CompiledSource:
    """A model formula for the compiled engine: source code and its constants."""

    code: int
    k: FloatArray
    """Frequencies whose e^{i k t} the formula builds on, rad/s."""

    params: FloatArray
    table: FloatArray
    half: FloatArray

    def sample(self, start: int, n: int, n_window: int, dt: float
               ) -> Tuple[FloatArray, FloatArray]:
        """
        Return increments of steps start+1 … start+n and Λ at their updates.

        ``start`` must be a multiple of ``n_window``; the numbers are the engine's.
        """
        incs = np.empty((n, 3))
        refs = np.empty((n // n_window, 4))
        _kernels.sample(self.code, start, n, n_window, dt, self.k, self.params, self.table,
                        self.half, incs, refs)
        return incs, refs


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


def steps_for(dt: float, duration: float) -> int:
    """Return the number of increments round(duration/dt), after validating both."""
    dt = finite_real('dt', dt)
    if dt <= 0.0:
        raise ValueError(f'dt = {dt!r} is not allowed: must be > 0 s')
    duration = finite_real('duration', duration)
    if duration <= 0.0:
        raise ValueError(f'duration = {duration!r} is not allowed: must be > 0 s')
    steps = round(duration / dt)
    if steps < 1 or abs(steps * dt - duration) > DURATION_TOLERANCE * duration:
        low = max(1, math.floor(duration / dt))
        raise ValueError(
            f'duration = {duration!r} is not allowed: must be a whole number of dt = {dt!r} '
            f'steps (e.g. {low * dt!r} or {(low + 1) * dt!r} s)')
    return steps


def _check_chunk(chunk_steps: object, n_window: int) -> int:
    if (isinstance(chunk_steps, bool) or not isinstance(chunk_steps, numbers.Integral)
            or chunk_steps < 1):
        raise ValueError(f'chunk_steps = {chunk_steps!r} is not allowed: must be an integer '
                         '>= 1')
    return max(n_window, int(chunk_steps) // n_window * n_window)


def _phase_tables(k: FloatArray, dt: float) -> Tuple[FloatArray, FloatArray]:
    """e^{i k m dt}, m < PHASE_TABLE_SIZE, as (m, f, cos|sin); and e^{−i k dt/2}, (f, 2)."""
    arg = np.outer(np.arange(PHASE_TABLE_SIZE) * dt, k)
    table = np.ascontiguousarray(np.stack([np.cos(arg), np.sin(arg)], axis=-1))
    half = np.stack([np.cos(0.5 * k * dt), -np.sin(0.5 * k * dt)], axis=-1)
    return table, np.ascontiguousarray(half)


def _precession_source(model: ReferenceModel, dt: float) -> CompiledSource:
    p = model.params
    if isinstance(model, ThreeFrequencyModel):
        # Model (2) = model (3) at ξ = 0, η = 1, frequencies (k2, k1, k3), axes reordered.
        k1, k2, k3, xi, eta = p['k2'], p['k1'], p['k3'], 0.0, 1.0
        code = _kernels.SOURCE_THREE_FREQUENCY
    else:
        k1, k2, k3, xi, eta = p['k1'], p['k2'], p['k3'], p['xi'], p['eta']
        code = _kernels.SOURCE_PRECESSION
    b = 0.5 * eta * (k2 + k3)
    freqs = np.array([k2 - k3, 2.0 * k1 - k2 + k3, 2.0 * k1 + k2 - k3, 2.0 * k1])
    params = np.concatenate([
        [eta * (2.0 * k1 + xi * k2 + xi * k3), b * (1.0 - xi), b * (1.0 + xi),
         k2 - xi * xi * k2 + eta * eta * k3, xi, eta,
         2.0 * xi * k1 + k2 + xi * xi * k2 - eta * eta * k3],
        dt * np.sinc(0.5 * freqs * dt / np.pi)])
    k = np.array([k1, k2, k3])
    return CompiledSource(code, k, params, *_phase_tables(k, dt))


def _coning_source(model: ReferenceModel, dt: float) -> CompiledSource:
    alpha = model.params['half_angle']
    rate = model.params['coning_rate']
    params = np.array([
        -2.0 * rate * math.sin(0.5 * alpha) ** 2,
        rate * math.sin(alpha) * dt * float(np.sinc(0.5 * rate * dt / np.pi)),
        math.cos(0.5 * alpha), math.sin(0.5 * alpha)])
    k = np.array([rate])
    return CompiledSource(_kernels.SOURCE_CONING, k, params, *_phase_tables(k, dt))


COMPILED_SOURCES: Dict[type, Callable[[ReferenceModel, float], CompiledSource]] = {
    PrecessionModel: _precession_source,
    ThreeFrequencyModel: _precession_source,
    ConingModel: _coning_source,
}
"""Exact model type → compiled formula; any other model is sampled through numpy."""


def compiled_source(model: ReferenceModel, dt: float) -> Optional[CompiledSource]:
    """Return the compiled formula of ``model`` at tact ``dt``, or None if it has none."""
    factory = COMPILED_SOURCES.get(type(model))
    return factory(model, dt) if factory else None


_ARRAY_SOURCE = CompiledSource(_kernels.SOURCE_ARRAY, np.zeros(1), np.zeros(1),
                               np.zeros((1, 1, 2)), np.zeros((1, 2)))


def run_experiment(model: ReferenceModel, algorithm: Union[str, AttitudeAlgorithm], dt: float,
                   duration: float, frame: str = 'inertial',
                   chunk_steps: int = DEFAULT_CHUNK_STEPS, series_points: Optional[int] = None,
                   progress: Optional[Progress] = None,
                   compiled: bool = True) -> ExperimentResult:
    """
    Run ``algorithm`` on ``model``'s increments over ``duration`` s at tact ``dt`` s.

    ``algorithm`` is an algorithm object or a registry name. ``series_points`` asks for a
    decimated error series of about that many samples (every ⌈updates/series_points⌉-th update
    and the last). ``compiled=False`` samples even the known models through their numpy
    methods (for tests). Raises ValueError naming a bad parameter.
    """
    alg = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
    if not isinstance(alg, CoefficientAlgorithm):
        raise ValueError(f'algorithm = {algorithm!r} is not allowed: must be a registry name '
                         'or an object from make_algorithm')
    steps = steps_for(dt, duration)
    dt = float(dt)
    frame_code = (_kernels.FRAME_INERTIAL if check_frame(frame) == 'inertial'
                  else _kernels.FRAME_BODY)
    n_window = alg.samples_per_update
    chunk = _check_chunk(chunk_steps, n_window)
    updates = steps // n_window
    if updates < 2:
        raise ValueError(f'duration = {duration!r} is not allowed: gives {updates} updates of '
                         f'{alg.name!r} at dt = {dt!r}; the drift fit needs at least 2')
    if series_points is not None and (isinstance(series_points, bool) or not isinstance(
            series_points, numbers.Integral) or series_points < 1):
        raise ValueError(f'series_points = {series_points!r} is not allowed: must be an '
                         'integer >= 1 or None')
    used = updates * n_window
    step_time = n_window * dt
    t_center = 0.5 * (1 + updates) * step_time
    source = compiled_source(model, dt) if compiled else None
    stride = max(1, -(-updates // series_points)) if series_points else 0
    store = updates <= STORED_UPDATES_LIMIT
    passes = 1 if store else 2
    total = used * passes
    spec = alg.spec

    begin = time.perf_counter()
    acc = DriftAccumulator(t_center)
    stored: List[FloatArray] = []
    series_t: List[FloatArray] = []
    series_e: List[FloatArray] = []
    line = np.zeros((2, 3))

    def sweep(mode: int) -> float:
        state = alg.start(model.quaternion(0.0))
        src = source or _ARRAY_SOURCE
        anchor = np.empty((src.k.shape[0], 2))
        phi_buf = np.empty((chunk // n_window, 3))
        q_buf = np.empty((chunk // n_window, 4))
        ref_buf = np.empty((chunk // n_window, 4))
        incs = refs = np.zeros((0, 4))
        peak = 0.0
        for start in range(0, used, chunk):
            n = min(chunk, used - start)
            first = start // n_window
            if source is None:
                incs = np.ascontiguousarray(model.increments(dt, n, start=start))
                ends = np.arange(first + 1, first + 1 + n // n_window) * n_window
                refs = np.ascontiguousarray(model.quaternion(ends * dt))
            phi = phi_buf[:n // n_window]
            count, state.pending, residual = _kernels.engine(
                src.code, start, n, dt, src.k, src.params, src.table, src.half, anchor, incs,
                refs, spec.kind, n_window, spec.previous, alg._coef, alg.normalize,
                state.quaternion, state.history, state.pending, mode, frame_code, first,
                step_time, t_center, line, acc.sums, q_buf, ref_buf, phi)
            state.updates += count
            peak = max(peak, residual)
            if mode == _kernels.MODE_SUMS:
                acc.final = phi[-1].copy()
                if store:
                    stored.append(phi.copy())
                if stride:
                    m = np.arange(first + 1, first + 1 + phi.shape[0])
                    keep = (m % stride == 0) | (m == updates)
                    series_t.append(m[keep] * step_time)
                    series_e.append(phi[keep])
            if progress is not None:
                done = start + n + (used if mode == _kernels.MODE_RESIDUAL else 0)
                progress(done, total)
        return peak

    sweep(_kernels.MODE_SUMS)
    line[0], line[1] = acc.fit()
    if store:
        peak = 0.0
        first = 0
        for phi in stored:
            peak = max(peak, _kernels.max_residual(phi, first, step_time, t_center, line))
            first += phi.shape[0]
        stored.clear()
    else:
        peak = sweep(_kernels.MODE_RESIDUAL)
    summary = acc.summary(math.sqrt(peak), steps=steps, duration=steps * dt)
    elapsed = time.perf_counter() - begin
    return ExperimentResult(
        summary=summary,
        t=np.concatenate(series_t) if stride else None,
        error=np.concatenate(series_e) if stride else None,
        elapsed_s=elapsed, steps_per_s=steps / elapsed if elapsed > 0 else math.inf,
        passes=passes)

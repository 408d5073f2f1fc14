"""
Per-tact loop of the IMU error model (numba), with its pure-numpy twin.

Private to qref_ros.imu.sensor_errors, which builds the coefficients; the formulas are in
docs/imu-errors.md. The compiled loop draws its normals from the same numpy Generators, in
the same order, as the twin's bulk ``standard_normal`` calls (numba's Generator support
ports numpy's ziggurat), and does the same floating-point operations in the same order, so
the two agree bit for bit (test/imu/test_sensor_errors.py holds them equal). Compiled for speed
only: a draw inside the compiled loop is cheaper than numpy's bulk normals, and a tact with
every gyro term on needs 15 of them; handing a Generator to numba has a fixed cost, so small
batches (the live path) draw with numpy instead: the same numbers either way
(benchmarks/sensor_errors_speed.py, docs/performance.md).

One call corrupts one sensor over one batch of rows. Every term is additive on the row's
input ``x`` (an increment for the gyroscope, a sample for the other sensors):

    u = x + b₀·s                                  turn-on bias (s = Δt for increments, else 1)
    v = u + M u + (G f)·s                         scale factor and misalignment, g-sensitivity
    e = N√Δt·w + [b_{k−1}Δt + KΔt^{3/2}(z₁/2 + z₂/√12)] + [T(1−φ)β_{k−1} + ε] + R(t_k − Δt/2)Δt
    y = v + e (increments) or v + e/Δt (samples)  the error's exact integral over the tact
    y = clip(y, ±limit); then quantised: with carry (u = r + y, m = round(u/q), y = m q,
        r = u − y) or plain rounding.

Every coefficient is per axis (column i of ``c`` for axis i); the terms of an axis whose
coefficient is zero add nothing (an axis of quantum 0 is not quantised, of limit ∞ not
clipped), so a term set once for the three axes gives the same bytes as three equal values.
"""
from __future__ import annotations

from numba import njit
import numpy as np
from numpy.typing import NDArray
from qref_ros.core import _kernels  # noqa: F401  (points numba at a writable cache first)

FloatArray = NDArray[np.float64]

# Layout of the coefficient rows of ``c`` (float64, (COEFFICIENTS, 3): one column per axis).
C_DT = 0
"""Δt, s."""
C_SCALE = 1
"""s: Δt when the rows are increments, 1 when they are samples."""
C_WHITE = 2
"""N√Δt: white-noise increment per unit normal."""
C_WALK_STEP = 3
"""K√Δt: random-walk bias step per unit normal z₁."""
C_WALK_1 = 4
"""KΔt^{3/2}/2: within-tact integral of the walk per z₁."""
C_WALK_2 = 5
"""KΔt^{3/2}/√12: within-tact integral of the walk per z₂."""
C_MARKOV_PHI = 6
"""φ = e^{−Δt/T_c}."""
C_MARKOV_STEP = 7
"""Gauss–Markov bias step per z₁: σ√(1 − φ²)."""
C_MARKOV_MEAN = 8
"""T_c(1 − φ): integral over the tact of the decaying previous bias."""
C_MARKOV_1 = 9
"""Integral of the tact's driving noise per z₁ (Cholesky factor, see sensor_errors)."""
C_MARKOV_2 = 10
"""Integral of the tact's driving noise per z₂."""
C_RAMP = 11
"""R, rate ramp (sensor unit per s)."""
C_LIMIT = 12
"""Saturation limit of a row: range·s (∞: not clipped)."""
C_QUANTUM = 13
"""Quantum of a row: resolution·s (0: not quantised)."""
COEFFICIENTS = 14

# Layout of the flag vector ``f`` (int64, 0 or 1).
F_BIAS = 0
F_MATRIX = 1
F_G = 2
F_WHITE = 3
F_WALK = 4
F_MARKOV = 5
F_RAMP = 6
F_LIMIT = 7
F_QUANTUM = 8
F_CARRY = 9
"""Quantise with the remainder carried (increments, specific force) or round (magnetometer)."""
F_SAMPLES = 10
"""Rows are samples: the error integral is divided by Δt."""
FLAGS = 11


@njit(cache=True, nogil=True)
def into_body_compiled(q, v, out):
    """
    Write reference vector ``v`` seen in the body at each Λ of ``q`` (k, 4): Λ̃ ∘ v ∘ Λ.

    The operations of qref_ros.core.quaternion.rotate(conjugate(q), v) in its order (u the
    conjugate's vector part, t = 2 u × v, v + w t + u × t), so the bytes are the same.
    """
    for n in range(q.shape[0]):
        w = q[n, 0]
        u0 = -q[n, 1]
        u1 = -q[n, 2]
        u2 = -q[n, 3]
        t0 = 2.0 * (u1 * v[2] - u2 * v[1])
        t1 = 2.0 * (u2 * v[0] - u0 * v[2])
        t2 = 2.0 * (u0 * v[1] - u1 * v[0])
        out[n, 0] = v[0] + w * t0 + (u1 * t2 - u2 * t1)
        out[n, 1] = v[1] + w * t1 + (u2 * t0 - u0 * t2)
        out[n, 2] = v[2] + w * t2 + (u0 * t1 - u1 * t0)
    return out


@njit(cache=True, nogil=True)
def draw_compiled(generator, out):
    """Fill the 1-D array ``out`` with standard normals of ``generator``, in order."""
    for i in range(out.size):
        out[i] = generator.standard_normal()
    return out


def draw_numpy(generator: np.random.Generator, out: FloatArray) -> FloatArray:
    """Numpy twin of ``draw_compiled``: the same numbers, the generator left in the same state."""
    return generator.standard_normal(out=out)


@njit(cache=True, nogil=True)
def corrupt_compiled(x, force, first_index, c, f, bias, matrix, g_matrix,
                     white, walk, markov, walk_bias, markov_bias, remainder, out):
    """
    Corrupt rows ``x`` (k, 3) into ``out``; advance the state arrays in place.

    ``bias`` is the turn-on bias b₀ in sensor units (rad/s, m/s², T); ``force`` the exact
    specific force (read only with a g-sensitivity); ``white`` (k, 3), ``walk`` and
    ``markov`` (k, 2, 3) the unit normals of the three stochastic terms (z₁ then z₂), drawn
    from their streams in order (empty when the term is off).
    """
    dt = c[C_DT, 0]
    scale = c[C_SCALE, 0]
    e = np.zeros(3)
    u = np.zeros(3)
    for n in range(x.shape[0]):
        for i in range(3):
            u[i] = x[n, i]
            if f[F_BIAS]:
                u[i] = u[i] + bias[i] * scale
        for i in range(3):
            y = u[i]
            if f[F_MATRIX]:
                y = u[i] + (matrix[i, 0] * u[0] + matrix[i, 1] * u[1] + matrix[i, 2] * u[2])
            if f[F_G]:
                y = y + (g_matrix[i, 0] * force[n, 0] + g_matrix[i, 1] * force[n, 1]
                         + g_matrix[i, 2] * force[n, 2]) * scale
            out[n, i] = y
            e[i] = 0.0
        if f[F_WHITE]:
            for i in range(3):
                e[i] = c[C_WHITE, i] * white[n, i]
        if f[F_WALK]:
            for i in range(3):
                e[i] = (e[i] + walk_bias[i] * dt + c[C_WALK_1, i] * walk[n, 0, i]
                        + c[C_WALK_2, i] * walk[n, 1, i])
                walk_bias[i] = walk_bias[i] + c[C_WALK_STEP, i] * walk[n, 0, i]
        if f[F_MARKOV]:
            for i in range(3):
                e[i] = (e[i] + c[C_MARKOV_MEAN, i] * markov_bias[i]
                        + c[C_MARKOV_1, i] * markov[n, 0, i] + c[C_MARKOV_2, i] * markov[n, 1, i])
                markov_bias[i] = (c[C_MARKOV_PHI, i] * markov_bias[i]
                                  + c[C_MARKOV_STEP, i] * markov[n, 0, i])
        if f[F_RAMP]:
            t_end = (first_index + n) * dt
            for i in range(3):
                e[i] = e[i] + c[C_RAMP, i] * (t_end - 0.5 * dt) * dt
        for i in range(3):
            y = out[n, i]
            if f[F_WHITE] or f[F_WALK] or f[F_MARKOV] or f[F_RAMP]:
                if f[F_SAMPLES]:
                    y = y + e[i] / dt
                else:
                    y = y + e[i]
            if f[F_LIMIT]:
                y = min(max(y, -c[C_LIMIT, i]), c[C_LIMIT, i])
            if f[F_QUANTUM] and c[C_QUANTUM, i] > 0.0:
                if f[F_CARRY]:
                    total = remainder[i] + y
                    y = np.floor(total / c[C_QUANTUM, i] + 0.5) * c[C_QUANTUM, i]
                    remainder[i] = total - y
                else:
                    y = np.floor(y / c[C_QUANTUM, i] + 0.5) * c[C_QUANTUM, i]
            out[n, i] = y
    return out


def corrupt_numpy(x, force, first_index, c, f, bias, matrix, g_matrix,
                  white, walk, markov, walk_bias, markov_bias, remainder, out):
    """
    Numpy twin of ``corrupt_compiled``: array arithmetic in the same operation order.

    The two recursions (Gauss–Markov bias, quantisation carry) are plain loops over rows; the
    random walk is a sequential ``cumsum``, which adds in the same order as the compiled loop.
    """
    k = x.shape[0]
    dt = c[C_DT, 0]
    scale = c[C_SCALE, 0]
    u = x + bias * scale if f[F_BIAS] else x.copy()
    y = u
    if f[F_MATRIX]:
        y = u + (matrix[:, 0] * u[:, :1] + matrix[:, 1] * u[:, 1:2] + matrix[:, 2] * u[:, 2:])
    if f[F_G]:
        y = y + (g_matrix[:, 0] * force[:, :1] + g_matrix[:, 1] * force[:, 1:2]
                 + g_matrix[:, 2] * force[:, 2:]) * scale
    e = np.zeros((k, 3))
    if f[F_WHITE]:
        e = c[C_WHITE] * white
    if f[F_WALK]:
        path = np.cumsum(np.vstack([walk_bias[None, :], c[C_WALK_STEP] * walk[:, 0]]), axis=0)
        e = e + path[:-1] * dt + c[C_WALK_1] * walk[:, 0] + c[C_WALK_2] * walk[:, 1]
        walk_bias[:] = path[-1]
    if f[F_MARKOV]:
        previous = np.empty((k, 3))
        level = markov_bias.copy()
        for n in range(k):
            previous[n] = level
            level = c[C_MARKOV_PHI] * level + c[C_MARKOV_STEP] * markov[n, 0]
        e = (e + c[C_MARKOV_MEAN] * previous + c[C_MARKOV_1] * markov[:, 0]
             + c[C_MARKOV_2] * markov[:, 1])
        markov_bias[:] = level
    if f[F_RAMP]:
        t_end = (first_index + np.arange(k)) * dt
        e = e + c[C_RAMP] * (t_end - 0.5 * dt)[:, None] * dt
    if f[F_WHITE] or f[F_WALK] or f[F_MARKOV] or f[F_RAMP]:
        y = y + e / dt if f[F_SAMPLES] else y + e
    if f[F_LIMIT]:
        y = np.minimum(np.maximum(y, -c[C_LIMIT]), c[C_LIMIT])
    if f[F_QUANTUM]:
        on = c[C_QUANTUM] > 0.0
        quantum = np.where(on, c[C_QUANTUM], 1.0)
        if f[F_CARRY]:
            carried = remainder.copy()
            for n in range(k):
                total = carried + y[n]
                y[n] = np.where(on, np.floor(total / quantum + 0.5) * quantum, y[n])
                carried = np.where(on, total - y[n], carried)
            remainder[:] = carried
        else:
            y = np.where(on, np.floor(y / quantum + 0.5) * quantum, y)
    out[:] = y
    return out

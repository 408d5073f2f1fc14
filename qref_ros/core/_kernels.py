"""
Compiled (numba) loops of the batch path: attitude recursion, model samplers, error, LS sums.

Private to qref_ros.core; each kernel has a numpy twin that tests hold equal to rounding
(docs/architecture.md, "compiled twins"): the recursion ``advance``/``advance_model`` ↔
``algorithms.reference_integrate``, the samplers ↔ the numpy models, ``error_vectors`` ↔
``drift.error_vector``, ``accumulate`` ↔ ``drift.DriftAccumulator``. Compiled code is cached
(``cache=True``) beside this file, or, when that directory is not writable, in numba's
user-wide cache; when neither is writable, in ``<tmp>/qref_ros_numba``.

Arguments come in groups: ``alg`` = (kind, n_window, n_prev, coef, normalize) of an
algorithm; ``model`` = (code, k, params, table, half, anchor) of a packed model.
"""
from __future__ import annotations

import math
import os
import tempfile

import numba
from numba import njit
from qref_ros.core.codes import (FRAME_CODES, KERNEL_CONING, KERNEL_THREE_FREQUENCY, KIND_FIRST,
                                 KIND_SECOND, KIND_THIRD)

FRAME_INERTIAL = FRAME_CODES['inertial']
FRAME_BODY = FRAME_CODES['body']

SERIES_LIMIT = 0.125
"""Below this |v|/w (error angles below 0.25 rad) the error vector uses the atan series."""


def _writable(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)


def _ensure_cache_dir() -> None:
    """Point numba at a writable cache when neither its in-tree nor user-wide one is."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), '__pycache__')
    user = os.path.join(os.environ.get('XDG_CACHE_HOME', os.path.expanduser('~/.cache')),
                        'numba')
    if _writable(here) or _writable(user):
        return
    numba.config.CACHE_DIR = os.path.join(tempfile.gettempdir(), 'qref_ros_numba')


_ensure_cache_dir()


@njit(cache=True, nogil=True, inline='always')
def _hamilton(a0, a1, a2, a3, b0, b1, b2, b3):
    """Hamilton product a ∘ b of scalar-first quaternions (as quaternion.multiply)."""
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
            a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@njit(cache=True, nogil=True, inline='always')
def _tact(kind, sx, sy, sz, cx, cy, cz):
    """Tact quaternion ΔΛ from Σθ and the pair correction c (algorithms.tact_quaternions)."""
    s2 = sx * sx + sy * sy + sz * sz
    if kind == KIND_FIRST:
        return 1.0, 0.5 * sx, 0.5 * sy, 0.5 * sz
    if kind == KIND_SECOND:
        return 1.0 - s2 / 8.0, 0.5 * sx, 0.5 * sy, 0.5 * sz
    if kind == KIND_THIRD:  # eqs. (9), (10)
        f = 1.0 - s2 / 24.0
        return 1.0 - s2 / 8.0, 0.5 * (sx * f + cx), 0.5 * (sy * f + cy), 0.5 * (sz * f + cz)
    px = sx + cx
    py = sy + cy
    pz = sz + cz
    angle = math.sqrt(px * px + py * py + pz * pz)
    r = math.sin(0.5 * angle) / angle if angle > 0.0 else 0.5
    return math.cos(0.5 * angle), r * px, r * py, r * pz


@njit(cache=True, nogil=True, inline='always')
def _error(e0, e1, e2, e3, r0, r1, r2, r3, frame):
    """Error vector φ (docs/conventions.md) of Λ_est = e against Λ_ref = r (drift.py)."""
    if frame == FRAME_INERTIAL:  # Λ_est ∘ Λ̃_ref
        w, x, y, z = _hamilton(e0, e1, e2, e3, r0, -r1, -r2, -r3)
    else:  # Λ̃_ref ∘ Λ_est
        w, x, y, z = _hamilton(r0, -r1, -r2, -r3, e0, e1, e2, e3)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    ss = x * x + y * y + z * z
    if w > 0.0 and ss < (SERIES_LIMIT * SERIES_LIMIT) * (w * w):
        # atan(u)/u = Σ (−u²)^k/(2k+1), k ≤ 8, u = |v|/w ≤ 1/8: the first term left out,
        # u¹⁸/19 < 1e-17, is below half an ulp of the result, so this is exact to rounding.
        inv_w = 1.0 / w
        u2 = ss * inv_w * inv_w
        series = 1.0 / 17.0
        series = 1.0 / 15.0 - u2 * series
        series = 1.0 / 13.0 - u2 * series
        series = 1.0 / 11.0 - u2 * series
        series = 1.0 / 9.0 - u2 * series
        series = 1.0 / 7.0 - u2 * series
        series = 0.2 - u2 * series
        series = 1.0 / 3.0 - u2 * series
        ratio = (1.0 - u2 * series) * inv_w
    elif ss > 0.0:
        s = math.sqrt(ss)
        ratio = math.atan2(s, w) / s
    else:
        ratio = 1.0 / w if w > 0.0 else 1.0
    return 2.0 * ratio * x, 2.0 * ratio * y, 2.0 * ratio * z


@njit(cache=True, nogil=True, inline='always')
def _anchor(k, dt, j0, anchor):
    """Exact e^{i k_f j0 dt} into ``anchor`` (f, cos|sin)."""
    t0 = j0 * dt
    for f in range(k.shape[0]):
        anchor[f, 0] = math.cos(k[f] * t0)
        anchor[f, 1] = math.sin(k[f] * t0)


@njit(cache=True, nogil=True, inline='always')
def _precession(m, dt, mp, table, half, anchor, three_frequency):
    """
    Increment (8) of step j (over [t_{j−1}, t_j]) and Λ(t_j), eq. (3) (or (2)); m = j − j0.

    Same formulas as models.PrecessionModel. e^{i k_f t_j} for the three frequencies k
    (model (3)'s; for model (2) they are (k2, k1, k3)) is the exact ``anchor`` value at j0 (the
    multiple of B = len(table) at or below j) times ``table`` [m] = e^{i k_f m dt}: the
    rounding error does not grow, trig runs once per B steps, and the anchors do not depend on
    the chunking. The interval integrals ∫cos(f s) ds = h·sinc(f h/2π)·cos(f t_m) take
    cos/sin(f t_m) (f = k2−k3, 2k1−k2+k3, 2k1+k2−k3, 2k1) as products of
    e^{i k_f t_m} = e^{i k_f t_j}·``half`` (e^{−i k_f h/2}). ``mp`` = (a, bm, bp, w3_harm, ξ, η,
    w3_const, then the four h·sinc factors).
    """
    c1 = anchor[0, 0] * table[m, 0, 0] - anchor[0, 1] * table[m, 0, 1]
    s1 = anchor[0, 1] * table[m, 0, 0] + anchor[0, 0] * table[m, 0, 1]
    c2 = anchor[1, 0] * table[m, 1, 0] - anchor[1, 1] * table[m, 1, 1]
    s2 = anchor[1, 1] * table[m, 1, 0] + anchor[1, 0] * table[m, 1, 1]
    c3 = anchor[2, 0] * table[m, 2, 0] - anchor[2, 1] * table[m, 2, 1]
    s3 = anchor[2, 1] * table[m, 2, 0] + anchor[2, 0] * table[m, 2, 1]
    xi, eta = mp[4], mp[5]
    if three_frequency:  # model (2) in its own frequencies: here k = (k2, k1, k3) of (2)
        r0, r1, r2, r3 = c2 * c1, s2 * c1, s1 * c3, s1 * s3
    else:
        r0 = c1 * c2 - xi * s1 * s2
        r1 = eta * s1 * c3
        r2 = eta * s1 * s3
        r3 = c1 * s2 + xi * s1 * c2
    m1c = c1 * half[0, 0] - s1 * half[0, 1]
    m1s = s1 * half[0, 0] + c1 * half[0, 1]
    m2c = c2 * half[1, 0] - s2 * half[1, 1]
    m2s = s2 * half[1, 0] + c2 * half[1, 1]
    m3c = c3 * half[2, 0] - s3 * half[2, 1]
    m3s = s3 * half[2, 0] + c3 * half[2, 1]
    nc = m1c * m1c - m1s * m1s  # 2k1
    ns = 2.0 * m1c * m1s
    spc = m2c * m3c + m2s * m3s  # k2 − k3
    sps = m2s * m3c - m2c * m3s
    mic = nc * spc + ns * sps  # 2k1 − k2 + k3
    mis = ns * spc - nc * sps
    plc = nc * spc - ns * sps  # 2k1 + k2 − k3
    pls = ns * spc + nc * sps
    a, bm, bp, w3h = mp[0], mp[1], mp[2], mp[3]
    v0 = a * mp[7] * spc + bm * mp[8] * mic - bp * mp[9] * plc
    v1 = -a * mp[7] * sps + bm * mp[8] * mis + bp * mp[9] * pls
    v2 = mp[6] * dt + w3h * mp[10] * nc
    if three_frequency:  # axes of (2) = axes of (3) reordered (2, 0, 1)
        return v2, v0, v1, r0, r1, r2, r3
    return v0, v1, v2, r0, r1, r2, r3


@njit(cache=True, nogil=True, inline='always')
def _coning(m, dt, mp, table, half, anchor):
    """
    Coning increment of step j and Λ(t_j), as models.ConingModel.

    ``mp`` = (axial rate, Ω sin α·h·sinc(Ωh/2π), cos(α/2), sin(α/2)); the phase is Ω t.
    """
    c = anchor[0, 0] * table[m, 0, 0] - anchor[0, 1] * table[m, 0, 1]
    s = anchor[0, 1] * table[m, 0, 0] + anchor[0, 0] * table[m, 0, 1]
    mc = c * half[0, 0] - s * half[0, 1]
    ms = s * half[0, 0] + c * half[0, 1]
    return (mp[0] * dt, -mp[1] * ms, mp[1] * mc, mp[2], 0.0, mp[3] * c, mp[3] * s)


@njit(cache=True, nogil=True, inline='always')
def _window(alg, hist, pending, x, y, z):
    """
    Put θ into the window; when it is full return (True, pending, Σθ, c), c = Σ k_ij θ_i × θ_j.

    ``hist`` holds the n_prev samples before the window, then the window; after a full
    window the last n_prev samples move to the front (θ_0 = 0 before the first update).
    """
    kind, n_window, n_prev, coef, normalize = alg
    size = n_prev + n_window
    hist[n_prev + pending, 0] = x
    hist[n_prev + pending, 1] = y
    hist[n_prev + pending, 2] = z
    pending += 1
    if pending < n_window:
        return False, pending, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    sx = sy = sz = 0.0
    for b in range(n_prev, size):
        sx += hist[b, 0]
        sy += hist[b, 1]
        sz += hist[b, 2]
    cx = cy = cz = 0.0
    for a in range(size):
        for b in range(a + 1, size):
            c = coef[a, b]
            if c != 0.0:
                ax, ay, az = hist[a, 0], hist[a, 1], hist[a, 2]
                bx, by, bz = hist[b, 0], hist[b, 1], hist[b, 2]
                cx += c * (ay * bz - az * by)
                cy += c * (az * bx - ax * bz)
                cz += c * (ax * by - ay * bx)
    for b in range(n_prev):
        hist[b, 0] = hist[size - n_prev + b, 0]
        hist[b, 1] = hist[size - n_prev + b, 1]
        hist[b, 2] = hist[size - n_prev + b, 2]
    return True, 0, sx, sy, sz, cx, cy, cz


@njit(cache=True, nogil=True, inline='always')
def _update(alg, q0, q1, q2, q3, sx, sy, sz, cx, cy, cz):
    """Λ_m = Λ_{m−1} ∘ ΔΛ_m, renormalised when the algorithm asks."""
    kind, n_window, n_prev, coef, normalize = alg
    d0, d1, d2, d3 = _tact(kind, sx, sy, sz, cx, cy, cz)
    e0, e1, e2, e3 = _hamilton(q0, q1, q2, q3, d0, d1, d2, d3)
    if normalize:
        nrm = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3)
        e0 /= nrm
        e1 /= nrm
        e2 /= nrm
        e3 /= nrm
    return e0, e1, e2, e3


@njit(cache=True, nogil=True)
def advance(alg, q, hist, pending, incs, out):
    """
    Continue the recursion over increments ``incs`` (n, 3); Λ after each update into ``out``.

    ``q`` (4,) and ``hist`` (n_prev + n_window, 3) are the state, updated in place; returns
    (updates completed, new pending).
    """
    kind, n_window, n_prev, coef, normalize = alg
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    k01 = coef[0, 1] if n_prev == 1 and n_window == 1 else 0.0
    px, py, pz = hist[0, 0], hist[0, 1], hist[0, 2]
    count = 0
    for i in range(incs.shape[0]):
        x, y, z = incs[i, 0], incs[i, 1], incs[i, 2]
        if n_window == 1:
            # One sample per update: the previous one (if used) stays in registers.
            sx, sy, sz = x, y, z
            cx = k01 * (py * z - pz * y)
            cy = k01 * (pz * x - px * z)
            cz = k01 * (px * y - py * x)
            px, py, pz = x, y, z
        else:
            full, pending, sx, sy, sz, cx, cy, cz = _window(alg, hist, pending, x, y, z)
            if not full:
                continue
        q0, q1, q2, q3 = _update(alg, q0, q1, q2, q3, sx, sy, sz, cx, cy, cz)
        out[count, 0] = q0
        out[count, 1] = q1
        out[count, 2] = q2
        out[count, 3] = q3
        count += 1
    if n_window == 1 and n_prev == 1:
        hist[0, 0], hist[0, 1], hist[0, 2] = px, py, pz
    q[0], q[1], q[2], q[3] = q0, q1, q2, q3
    return count, pending


@njit(cache=True, nogil=True)
def advance_model(model, start, n, dt, alg, q, hist, pending, out, ref_out):
    """
    Run the recursion over steps start+1 … start+n of a packed model.

    Λ_est goes into ``out`` and Λ_ref at the same updates into ``ref_out``; returns (updates
    completed, new pending).

    e^{i k t} comes from the exact anchor at the multiple of the phase table's length at or
    below each step (docs/architecture.md): the numbers do not depend on the chunking.
    """
    kind, n_window, n_prev, coef, normalize = alg
    code, k, mp, table, half, anchor = model
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    k01 = coef[0, 1] if n_prev == 1 and n_window == 1 else 0.0
    px, py, pz = hist[0, 0], hist[0, 1], hist[0, 2]
    count = 0
    size_b = table.shape[0]
    m = (start + 1) % size_b
    _anchor(k, dt, start + 1 - m, anchor)
    coning = code == KERNEL_CONING
    three_frequency = code == KERNEL_THREE_FREQUENCY
    for i in range(n):
        if m == size_b:
            m = 0
            _anchor(k, dt, start + i + 1, anchor)
        if coning:
            x, y, z, r0, r1, r2, r3 = _coning(m, dt, mp, table, half, anchor)
        else:
            x, y, z, r0, r1, r2, r3 = _precession(m, dt, mp, table, half, anchor,
                                                  three_frequency)
        m += 1
        if n_window == 1:
            sx, sy, sz = x, y, z
            cx = k01 * (py * z - pz * y)
            cy = k01 * (pz * x - px * z)
            cz = k01 * (px * y - py * x)
            px, py, pz = x, y, z
        else:
            full, pending, sx, sy, sz, cx, cy, cz = _window(alg, hist, pending, x, y, z)
            if not full:
                continue
        q0, q1, q2, q3 = _update(alg, q0, q1, q2, q3, sx, sy, sz, cx, cy, cz)
        out[count, 0] = q0
        out[count, 1] = q1
        out[count, 2] = q2
        out[count, 3] = q3
        ref_out[count, 0] = r0
        ref_out[count, 1] = r1
        ref_out[count, 2] = r2
        ref_out[count, 3] = r3
        count += 1
    if n_window == 1 and n_prev == 1:
        hist[0, 0], hist[0, 1], hist[0, 2] = px, py, pz
    q[0], q[1], q[2], q[3] = q0, q1, q2, q3
    return count, pending


@njit(cache=True, nogil=True)
def sample(model, start, n, dt, incs, refs):
    """Increments of steps start+1 … start+n into ``incs`` and Λ at their ends into ``refs``."""
    code, k, mp, table, half, anchor = model
    size_b = table.shape[0]
    m = (start + 1) % size_b
    _anchor(k, dt, start + 1 - m, anchor)
    coning = code == KERNEL_CONING
    three_frequency = code == KERNEL_THREE_FREQUENCY
    for i in range(n):
        if m == size_b:
            m = 0
            _anchor(k, dt, start + i + 1, anchor)
        if coning:
            x, y, z, r0, r1, r2, r3 = _coning(m, dt, mp, table, half, anchor)
        else:
            x, y, z, r0, r1, r2, r3 = _precession(m, dt, mp, table, half, anchor,
                                                  three_frequency)
        m += 1
        incs[i, 0], incs[i, 1], incs[i, 2] = x, y, z
        refs[i, 0], refs[i, 1], refs[i, 2], refs[i, 3] = r0, r1, r2, r3


@njit(cache=True, nogil=True)
def accumulate(q_est, q_ref, frame, first_update, step_time, t_center, sums, phi):
    """
    Error φ of each update into ``phi`` and the LS sums of the chunk added to ``sums``.

    ``sums`` = (n, Στ, Στ², Σφ (3), Στφ (3), max |φ|²), τ = t − t_center, t_u = u·step_time;
    the chunk's sums are formed first and added once (as DriftAccumulator.add).
    """
    st = stt = s0 = s1 = s2 = p0 = p1 = p2 = 0.0
    peak = sums[9]
    count = q_est.shape[0]
    for u in range(count):
        fx, fy, fz = _error(q_est[u, 0], q_est[u, 1], q_est[u, 2], q_est[u, 3],
                            q_ref[u, 0], q_ref[u, 1], q_ref[u, 2], q_ref[u, 3], frame)
        tau = (first_update + u + 1) * step_time - t_center
        phi[u, 0] = fx
        phi[u, 1] = fy
        phi[u, 2] = fz
        st += tau
        stt += tau * tau
        s0 += fx
        s1 += fy
        s2 += fz
        p0 += tau * fx
        p1 += tau * fy
        p2 += tau * fz
        mag = fx * fx + fy * fy + fz * fz
        if mag > peak:
            peak = mag
    sums[0] += count
    sums[1] += st
    sums[2] += stt
    sums[3] += s0
    sums[4] += s1
    sums[5] += s2
    sums[6] += p0
    sums[7] += p1
    sums[8] += p2
    sums[9] = peak


@njit(cache=True, nogil=True)
def residual_peak(q_est, q_ref, frame, first_update, step_time, t_center, line):
    """Largest ‖φ_u − (line[1] + line[0]·τ_u)‖² of the errors of Λ_est against Λ_ref."""
    peak = 0.0
    for u in range(q_est.shape[0]):
        fx, fy, fz = _error(q_est[u, 0], q_est[u, 1], q_est[u, 2], q_est[u, 3],
                            q_ref[u, 0], q_ref[u, 1], q_ref[u, 2], q_ref[u, 3], frame)
        tau = (first_update + u + 1) * step_time - t_center
        dx = fx - line[1, 0] - line[0, 0] * tau
        dy = fy - line[1, 1] - line[0, 1] * tau
        dz = fz - line[1, 2] - line[0, 2] * tau
        mag = dx * dx + dy * dy + dz * dz
        if mag > peak:
            peak = mag
    return peak


@njit(cache=True, nogil=True)
def error_vectors(q_est, q_ref, frame, phi):
    """Error vectors φ (m, 3) of Λ_est against Λ_ref, the formula of ``accumulate``."""
    for i in range(q_est.shape[0]):
        phi[i, 0], phi[i, 1], phi[i, 2] = _error(
            q_est[i, 0], q_est[i, 1], q_est[i, 2], q_est[i, 3],
            q_ref[i, 0], q_ref[i, 1], q_ref[i, 2], q_ref[i, 3], frame)


@njit(cache=True, nogil=True)
def max_residual(phi, first_update, step_time, t_center, line):
    """Largest ‖φ_u − (line[1] + line[0]·τ_u)‖² over stored rows, τ_u = u·step_time − t_c."""
    peak = 0.0
    for u in range(phi.shape[0]):
        tau = (first_update + u + 1) * step_time - t_center
        dx = phi[u, 0] - line[1, 0] - line[0, 0] * tau
        dy = phi[u, 1] - line[1, 1] - line[0, 1] * tau
        dz = phi[u, 2] - line[1, 2] - line[0, 2] * tau
        mag = dx * dx + dy * dy + dz * dz
        if mag > peak:
            peak = mag
    return peak

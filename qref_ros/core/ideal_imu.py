"""
What an ideal strapdown IMU reads: mean rate, specific force and its tact integral Δv, field.

An integrating IMU outputs, per tact n over [t_{n−1}, t_n], the increments θ*_n = ∫ω dt and
Δv_n = ∫f dt; its Imu message carries their tact means θ*_n/Δt and Δv_n/Δt. The specific
force of the IMU at the lever arm r (body axes) of a body rotating about its origin in uniform
gravity is f = Λ̃ ∘ (0, 0, g) ∘ Λ + ω̇ × r + ω × (ω × r) (docs/conventions.md). The lever-arm
part integrates in closed form (core.kinematics); the gravity part by a Gauss–Legendre rule
whose error bound for the model's harmonics at Δt is below rounding (``GravityRule``).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray
from qref_ros.core import quaternion as quat
from qref_ros.core.kinematics import lever_arm_velocity, LeverArm, NO_LEVER_ARM
from qref_ros.core.models import RateHarmonics, ReferenceModel

STANDARD_GRAVITY = 9.80665
"""m/s², the default gravity magnitude."""

DEFAULT_MAGNETIC_FIELD = (5.5645e-6, 22.8758e-6, -42.3884e-6)
"""
Reference-frame field (T), x east, y north, z up: SDFormat's default world <magnetic_field>.

48.5 µT, dip 60.9° below the horizontal: a mid-latitude field (docs/imu-errors.md).
"""


def mean_rate(increments: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Mean body rate over each tact, θ*_n / Δt (rad/s): what an Imu message carries."""
    return np.asarray(increments, dtype=float) / dt


def specific_force(q: ArrayLike, gravity: float = STANDARD_GRAVITY) -> NDArray[np.float64]:
    """
    Specific force in body axes at the rotation centre at attitude Λ (m/s²): gravity's part.

    The reference frame has +z up and a uniform gravity field, so at rest the accelerometer
    reads +g along the body axis that points up (REP-145): f_b = Λ̃ ∘ (0, 0, g) ∘ Λ.
    """
    up = np.array([0.0, 0.0, float(gravity)])
    return quat.rotate(quat.conjugate(q), up)


def magnetic_field(q: ArrayLike, field: ArrayLike = DEFAULT_MAGNETIC_FIELD
                   ) -> NDArray[np.float64]:
    """
    Reference-frame field ``field`` (T) seen in the body: B_b = Λ̃ ∘ B ∘ Λ, exactly.

    The specific force's rule; the same bytes as imu.sensor_errors.body_magnetic_field.
    """
    return quat.rotate(quat.conjugate(q), np.asarray(field, dtype=float))


QUADRATURE_TOLERANCE = 2.0 ** -56
"""Bound on the gravity part's quadrature error, relative to g·Δt: below its rounding."""
MAX_NODES = 8
"""Gauss–Legendre nodes per panel at most; more panels split the tact beyond that."""


def derivative_bound(rate_bound: float, top_frequency: float, order: int) -> float:
    """
    Bound of |dⁿf/dtⁿ| / g for the gravity part of the specific force, any t (n = ``order``).

    f_b = Λ̃ ∘ (0, 0, g) ∘ Λ obeys ḟ = −ω × f with |f| = g, and each derivative of a harmonic
    rate obeys |ω⁽ᵏ⁾| ≤ W·Ωᵏ (W = ``rate_bound``, Ω = ``top_frequency``). Leibniz's rule on
    f⁽ⁿ⁺¹⁾ = −Σ C(n, k) ω⁽ᵏ⁾ × f⁽ⁿ⁻ᵏ⁾ then gives |f⁽ⁿ⁾| ≤ g·φₙ with
    φ₀ = 1, φₙ₊₁ = W Σₖ C(n, k) Ωᵏ φₙ₋ₖ: the derivatives of the majorant exp(W(e^{Ωτ} − 1)/Ω).
    """
    phi = [1.0]
    for n in range(order):
        phi.append(rate_bound * sum(math.comb(n, k) * top_frequency ** k * phi[n - k]
                                    for k in range(n + 1)))
    return phi[order]


@dataclass(frozen=True)
class GravityRule:
    """
    A composite Gauss–Legendre rule over one tact: ``panels`` equal panels of ``nodes`` each.

    ``fractions`` are the nodes as fractions of the tact (in (0, 1), ascending) and
    ``weights`` theirs (summing to 1), so ∫ f dt over [t_{n−1}, t_n] ≈ Δt·Σ wₖ f(t_{n−1} +
    cₖΔt). ``error_bound`` bounds the error relative to g·Δt.
    """

    nodes: int
    panels: int
    fractions: NDArray[np.float64]
    weights: NDArray[np.float64]
    error_bound: float

    @property
    def evaluations(self) -> int:
        """Return the attitudes evaluated per tact."""
        return self.nodes * self.panels


def _error_constant(nodes: int) -> float:
    """c_m of the m-node Gauss–Legendre error on [a, b]: c_m (b − a)^{2m+1} f^{(2m)}(ξ)."""
    m = nodes
    return math.factorial(m) ** 4 / ((2 * m + 1) * math.factorial(2 * m) ** 3)


def gravity_rule(harmonics: RateHarmonics, dt: float,
                 tolerance: float = QUADRATURE_TOLERANCE) -> GravityRule:
    """
    Return the cheapest composite Gauss–Legendre rule of error bound ``tolerance`` at ``dt``.

    With P panels of m nodes the error of ∫f over a tact is at most
    c_m Δt^{2m+1} g φ_{2m} / P^{2m} (``derivative_bound``), so P = ⌈Δt (c_m φ_{2m}/tol)^{1/2m}⌉;
    of m = 1 … MAX_NODES the rule with the fewest evaluations m·P is taken (the most nodes
    among equals).
    """
    rate = harmonics.rate_bound()
    frequencies = harmonics.frequencies()
    top = max(frequencies) if frequencies else 0.0
    best = None
    for m in range(1, MAX_NODES + 1):
        scale = _error_constant(m) * derivative_bound(rate, top, 2 * m) / tolerance
        panels = 1 if scale == 0.0 else max(1, math.ceil(dt * scale ** (1.0 / (2 * m))))
        if best is None or m * panels <= best[0] * best[1]:
            best = (m, panels)
    nodes, panels = best  # type: ignore[misc]
    x, w = np.polynomial.legendre.leggauss(nodes)
    offsets = np.arange(panels, dtype=float)[:, None]
    fractions = ((offsets + 0.5 * (x + 1.0)) / panels).reshape(-1)
    weights = np.tile(0.5 * w / panels, panels)
    bound = (_error_constant(nodes) * dt ** (2 * nodes)
             * derivative_bound(rate, top, 2 * nodes) / panels ** (2 * nodes))
    return GravityRule(nodes, panels, fractions, weights, bound)


NODES_PER_CALL = 1 << 16
"""Attitudes evaluated per vectorised call at most (memory stays bounded)."""


def delta_velocity(model: ReferenceModel, first: int, count: int, dt: float,
                   gravity: float = STANDARD_GRAVITY, lever_arm: LeverArm = NO_LEVER_ARM,
                   rule: Optional[GravityRule] = None) -> NDArray[np.float64]:
    """
    Δv_n = ∫ f dt over [t_{n−1}, t_n] for n = first … first + count − 1, m/s, (count, 3).

    f is the specific force of the module docstring. The gravity part is the Gauss–Legendre
    sum of ``rule`` (default ``gravity_rule(model.harmonics, dt)``) at t = (n − 1 + cₖ)·Δt;
    the lever-arm part is core.kinematics.lever_arm_velocity, exact.
    """
    rule = rule or gravity_rule(model.harmonics, dt)
    start = np.arange(first - 1, first - 1 + count, dtype=float)
    out = np.empty((count, 3))
    step = max(1, NODES_PER_CALL // rule.evaluations)
    for lo in range(0, count, step):
        rows = start[lo:lo + step]
        t = (rows[:, None] + rule.fractions) * dt
        force = specific_force(model.quaternion(t), gravity)
        total = rule.weights[0] * force[:, 0]
        for k in range(1, rule.evaluations):  # in node order: the same bits for any batch
            total += rule.weights[k] * force[:, k]
        out[lo:lo + step] = dt * total
    if any(lever_arm):
        out += lever_arm_velocity(model, (start + 0.5) * dt, dt, lever_arm)
    return out

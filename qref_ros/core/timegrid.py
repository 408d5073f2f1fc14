"""
The time grid of every run: tact n ends at t_n = n·Δt and is stamped start + n·Δt (int ns).

Conventions: docs/conventions.md (time and stamps). Importing this module loads no numba.
"""
from __future__ import annotations

from decimal import Decimal, InvalidOperation
import math

from qref_ros.core.checks import positive, refuse

NS_PER_S = 1_000_000_000
WHOLE_NS_TOLERANCE = 1e-6
"""How far from a whole number of nanoseconds dt·1e9 may be (ns)."""
DURATION_TOLERANCE = 1e-9
"""Allowed relative mismatch |steps·dt − duration| / duration."""
MAX_STEPS = 10 ** 10
"""Most tacts one run may have: 10¹⁰ is about 20 minutes offline at 10 M steps/s."""
ROS_TIME_MAX_S = 2 ** 31 - 1
"""builtin_interfaces/Time holds int32 seconds: stamps must lie in [0, 2³¹ − 1] s."""


def tact_ns(dt: float) -> int:
    """Δt in integer nanoseconds; dt must be a positive whole number of nanoseconds."""
    dt = positive('dt', dt)
    scaled = dt * NS_PER_S
    dt_ns = round(scaled) if math.isfinite(scaled) else 0
    if dt_ns < 1 or abs(dt_ns - scaled) > WHOLE_NS_TOLERANCE:
        raise refuse('dt', dt, 'must be a whole number of nanoseconds (stamps are '
                     'start + n·dt in integer ns)')
    return dt_ns


def steps_for(dt: float, duration: float) -> int:
    """Return the number of increments round(duration/dt), after validating both."""
    dt = positive('dt', dt)
    duration = positive('duration', duration)
    ratio = duration / dt
    if not math.isfinite(ratio) or ratio > 2 * MAX_STEPS:
        raise refuse('duration', duration, f'gives {ratio:.3g} steps of dt = {dt!r} s; at '
                     f'most {MAX_STEPS:.0e} are allowed')
    steps = round(ratio)
    if steps < 1 or abs(steps * dt - duration) > DURATION_TOLERANCE * duration:
        low = max(1, math.floor(ratio))
        raise refuse('duration', duration, f'must be a whole number of dt = {dt!r} s steps '
                     f'(e.g. {low * dt!r} or {(low + 1) * dt!r} s)')
    if steps > MAX_STEPS:
        raise refuse('duration', duration, f'gives {steps} steps of dt = {dt!r} s; at most '
                     f'{MAX_STEPS:.0e} are allowed')
    return steps


def stamp_ns_from_seconds(name: str, seconds: object) -> int:
    """
    Integer ns of a time given in seconds since the epoch, exactly as written.

    ``seconds * 1e9`` would round to 256 ns near today's epoch seconds (doubles there are 256
    apart), so the decimal text of the value (a float's shortest repr, or the string given)
    is scaled exactly.
    """
    if isinstance(seconds, bool):
        raise refuse(name, seconds, 'must be a finite number >= 0 s since the epoch')
    text = repr(float(seconds)) if isinstance(seconds, float) else str(seconds).strip()
    try:
        value = Decimal(text)
    except InvalidOperation:
        raise refuse(name, seconds, 'must be a finite number >= 0 s since the epoch') from None
    if not value.is_finite() or value < 0 or value > ROS_TIME_MAX_S:
        raise refuse(name, seconds, f'must be a finite number in [0, {ROS_TIME_MAX_S}] s since '
                     'the epoch (builtin_interfaces/Time)')
    return int((value * NS_PER_S).to_integral_value())


def check_stamps(name: str, first_ns: int, last_ns: int) -> None:
    """Refuse a run whose stamps leave builtin_interfaces/Time (int32 seconds)."""
    if first_ns < 0 or last_ns > ROS_TIME_MAX_S * NS_PER_S + NS_PER_S - 1:
        raise refuse(name, first_ns / NS_PER_S, f'gives stamps up to {last_ns / NS_PER_S:.0f} '
                     f's; builtin_interfaces/Time holds 0 … {ROS_TIME_MAX_S} s')

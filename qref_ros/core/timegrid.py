"""
The time grid of every run: tact n ends at t_n = n·Δt and is stamped start + n·Δt (int ns).

Conventions: docs/conventions.md (time and stamps). Importing this module loads no numba.
"""
from __future__ import annotations

from decimal import Decimal, InvalidOperation
import math

from qref_ros.checks import positive, refuse

NS_PER_S = 1_000_000_000
WHOLE_NS_TOLERANCE = 1e-6
"""How far from a whole number of nanoseconds dt·1e9 may be (ns)."""
DURATION_TOLERANCE = 1e-9
"""Allowed relative mismatch |steps·dt − duration| / duration."""
MAX_STEPS = 10 ** 10
"""Most tacts one run may have (10¹⁰: tens of minutes offline, docs/performance.md)."""
ROS_TIME_MAX_S = 2 ** 31 - 1
"""builtin_interfaces/Time holds int32 seconds: stamps must lie in [0, 2³¹ − 1] s."""
MAX_STAMP_NS = ROS_TIME_MAX_S * NS_PER_S + NS_PER_S - 1
"""The last stamp builtin_interfaces/Time can hold, ns."""
MAX_DURATION_S = float(ROS_TIME_MAX_S)
"""Longest model time of a run (builtin_interfaces/Duration: int32 s, about 68 years)."""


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
    if duration > MAX_DURATION_S:
        raise refuse('duration', duration, f'must be at most {ROS_TIME_MAX_S} s (the model '
                     'time builtin_interfaces/Duration holds, about 68 years)')
    ratio = duration / dt
    if not math.isfinite(ratio) or ratio > 2 * MAX_STEPS:
        raise refuse('duration', duration, f'gives {ratio:.3g} steps of dt = {dt!r} s; at '
                     f'most {MAX_STEPS:.0e} are allowed')
    steps = round(ratio)
    if steps < 1 or abs(steps * dt - duration) > DURATION_TOLERANCE * duration:
        low = max(1, math.floor(ratio))
        examples = ' or '.join(repr(n * dt) for n in (low, low + 1) if math.isfinite(n * dt))
        raise refuse('duration', duration, f'must be a whole number of dt = {dt!r} s steps '
                     f'(e.g. {examples} s)')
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
    rule = 'must be a finite number >= 0 s since the epoch'
    if isinstance(seconds, bool):
        raise refuse(name, seconds, rule)
    text = repr(float(seconds)) if isinstance(seconds, float) else str(seconds).strip()
    try:
        value = Decimal(text)
    except InvalidOperation:
        raise refuse(name, seconds, rule) from None
    if not value.is_finite() or value < 0 or value > ROS_TIME_MAX_S:
        raise refuse(name, text,
                     f'must be a finite number in [0, {ROS_TIME_MAX_S}] s since '
                     'the epoch (builtin_interfaces/Time)', shown=str(text))
    return int((value * NS_PER_S).to_integral_value())


def check_stamps(name: str, first_ns: int, last_ns: int) -> None:
    """Refuse a run whose stamps leave builtin_interfaces/Time (int32 seconds)."""
    if first_ns < 0 or last_ns > MAX_STAMP_NS:
        raise refuse(name, first_ns / NS_PER_S, f'gives stamps up to {last_ns / NS_PER_S:.0f} '
                     f's; builtin_interfaces/Time holds 0 … {ROS_TIME_MAX_S} s')


def check_end(name: str, duration: float, start_ns: int, last_ns: int) -> None:
    """
    Refuse a run started now (tact 0 at ``start_ns``) whose last stamp ROS Time cannot hold.

    ``name`` is how the user gave ``duration`` (e.g. ``--duration``): with no start time
    given, the span is what takes the stamps past 2³¹ − 1 s.
    """
    if last_ns > MAX_STAMP_NS:
        raise refuse(name, duration, f'started now ({start_ns // NS_PER_S} s since the epoch) '
                     f'its stamps would reach {last_ns // NS_PER_S} s; '
                     f'builtin_interfaces/Time holds 0 … {ROS_TIME_MAX_S} s')

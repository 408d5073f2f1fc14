"""Checks of user-given values: one ValueError naming the parameter, the value and the rule."""
from __future__ import annotations

import math
import numbers


def show(value: object) -> str:
    """Show a value as a user wrote it: plain numbers (no ``np.float64(…)``), quoted text."""
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, numbers.Integral):
        return repr(int(value))
    if isinstance(value, numbers.Real):
        return repr(float(value))
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(show(v) for v in value) + ']'
    return repr(value)


def refuse(name: str, value: object, rule: str) -> ValueError:
    """Return the error ``name = value is not allowed: rule``."""
    return ValueError(f'{name} = {show(value)} is not allowed: {rule}')


def finite_real(name: str, value: object) -> float:
    """Return ``value`` as float, or raise ValueError naming the parameter and the rule."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise refuse(name, value, 'must be a finite real number')
    result = float(value)
    if not math.isfinite(result):
        raise refuse(name, value, 'must be a finite real number')
    return result


def positive(name: str, value: object, unit: str = 's') -> float:
    """Return ``value`` as a finite float > 0, or raise ValueError naming the parameter."""
    result = finite_real(name, value)
    if result <= 0.0:
        raise refuse(name, value, f'must be > 0 {unit}'.rstrip())
    return result


def count(name: str, value: object, low: int = 0) -> int:
    """Return ``value`` as an int >= ``low``, or raise ValueError naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise refuse(name, value, f'must be an integer >= {low}')
    return int(value)

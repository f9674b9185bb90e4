"""Small checks shared by every model and node: one place that words the errors.

All checks return the value as a Python ``float`` (or ``int``) so that models built from them
run the 1 kHz hot path on plain floats.
"""

from __future__ import annotations

import math
from typing import Any

from pneutdc_common.errors import ParameterError

__all__ = [
    'as_finite',
    'as_int_at_least',
    'as_nonnegative',
    'as_positive',
    'as_probability',
    'in_range',
]


def _unit(unit: str) -> str:
    return f' {unit}' if unit else ''


def as_finite(name: str, value: Any, unit: str = '') -> float:
    """Return ``value`` as a finite float or raise :class:`ParameterError` naming it.

    Parameters
    ----------
    name : str
        Name of the quantity, used in the error message.
    value : Any
        Value to check; bools are refused (``True`` is not a number of pascals).
    unit : str, optional
        Unit of the quantity, used in the error message.

    Returns
    -------
    float
        The value as a Python float.

    Examples
    --------
    >>> as_finite('static_pressure', 3.51e5, 'Pa')
    351000.0
    """
    if isinstance(value, bool):
        raise ParameterError(f'{name} must be a number{_unit(unit)}, got the boolean {value!r}')
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be a number{_unit(unit)}, got {value!r}') from None
    if not math.isfinite(number):
        raise ParameterError(f'{name} must be finite, got {number!r}{_unit(unit)}')
    return number


def as_positive(name: str, value: Any, unit: str = '') -> float:
    """Return ``value`` as a float > 0 or raise :class:`ParameterError`."""
    number = as_finite(name, value, unit)
    if number <= 0.0:
        raise ParameterError(f'{name} must be > 0{_unit(unit)}, got {number!r}')
    return number


def as_nonnegative(name: str, value: Any, unit: str = '') -> float:
    """Return ``value`` as a float >= 0 or raise :class:`ParameterError`."""
    number = as_finite(name, value, unit)
    if number < 0.0:
        raise ParameterError(f'{name} must be >= 0{_unit(unit)}, got {number!r}')
    return number


def as_probability(name: str, value: Any) -> float:
    """Return ``value`` as a float in [0, 1] or raise :class:`ParameterError`."""
    return in_range(name, value, 0.0, 1.0)


def in_range(
    name: str,
    value: Any,
    low: float,
    high: float,
    unit: str = '',
    *,
    low_inclusive: bool = True,
    high_inclusive: bool = True,
) -> float:
    """Return ``value`` as a float inside [low, high] (bounds optionally open).

    Examples
    --------
    >>> in_range('reference_damping', 1.0, 0.0, 10.0)
    1.0
    """
    number = as_finite(name, value, unit)
    below = number < low if low_inclusive else number <= low
    above = number > high if high_inclusive else number >= high
    if below or above:
        left = '[' if low_inclusive else '('
        right = ']' if high_inclusive else ')'
        raise ParameterError(
            f'{name} must be in {left}{low:g}, {high:g}{right}{_unit(unit)}, got {number!r}'
        )
    return number


def as_int_at_least(name: str, value: Any, minimum: int, unit: str = '') -> int:
    """Return ``value`` as an int >= ``minimum``; floats must be whole numbers.

    Examples
    --------
    >>> as_int_at_least('delay_samples', 1, 1, 'samples')
    1
    """
    if isinstance(value, bool):
        raise ParameterError(f'{name} must be an integer{_unit(unit)}, got {value!r}')
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f'{name} must be an integer{_unit(unit)}, got {value!r}') from None
    if not math.isfinite(number) or number != int(number):
        raise ParameterError(f'{name} must be a whole number{_unit(unit)}, got {value!r}')
    if int(number) < minimum:
        raise ParameterError(f'{name} must be >= {minimum}{_unit(unit)}, got {int(number)}')
    return int(number)

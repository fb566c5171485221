"""Checks of the options of solvers and realizations, when they are constructed.

Each raises `ValueError` naming the option, the value and the allowed range. A value that is
not a concrete Python or NumPy number (e.g. an array under a transformation) is left alone.
"""

import numbers

import numpy as np


def _concrete(value) -> bool:
    return isinstance(value, numbers.Number | np.generic) or (
        isinstance(value, np.ndarray) and value.ndim == 0
    )


def check_integer(owner: str, name: str, value, minimum: int) -> None:
    """`value` is a whole number (not a bool, not a float such as 1.5) `>= minimum`."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral | np.integer):
        raise ValueError(f"{owner} {name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{owner} {name} must be an integer >= {minimum}, got {value}")


def check_tolerance(owner: str, name: str, value) -> None:
    """`value` is a finite real number `>= 0` (NaN, Inf and negative values are refused)."""
    if not _concrete(value):
        return
    if isinstance(value, bool) or isinstance(value, complex):
        raise ValueError(f"{owner} {name} must be a finite number >= 0, got {value!r}")
    x = float(value)
    if not (np.isfinite(x) and x >= 0):
        raise ValueError(f"{owner} {name} must be a finite number >= 0, got {value!r}")


def dtype_tolerance(value: float | None, dtype, *, float64: float, eps_multiple: float) -> float:
    """`value` itself when given; else the default tolerance for arrays of `dtype`:
    `max(float64, eps_multiple * eps)`, `eps` the dtype's machine epsilon. In float64 that is
    `float64` (the documented default); in float32 (`eps = 1.2e-7`) the floor `eps_multiple * eps`,
    a few roundings of the quantity the tolerance is compared with, which an iteration stopped
    at a float64 tolerance never reaches."""
    if value is not None:
        return value
    return max(float64, eps_multiple * float(np.finfo(dtype).eps))


def check_optional_tolerance(owner: str, name: str, value) -> None:
    """`check_tolerance`, with `None` (the dtype's default: `dtype_tolerance`) allowed."""
    if value is not None:
        check_tolerance(owner, name, value)

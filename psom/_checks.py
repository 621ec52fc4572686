"""Input checks shared by the psom modules: real numbers where real numbers are expected."""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["integer", "real_array", "real_number"]


def real_array(v, name):
    """``v`` as a float array; TypeError (naming ``name``) for non-numbers and complex numbers."""
    try:
        raw = np.asarray(v)
        a = None if np.iscomplexobj(raw) else np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of numbers") from None
    if a is None:
        raise TypeError(f"{name} must be real numbers, got complex values")
    return a


def integer(v, name, least):
    """``v`` as an int >= ``least``; TypeError naming ``name`` for a non-integer (2.5 was cut to 2 without a
    word), ValueError below ``least`` (-1 was a numpy error naming nothing)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {v!r}")
    if v < least:
        raise ValueError(f"{name} must be >= {least}, got {v}")
    return int(v)


def real_number(v, name):
    """``v`` as a float; TypeError naming ``name`` unless it is one real number (not bool, str, None or a sequence)."""
    if isinstance(v, (bool, np.bool_, str, bytes)) or np.ndim(v) != 0 or np.asarray(v).dtype.kind not in "iuf":
        raise TypeError(f"{name} must be a number, got {type(v).__name__}")
    return float(v)

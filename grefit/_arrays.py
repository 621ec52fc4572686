"""Input checks shared by the grefit modules: numbers where numbers are expected."""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["float_array", "flag_array", "instance_of", "is_real", "is_whole", "whole_number", "generator"]


def float_array(a, name, unit=None, kinds="iuf"):
    """``a`` as a float64 array; ``TypeError`` naming ``name`` for strings, None, objects, complex or ragged lists.

    ``unit`` (e.g. ``"degrees"``) is named in the message; ``kinds``: the numpy
    dtype kinds accepted (``"biuf"`` lets booleans through as 0 and 1).
    """
    try:
        raw = np.asarray(a)
    except ValueError:  # a ragged list
        raise TypeError(f"{name} must be an array of numbers, got a ragged sequence") from None
    if raw.dtype.kind not in kinds:
        what = f" ({unit})" if unit else ""
        raise TypeError(f"{name} must be an array of numbers{what}, got {type(a).__name__} of dtype {raw.dtype}")
    return raw.astype(np.float64, copy=False)


def flag_array(a, name):
    """``a`` as a bool array; ``ValueError`` naming ``name`` unless it holds booleans or only 0s and 1s.

    (``np.asarray(conf, bool)`` turned confidences such as 0.2 into True.)
    """
    raw = np.asarray(a)
    if raw.dtype.kind == "b":
        return raw
    if raw.dtype.kind not in "iuf" or not np.all((raw == 0) | (raw == 1)):
        raise ValueError(f"{name} must hold booleans (True/False or 0/1), got dtype {raw.dtype}"
                         + ("" if raw.dtype.kind not in "iuf" else " with other values (confidences? compare them "
                            "with a threshold)"))
    return raw.astype(bool)


def instance_of(v, cls, name, optional=False):
    """``v`` unchanged; ``TypeError`` naming ``name`` and ``cls`` unless it is a ``cls`` (or, ``optional``, None).

    (A wrong part -- a hand length for a hand, None for a rig -- failed as an AttributeError deep inside.)
    """
    if isinstance(v, cls) or (optional and v is None):
        return v
    raise TypeError(f"{name} must be a {cls.__module__}.{cls.__qualname__}{' or None' if optional else ''}, "
                    f"got {type(v).__name__}")


def is_real(v):
    """Whether ``v`` is one real number: a Python or numpy int or float, or a 0-d array of one (not a bool or a string).

    (A 0-d array, ``np.array(0.3)`` or ``np.asarray`` of a number, passes ``float()`` and ``np.isfinite``
    as a float does; a ``fractions.Fraction`` does not pass ``np.isfinite`` and is no real number here.)
    """
    if isinstance(v, (bool, np.bool_)):
        return False
    if isinstance(v, (int, float, np.integer, np.floating)):
        return True
    return isinstance(v, np.ndarray) and v.ndim == 0 and v.dtype.kind in "iuf"


def is_whole(v):
    """Whether ``v`` is a whole number: an int, or a float without a fraction (:func:`is_real`; not inf or NaN)."""
    if not is_real(v):
        return False
    if np.asarray(v).dtype.kind in "iuO":  # an integer (O: a Python int beyond int64, which float() overflows)
        return True
    return float(v).is_integer()


def whole_number(v, name):
    """``v`` as an int if it :func:`is_whole`; ``ValueError`` naming ``name`` otherwise (``int()`` cut 5.5 to 5)."""
    if not is_whole(v):
        raise ValueError(f"{name} must be a whole number, got {v!r}")
    return int(v)


def generator(rng):
    """A numpy Generator, or one seeded by the whole number ``rng`` >= 0 (the same draws for the same seed;
    3.0 as 3, as :class:`~grefit.render.RenderStyle` takes its seed)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if is_whole(rng) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise TypeError(f"rng must be a numpy.random.Generator or a seed (a whole number >= 0), got {rng!r}")

"""Input checks shared by the grefit modules: numbers where numbers are expected."""

from __future__ import annotations

import numpy as np

__all__ = ["float_array"]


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

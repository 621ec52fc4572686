"""Node coordinates per axis: equidistant, Chebyshev zeros, or user given."""

from __future__ import annotations

import numpy as np

from ._checks import integer, real_array, real_number

__all__ = ["chebyshev_nodes", "equidistant_nodes", "grid_points", "validate_axes"]


def equidistant_nodes(n, lo=0.0, hi=1.0):
    """``n`` equally spaced node coordinates from ``lo`` to ``hi`` (both included).

    Parameters
    ----------
    n : int, >= 2
    lo, hi : float, ``lo < hi``

    Returns
    -------
    nodes : (n,) float, increasing
    """
    n = _check_count(n)
    lo, hi = _check_interval(lo, hi)
    return _distinct(np.linspace(lo, hi, n), lo, hi)


def chebyshev_nodes(n, lo=-1.0, hi=1.0):
    """The ``n`` Chebyshev zeros ``cos((2j - 1) pi / 2n)`` scaled to ``[lo, hi]``.

    The zeros lie strictly inside the interval; sampling a PSOM's training data
    there instead of equidistantly costs nothing and damps the Runge
    oscillation of the Lagrange basis at the borders (Walter 1997).

    Parameters
    ----------
    n : int, >= 2
    lo, hi : float, ``lo < hi``

    Returns
    -------
    nodes : (n,) float, increasing
    """
    n = _check_count(n)
    lo, hi = _check_interval(lo, hi)
    j = np.arange(n, 0, -1)  # descending j gives ascending cosines
    z = np.cos((2 * j - 1) * np.pi / (2 * n))
    return _distinct(0.5 * (lo + hi) + 0.5 * (hi - lo) * z, lo, hi)


def grid_points(axes):
    """All node positions of the rectangular grid spanned by ``axes``.

    Parameters
    ----------
    axes : sequence of m (n_i,) arrays

    Returns
    -------
    points : (n_1, ..., n_m, m) float
    """
    axes = validate_axes(axes)
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack(mesh, axis=-1)


def validate_axes(axes, name="axes"):
    """Return ``axes`` as a tuple of float arrays, or raise ValueError/TypeError."""
    if isinstance(axes, np.ndarray) and axes.ndim == 1:
        raise TypeError(f"{name} must be a sequence of 1-D arrays (one per axis), not a single 1-D array; wrap it: [{name}]")
    try:
        items = list(axes)
    except TypeError:
        raise TypeError(f"{name} must be a sequence of 1-D arrays, got {type(axes).__name__}") from None
    if not items:
        raise ValueError(f"{name} must hold at least one axis")
    out = []
    for i, a in enumerate(items):
        a = real_array(a, f"{name}[{i}]")
        if a.ndim != 1:
            raise ValueError(f"{name}[{i}] must be 1-D, got shape {a.shape}")
        if a.size < 2:
            raise ValueError(f"{name}[{i}] needs at least 2 node coordinates, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}[{i}] holds non-finite node coordinates")
        d = np.diff(a)
        if np.any(d == 0):
            raise ValueError(f"{name}[{i}] has repeated node coordinates")
        if np.any(d < 0):
            raise ValueError(f"{name}[{i}] must be strictly increasing")
        out.append(a.copy())  # the caller's array may be float already: do not share it
    return tuple(out)


def _check_count(n):
    return integer(n, "n", 2)


def _check_interval(lo, hi):
    lo, hi = real_number(lo, "lo"), real_number(hi, "hi")
    if not (np.isfinite(lo) and np.isfinite(hi)) or not lo < hi:
        raise ValueError(f"need finite lo < hi, got lo={lo}, hi={hi}")
    return lo, hi


def _distinct(nodes, lo, hi):
    """``nodes`` unless rounding made two of them equal (``hi - lo`` too small for n nodes)."""
    if not np.all(np.diff(nodes) > 0):
        raise ValueError(f"lo={lo} and hi={hi} are too close for {nodes.size} distinct node coordinates")
    return nodes

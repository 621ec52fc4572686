"""Lagrange basis functions and their first derivatives, batched.

The 1-D basis is evaluated in the first barycentric ("modified Lagrange") form
``l_j(s) = w_j * prod_{k != j} (s - x_k)`` with barycentric weights
``w_j = 1 / prod_{k != j} (x_j - x_k)``.  The products that leave out one
factor are built from prefix and suffix products, so nothing is divided by
``s - x_k``: the basis and its derivative are exact at the nodes and smooth
next to them (Higham 2004 shows this form is backward stable).
"""

from __future__ import annotations

import numpy as np

__all__ = ["barycentric_weights", "lagrange_basis", "tensor_basis"]


def barycentric_weights(nodes):
    """Barycentric weights ``w_j = 1 / prod_{k != j} (x_j - x_k)``.

    Parameters
    ----------
    nodes : (..., n) float

    Returns
    -------
    w : (..., n) float
    """
    x = np.asarray(nodes, dtype=float)
    diff = x[..., :, None] - x[..., None, :]
    n = x.shape[-1]
    diff[..., np.arange(n), np.arange(n)] = 1.0
    return 1.0 / np.prod(diff, axis=-1)


def _products_leaving_one_out(f):
    """For factors ``f`` (..., n): ``out[..., j] = prod_{k != j} f[..., k]``."""
    ones = np.ones(f.shape[:-1] + (1,))
    prefix = np.cumprod(np.concatenate([ones, f[..., :-1]], axis=-1), axis=-1)
    suffix = np.cumprod(np.concatenate([ones, f[..., :0:-1]], axis=-1), axis=-1)[..., ::-1]
    return prefix * suffix


def lagrange_basis(nodes, s, weights=None, derivative=True):
    """1-D Lagrange basis ``l_j(s)`` and ``dl_j/ds`` at a batch of positions.

    Parameters
    ----------
    nodes : (n,) or (B, n) float
        Node coordinates (per query when 2-D, as in a Local PSOM's windows).
    s : (B,) float
        Positions.
    weights : (n,) or (B, n) float, optional
        Precomputed :func:`barycentric_weights` of ``nodes``.
    derivative : bool
        Also return the derivative.

    Returns
    -------
    l : (B, n) float
    dl : (B, n) float, only with ``derivative``
    """
    x = np.asarray(nodes, dtype=float)
    s = np.asarray(s, dtype=float)
    w = barycentric_weights(x) if weights is None else weights
    f = s[:, None] - x  # (B, n): the factors s - x_k
    excl = _products_leaving_one_out(f)  # prod_{k != j}(s - x_k)
    l = w * excl
    if not derivative:
        return l
    n = f.shape[-1]
    # d/ds prod_{k != j}(s - x_k) = sum_{k != j} prod_{i not in {j, k}}(s - x_i):
    # the leave-one-out products of the row j whose own factor is set to 1.
    g = np.broadcast_to(f[:, None, :], f.shape[:1] + (n, n)).copy()
    g[:, np.arange(n), np.arange(n)] = 1.0
    excl2 = _products_leaving_one_out(g)  # (B, j, k)
    excl2[:, np.arange(n), np.arange(n)] = 0.0
    dl = w * excl2.sum(axis=-1)
    return l, dl


def tensor_basis(per_axis, derivative=True):
    """Tensor-product basis ``H_a(s) = prod_i l^(i)_{a_i}(s_i)`` and its gradient.

    Parameters
    ----------
    per_axis : sequence of m tuples ``(l_i, dl_i)``, each (B, n_i)
        1-D bases from :func:`lagrange_basis`.
    derivative : bool

    Returns
    -------
    H : (B, N) float, ``N = prod n_i`` in C order of the node grid
    dH : (B, m, N) float, ``dH[:, i] = dH/ds_i``; only with ``derivative``
    """
    m = len(per_axis)
    B = per_axis[0][0].shape[0]

    def outer(factors):
        out = factors[0]
        for f in factors[1:]:
            out = (out[:, :, None] * f[:, None, :]).reshape(B, -1)
        return out

    H = outer([la[0] for la in per_axis])
    if not derivative:
        return H
    dH = np.empty((B, m, H.shape[1]))
    for i in range(m):
        dH[:, i] = outer([per_axis[k][1] if k == i else per_axis[k][0] for k in range(m)])
    return H, dH

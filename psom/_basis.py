"""Lagrange basis functions and their first derivatives, batched.

The 1-D basis is evaluated in the first barycentric ("modified Lagrange") form
``l_j(s) = w_j * prod_{k != j} (s - x_k)`` with barycentric weights
``w_j = 1 / prod_{k != j} (x_j - x_k)``.  The products that leave out one
factor are built from prefix and suffix products, so nothing is divided by
``s - x_k``: the basis and its derivative are exact at the nodes and smooth
next to them (Higham 2004 shows this form is backward stable).

Internally batches run in a transposed ``(n, B)`` layout: every elementwise
operation then sweeps one contiguous row of B queries.
"""

from __future__ import annotations

import numpy as np

from ._checks import real_array

__all__ = ["barycentric_weights", "lagrange_basis", "lagrange_columns", "contract_grid", "tensor_basis"]


def barycentric_weights(nodes):
    """Barycentric weights ``w_j = 1 / prod_{k != j} (x_j - x_k)``.

    Parameters
    ----------
    nodes : (..., n) float

    Returns
    -------
    w : (..., n) float
    """
    x = real_array(nodes, "nodes")
    if x.ndim < 1 or x.shape[-1] < 1:
        raise ValueError(f"nodes must have shape (..., n) with n >= 1, got {x.shape}")
    diff = x[..., :, None] - x[..., None, :]
    n = x.shape[-1]
    diff[..., np.arange(n), np.arange(n)] = 1.0
    with np.errstate(over="ignore", under="ignore"):  # reported below, as a ValueError
        prod = np.prod(diff, axis=-1)
    if not np.all(np.isfinite(prod)) or np.any(prod == 0):
        raise ValueError("nodes must be finite and distinct, with products of their differences within float range "
                         "(repeated node coordinates have no Lagrange basis)")
    return 1.0 / prod


def lagrange_columns(nodes, s, weights, derivative=True):
    """:func:`lagrange_basis` in the transposed layout ``(n, B)`` used internally.

    The leave-one-out products ``prod_{k != j}(s - x_k)`` and their derivatives
    come from prefix and suffix products carried together with their
    derivatives (forward mode), one pass each way over the n nodes.

    Parameters
    ----------
    nodes : (n,) or (n, B) float
    s : (B,) float
    weights : (n,) or (n, B) float, barycentric weights of ``nodes``

    Returns
    -------
    l, dl : (n, B) float each (``dl`` is None without ``derivative``)
    """
    x = nodes if nodes.ndim == 2 else nodes[:, None]
    w = weights if weights.ndim == 2 else weights[:, None]
    f = s[None, :] - x
    n = f.shape[0]
    shape = (n, s.shape[0])
    pv, sv = np.empty(shape), np.empty(shape)
    pv[0] = 1.0
    sv[n - 1] = 1.0
    for i in range(1, n):
        np.multiply(pv[i - 1], f[i - 1], out=pv[i])
    for i in range(n - 2, -1, -1):
        np.multiply(sv[i + 1], f[i + 1], out=sv[i])
    l = pv * sv
    l *= w
    if not derivative:
        return l, None
    pd, sd = np.empty(shape), np.empty(shape)
    pd[0] = 0.0
    sd[n - 1] = 0.0
    for i in range(1, n):
        pd[i] = pd[i - 1] * f[i - 1] + pv[i - 1]
    for i in range(n - 2, -1, -1):
        sd[i] = sd[i + 1] * f[i + 1] + sv[i + 1]
    dl = pd * sv
    dl += pv * sd
    dl *= w
    return l, dl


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
    x = real_array(nodes, "nodes")
    s = np.atleast_1d(real_array(s, "s"))
    if s.ndim != 1:
        raise ValueError(f"s must be a scalar or have shape (B,), got {s.shape}")
    # NaN passed through as a NaN basis (manifold() refuses it): the same answer here
    if not np.all(np.isfinite(s)):
        raise ValueError("s holds NaN or inf")
    if not np.all(np.isfinite(x)):
        raise ValueError("nodes holds NaN or inf")
    if x.ndim not in (1, 2) or x.shape[-1] < 1 or (x.ndim == 2 and x.shape[0] != s.size):
        raise ValueError(f"nodes must have shape (n,) or ({s.size}, n) for s of shape {s.shape}, got {x.shape}")
    w = barycentric_weights(x) if weights is None else real_array(weights, "weights")
    if w.shape != x.shape:
        raise ValueError(f"weights must have the shape of nodes {x.shape}, got {w.shape}")
    return _lagrange_basis(x, s, w, derivative)


def _lagrange_basis(nodes, s, weights, derivative=True):
    """:func:`lagrange_basis` without the argument checks (float arrays of matching shapes)."""
    l, dl = lagrange_columns(nodes.T, s, weights.T, derivative)
    return (l.T, dl.T) if derivative else l.T


def contract_grid(WT, per_axis):
    """``w(s)`` and ``dw/ds`` of a grid network without forming ``H``.

    Contracts the last grid axis by one matrix product with the (shared)
    weights, the others one by one: far less work than building the
    ``(B, N)`` tensor-product basis and its m derivatives.

    Parameters
    ----------
    WT : (d * n_1 * ... * n_{m-1}, n_m) float
        The weights ``(n_1, ..., n_m, d)`` with d moved to the front, reshaped.
    per_axis : sequence of m ``(l, dl)``, each (n_i, B)
        From :func:`lagrange_columns`; ``dl`` may be None (no derivative).

    Returns
    -------
    w : (d, B) float
    dw : list of m (d, B) float (empty without derivatives)
    """
    l, dl = per_axis[-1]
    V = WT @ l
    dV = [] if dl is None else [WT @ dl]
    for k in range(len(per_axis) - 2, -1, -1):
        l, dl = per_axis[k]
        n = l.shape[0]
        V3 = V.reshape(-1, n, V.shape[-1])
        new = [_reduce_axis(t.reshape(V3.shape), l) for t in dV]
        if dl is not None:
            new.insert(0, _reduce_axis(V3, dl))
        V, dV = _reduce_axis(V3, l), new
    return V, dV


def _reduce_axis(T, b):
    """``sum_j T[:, j, :] * b[j, :]`` for T (R, n, B), b (n, B)."""
    return np.einsum("rnb,nb->rb", T, b)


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
    try:
        items = list(per_axis)
    except TypeError:
        raise TypeError(f"per_axis must be a sequence of (l, dl) pairs, got {type(per_axis).__name__}") from None
    if not items:
        raise ValueError("per_axis must hold at least one axis' (l, dl) pair")
    pairs, B = [], None
    for i, item in enumerate(items):
        # lagrange_basis(..., derivative=False) returns l alone, an array: indexing it gave an IndexError
        if isinstance(item, np.ndarray) or not isinstance(item, (tuple, list)) or len(item) != 2:
            raise ValueError(f"per_axis[{i}] must be a pair (l, dl) as lagrange_basis returns it "
                             f"(with derivative=False: (l, None)), got {type(item).__name__}")
        l = real_array(item[0], f"per_axis[{i}][0]")
        if l.ndim != 2 or (B is not None and l.shape[0] != B):
            raise ValueError(f"per_axis[{i}][0] must have shape ({'B' if B is None else B}, n_{i}), got {l.shape}")
        B = l.shape[0]
        dl = None
        if derivative:
            if item[1] is None:
                raise ValueError(f"per_axis[{i}][1] is None: derivative=True needs each axis' dl")
            dl = real_array(item[1], f"per_axis[{i}][1]")
            if dl.shape != l.shape:
                raise ValueError(f"per_axis[{i}][1] must have the shape of per_axis[{i}][0] {l.shape}, got {dl.shape}")
        pairs.append((l, dl))
    return _tensor_basis(pairs, derivative)


def _tensor_basis(per_axis, derivative=True):
    """:func:`tensor_basis` on checked input (the networks' own calls)."""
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

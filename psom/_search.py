"""Batched best-match search: the continuous minimisation behind ``complete``.

``E(s) = sum_k p_k (x_k - w_k(s))^2`` is minimised by a Levenberg-Marquardt
iteration run on all queries at once: the damping ``lambda`` is kept per
query, divided by 10 after an accepted step and multiplied by 10 after a
rejected one (Walter 1997); the iterate is projected onto a box in ``S``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CompletionResult", "Schedule", "solve_spd"]


@dataclass
class CompletionResult:
    """What :meth:`PSOM.complete` returns.

    Attributes
    ----------
    x : (d,) or (B, d) float
        The completed vectors ``w(s*)``: every component, inputs included, read
        off the manifold at the best match.
    s : (m,) or (B, m) float
        Best-match positions in the parameter manifold ``S``.
    cost : () or (B,) float
        ``E(s*) = sum_k p_k (x_k - w_k(s*))^2`` under the final weights.
    converged : () or (B,) bool
        The iteration met its tolerance (a local minimum was reached) before
        ``max_iter``.
    outside : () or (B,) bool
        ``s*`` left the node range on some axis (extrapolation: be suspicious).
    n_iter : () or (B,) int
        Levenberg-Marquardt iterations spent, summed over all trials.
    n_trials : () or (B,) int
        Start points tried (1 = no restart).
    """

    x: np.ndarray
    s: np.ndarray
    cost: np.ndarray
    converged: np.ndarray
    outside: np.ndarray
    n_iter: np.ndarray
    n_trials: np.ndarray

    def _squeeze(self):
        return CompletionResult(*(np.asarray(v)[0] for v in (
            self.x, self.s, self.cost, self.converged, self.outside, self.n_iter, self.n_trials)))


class Schedule:
    """Component weights that change over the iterations of the search, ``p(t)``.

    Used for goal priorities: auxiliary goals start with small weights that
    decay to zero while the primary weights stay fixed, so that the final
    steps minimise the primary goal alone and the solution lies exactly in its
    solution set, at the place the auxiliary goals steered it to.

    Parameters
    ----------
    table : (T, d) array_like of float >= 0
        ``p(t) = table[min(t, T - 1)]``: row ``t`` holds the weights of
        iteration ``t``; the last row holds from then on.
    """

    def __init__(self, table):
        self.table = table

    @classmethod
    def decay(cls, primary, auxiliary, steps=10, kind="linear"):
        """Primary weights fixed, auxiliary weights decaying to zero in ``steps``.

        Parameters
        ----------
        primary, auxiliary : (d,) array_like of float >= 0
        steps : int >= 1
            Iterations until the auxiliary weights reach zero.
        kind : {"linear", "geometric"}
            Linear ramp ``1 - t/steps`` or halving per iteration (then 0 at
            ``steps``).
        """
        primary = np.asarray(primary, dtype=float)
        auxiliary = np.asarray(auxiliary, dtype=float)
        if primary.shape != auxiliary.shape or primary.ndim != 1:
            raise ValueError(f"primary and auxiliary must be 1-D of one length, got {primary.shape} and {auxiliary.shape}")
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
        t = np.arange(steps + 1)
        if kind == "linear":
            f = 1.0 - t / steps
        elif kind == "geometric":
            f = 0.5 ** t
            f[-1] = 0.0
        else:
            raise ValueError(f"kind must be 'linear' or 'geometric', got {kind!r}")
        return cls(primary[None, :] + f[:, None] * auxiliary[None, :])

    def validated(self, d):
        """The table as a (T, d) float array, checked against dimension ``d``."""
        table = np.asarray(self.table, dtype=float)
        if table.ndim != 2 or table.shape[1] != d or table.shape[0] < 1:
            raise ValueError(f"Schedule table must have shape (T, {d}), got {table.shape}")
        if not np.all(np.isfinite(table)) or np.any(table < 0):
            raise ValueError("Schedule table must hold finite weights p >= 0")
        if not np.any(table[-1] > 0):
            raise ValueError("Schedule's final weights must have a positive component")
        return table

    def __repr__(self):
        return f"Schedule(table shape {np.shape(self.table)})"


def solve_spd(A, b):
    """Solve the batch of small symmetric positive definite systems ``A x = b``.

    A Cholesky factorisation unrolled over the (small) matrix size and
    vectorised over the batch: far cheaper than a LAPACK call per query.

    Parameters
    ----------
    A : (B, m, m) float
    b : (B, m) float

    Returns
    -------
    x : (B, m) float
    """
    m = A.shape[-1]
    if m > 8:
        return np.linalg.solve(A, b[..., None])[..., 0]
    L = [[None] * m for _ in range(m)]
    for j in range(m):
        acc = A[:, j, j].copy()
        for k in range(j):
            acc -= L[j][k] ** 2
        L[j][j] = np.sqrt(np.maximum(acc, 1e-300))
        for i in range(j + 1, m):
            acc = A[:, i, j].copy()
            for k in range(j):
                acc -= L[i][k] * L[j][k]
            L[i][j] = acc / L[j][j]
    y = [None] * m
    for i in range(m):
        acc = b[:, i].copy()
        for k in range(i):
            acc -= L[i][k] * y[k]
        y[i] = acc / L[i][i]
    x = [None] * m
    for i in reversed(range(m)):
        acc = y[i].copy()
        for k in range(i + 1, m):
            acc -= L[k][i] * x[k]
        x[i] = acc / L[i][i]
    return np.stack(x, axis=-1)


def levenberg_marquardt(evaluate, x, weights, s, lo, hi, max_iter, tol, steps_fixed_after, atol=0.0):
    """Minimise ``sum_k p_k(t) (w_k(s) - x_k)^2`` for a batch of queries.

    Parameters
    ----------
    evaluate : callable ``(s (b, m), idx (b,)) -> (w (b, d), Jt (b, m, d))``
        The manifold and its transposed Jacobian for the queries ``idx``.
    x : (B, d) float, NaN-free
    weights : callable ``t -> (B, d)`` float
    s : (B, m) float, start positions (inside the box)
    lo, hi : (m,) float, the search box
    max_iter : int
    tol : float, relative tolerance on steps (fraction of the box) and cost
    steps_fixed_after : int, the weights no longer change from this iteration
    atol : float, a cost at or below this counts as an exact match

    Returns
    -------
    s, cost, converged, n_iter : (B, m), (B,), (B,) bool, (B,) int
    """
    B, m = s.shape
    s = s.copy()
    atol = np.broadcast_to(np.asarray(atol, dtype=float), (B,))
    span = hi - lo
    all_idx = np.arange(B)
    w, Jt = evaluate(s, all_idx)
    r = w - x
    p = weights(0)
    cost = np.einsum("bd,bd->b", p * r, r)
    diag = np.einsum("bmd,bd,bmd->b", Jt, p, Jt) / m
    lam = 1e-3 * diag + 1e-12
    converged = np.zeros(B, bool)
    n_iter = np.zeros(B, int)
    active = all_idx
    eye = np.eye(m)
    for t in range(max_iter):
        if active.size == 0:
            break
        pa = weights(t)[active]
        ra = r[active]
        Ja = Jt[active]
        if t > 0 and t <= steps_fixed_after:
            cost[active] = np.einsum("bd,bd->b", pa * ra, ra)
        ca = cost[active]
        PJ = Ja * pa[:, None, :]
        A = np.einsum("bid,bjd->bij", PJ, Ja)
        g = np.einsum("bid,bd->bi", PJ, ra)
        la = lam[active]
        delta = -solve_spd(A + la[:, None, None] * eye, g)
        s_try = np.clip(s[active] + delta, lo, hi)
        w_try, J_try = evaluate(s_try, active)
        r_try = w_try - x[active]
        c_try = np.einsum("bd,bd->b", pa * r_try, r_try)
        n_iter[active] += 1
        accept = c_try < ca
        step = np.max(np.abs(s_try - s[active]) / span, axis=1)
        acc_idx = active[accept]
        s[acc_idx] = s_try[accept]
        r[acc_idx] = r_try[accept]
        Jt[acc_idx] = J_try[accept]
        cost[acc_idx] = c_try[accept]
        lam[active] = np.where(accept, la * 0.1, la * 10.0)
        if t >= steps_fixed_after:
            small = (ca - c_try <= tol * ca) | (step <= tol) | (c_try <= atol[active])
            # a rejected step with huge damping: no descent direction is left
            stuck = ~accept & (la > 1e8 * (np.einsum("bii->b", A) / m + 1e-300))
            done = (accept & small) | stuck | (~accept & (step <= tol))
            converged[active[done]] = True
            active = active[~done]
    return s, cost, converged, n_iter

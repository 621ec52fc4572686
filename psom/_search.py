"""Batched best-match search: the continuous minimisation behind ``complete``.

``E(s) = sum_k p_k (x_k - w_k(s))^2`` is minimised by a Levenberg-Marquardt
iteration run on all queries at once: the damping ``lambda`` is kept per
query, divided by 10 after a step whose decrease the Gauss-Newton model
predicted well and multiplied by 10 after a rejected or a poorly predicted
one (:func:`damping_factor`; Walter 1997 divides after every accepted step);
the iterate is projected onto a box in ``S``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import integer, real_array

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
        ``max_iter``.  Far off the manifold on axes of very different spans
        (radians beside millimetres) a heavily damped step can meet the gain
        tolerance short of the minimum: there it means "stopped" (README,
        psom section, "Units of the axes").
    outside : () or (B,) bool
        ``s*`` left the node range on some axis (extrapolation: be suspicious),
        or, with a search box no wider than the node range (``margin=0``),
        is held on its border while the cost still pulls outwards; also set
        (with ``converged`` false) where the cost overflowed to inf.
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
        primary = real_array(primary, "primary")
        auxiliary = real_array(auxiliary, "auxiliary")
        if primary.shape != auxiliary.shape or primary.ndim != 1:
            raise ValueError(f"primary and auxiliary must be 1-D of one length, got {primary.shape} and {auxiliary.shape}")
        for name, v in (("primary", primary), ("auxiliary", auxiliary)):
            if not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueError(f"{name} must hold finite weights p >= 0")
        if not np.any(primary > 0):
            raise ValueError("primary must have a positive component: the auxiliary weights decay to zero")
        steps = integer(steps, "steps", 1)  # TypeError for 2.0, as every count in psom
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
        table = real_array(self.table, "Schedule table")
        if table.ndim != 2 or table.shape[1] != d or table.shape[0] < 1:
            raise ValueError(f"Schedule table must have shape (T, {d}), got {table.shape}")
        if not np.all(np.isfinite(table)) or np.any(table < 0):
            raise ValueError("Schedule table must hold finite weights p >= 0")
        if not np.any(table[-1] > 0):
            raise ValueError("Schedule's final weights must have a positive component")
        return table

    def __repr__(self):
        return f"Schedule(table shape {np.shape(self.table)})"


def solve_spd(A, b, damping=None):
    """Solve a batch of small symmetric positive definite systems ``A x = b``.

    A Cholesky factorisation unrolled over the (small) matrix size and
    vectorised over the batch (the batch is the last axis): far cheaper than a
    LAPACK call per query.

    Parameters
    ----------
    A : (m, m, B) float, or a nested list with ``A[i][j]`` (B,) for j <= i
        Only the lower triangle is read.
    b : (m, B) float
    damping : (B,) float, optional
        Added to the diagonal (Levenberg-Marquardt's ``lambda``).

    Returns
    -------
    x : (m, B) float
    """
    m = len(b)
    if m > 8:
        M = np.array([[A[max(i, j)][min(i, j)] for j in range(m)] for i in range(m)]).transpose(2, 0, 1)
        if damping is not None:
            M = M + damping[:, None, None] * np.eye(m)
        return np.linalg.solve(M, np.asarray(b).T[..., None])[..., 0].T
    L = [[None] * m for _ in range(m)]
    for j in range(m):
        acc = A[j][j] + damping if damping is not None else A[j][j].copy()
        for k in range(j):
            acc -= L[j][k] ** 2
        L[j][j] = np.sqrt(np.maximum(acc, 1e-300))
        for i in range(j + 1, m):
            acc = A[i][j].copy()
            for k in range(j):
                acc -= L[i][k] * L[j][k]
            L[i][j] = acc / L[j][j]
    y = [None] * m
    for i in range(m):
        acc = b[i].copy()
        for k in range(i):
            acc -= L[i][k] * y[k]
        y[i] = acc / L[i][i]
    x = [None] * m
    for i in reversed(range(m)):
        acc = y[i].copy()
        for k in range(i + 1, m):
            acc -= L[k][i] * x[k]
        x[i] = acc / L[i][i]
    return np.stack(x)


#: the gain ratio above which an accepted step lowers the damping, and below
#: which it raises it (between the two it stays)
GOOD_GAIN, POOR_GAIN = 0.75, 0.25


def gain_ratio(actual, d, g, A):
    """The cost's actual decrease over the decrease the Gauss-Newton model predicts.

    For ``C(s) = sum_k p_k r_k^2`` with ``g = J^T P r`` and ``A = J^T P J``, the
    model predicts ``2 g.d - d^T A d`` for the step ``s -> s - d``.  Where the
    residual at the minimum is large, the model misjudges the curvature (the
    second derivatives of w times r are left out): a step can then lower the
    cost by a sliver and still be accepted, and without this ratio the damping
    kept falling, so the iteration swung across the minimum until its
    iterations ran out.

    Parameters
    ----------
    actual : (B,) float
        The cost's decrease ``C(s) - C(s - d)``.
    d : (m, B) float
        The step taken, after clipping to the box.
    g : (m, B) float
        ``J^T P r`` at ``s`` (zero on frozen coordinates).
    A : nested list, ``A[i][j]`` (B,) for j <= i
        The lower triangle of ``J^T P J`` at ``s`` (a frozen coordinate's row
        and column those of the identity).

    Returns
    -------
    rho : (B,) float
        Where the model predicts no decrease (a clipped or a zero step): +inf
        if the cost fell, else 0.
    """
    m = len(d)
    pred = 2.0 * (g * d).sum(0)
    for i in range(m):
        pred -= A[i][i] * d[i] * d[i]
        for j in range(i):
            pred -= 2.0 * A[i][j] * d[i] * d[j]
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(pred > 0, actual / np.where(pred > 0, pred, 1.0), np.where(actual > 0, np.inf, 0.0))
    return rho


def damping_factor(accepted, rho):
    """Levenberg-Marquardt's damping update: /10 after a step the model predicted
    well, x10 after a rejected step or one that gained less than a quarter of
    the prediction, unchanged between (Fletcher's rule, with Marquardt's
    factors).

    Parameters
    ----------
    accepted : (B,) bool
        Whether the step lowered the cost.
    rho : (B,) float
        :func:`gain_ratio`; NaN counts as poor.

    Returns
    -------
    factor : (B,) float
        0.1, 1 or 10, the damping's multiplier.
    """
    return np.where(accepted & (rho > GOOD_GAIN), 0.1, np.where(accepted & (rho >= POOR_GAIN), 1.0, 10.0))


def levenberg_marquardt(evaluate, x, p, table, s, lo, hi, max_iter, tol, atol, ftol=1e-7):
    """Minimise ``sum_k p_k(t) (w_k(s) - x_k)^2`` for a batch of queries.

    Everything runs in the transposed layout (the batch last), on a working
    set that shrinks as queries converge.

    Parameters
    ----------
    evaluate : callable ``(s (m, b), idx (b,)) -> (w (d, b), J (m, d, b))``
        The manifold and its Jacobian (``J[i] = dw/ds_i``) for the queries
        ``idx`` (positions in this call's batch).
    x : (d, B) float, NaN-free
    p : (d, B) float or None
        Fixed weights; or None with ``table``.
    table : (T, d) float or None
        Weights per iteration, ``p(t) = table[min(t, T - 1)]``.
    s : (m, B) float, start positions (inside the box)
    lo, hi : (m,) float, the search box; or (m, B), one box per query
    max_iter : int
    tol : float, a step below this fraction of the box ends the iteration
    atol : (B,) float, a cost at or below this counts as an exact match
    ftol : float, an accepted step that lowers the cost by less than this
        fraction ends the iteration (a minimum with a non-zero residual, where
        s may creep along a flat valley for many steps)

    Returns
    -------
    s, cost, converged, n_iter : (m, B), (B,), (B,) bool, (B,) int
    """
    m, B = s.shape
    per_query = np.ndim(lo) == 2  # a box per query, (m, B)
    lo_c, hi_c = (lo, hi) if per_query else (lo[:, None], hi[:, None])
    span = hi_c - lo_c
    steps_fixed = 0 if table is None else table.shape[0] - 1

    def weights(t, P):
        return P if table is None else table[min(t, steps_fixed)][:, None]

    out_s, out_cost = s.copy(), np.empty(B)
    out_conv, out_iter = np.zeros(B, bool), np.zeros(B, int)
    idx = np.arange(B)
    S, X, P, At = s.copy(), x, p, np.asarray(atol, dtype=float)
    w, J = evaluate(S, idx)
    R = w - X
    pt = weights(0, P)
    C = (pt * R * R).sum(0)
    # damping relative to J^T P J alone: an absolute floor (it was 1e-12) swamps
    # the curvature of a map whose dw/ds is small in the user's units (s in
    # encoder counts, w in metres), and the first tiny step passed ftol as
    # converged; the floor only keeps lam > 0 where J^T P J = 0
    lam = np.maximum(1e-3 * (pt * (J * J).sum(0)).sum(0) / m, 1e-290)
    for t in range(max_iter):
        if idx.size == 0:
            break
        pt = weights(t, P)
        if 0 < t <= steps_fixed:
            C = (pt * R * R).sum(0)
        PJ = J * pt
        A = [[(PJ[i] * J[j]).sum(0) for j in range(i + 1)] for i in range(m)]
        g = (PJ * R).sum(1)
        # Active set: a coordinate on the box whose descent direction points
        # out of it is frozen, so the others take the step that is right for
        # the constrained problem (plain clipping would zig-zag).
        frozen = ((S <= lo_c) & (g > 0)) | ((S >= hi_c) & (g < 0))
        if frozen.any():
            g = np.where(frozen, 0.0, g)
            A = [[np.where(frozen[i] | frozen[j], float(i == j), A[i][j]) for j in range(i + 1)] for i in range(m)]
        S_try = np.clip(S - solve_spd(A, g, lam), lo_c, hi_c)
        w_t, J_t = evaluate(S_try, idx)
        R_t = w_t - X
        C_t = (pt * R_t * R_t).sum(0)
        out_iter[idx] += 1
        acc = C_t < C
        step = (np.abs(S_try - S) / span).max(0)
        d = S - S_try
        rho = gain_ratio(C - C_t, d, g, A)
        S = np.where(acc, S_try, S)
        R = np.where(acc, R_t, R)
        J = np.where(acc, J_t, J)
        C_old, C = C, np.where(acc, C_t, C)
        lam_old, lam = lam, lam * damping_factor(acc, rho)
        if t < steps_fixed:
            continue
        small = (C_old - C_t <= ftol * C_old) | (step <= tol) | (C_t <= At)
        # a rejected step with huge damping: no descent direction is left
        trace = sum(A[i][i] for i in range(m)) / m
        stuck = ~acc & (lam_old > 1e8 * (trace + 1e-300))
        done = (acc & small) | stuck | (~acc & (step <= tol))
        if done.any():
            fin = idx[done]
            out_s[:, fin], out_cost[fin], out_conv[fin] = S[:, done], C[done], True
            keep = ~done
            idx, S, R, J, C, lam, X, At = idx[keep], S[:, keep], R[:, keep], J[:, :, keep], C[keep], lam[keep], X[:, keep], At[keep]
            if per_query:
                lo_c, hi_c, span = lo_c[:, keep], hi_c[:, keep], span[:, keep]
            if P is not None:
                P = P[:, keep]
    if idx.size:
        out_s[:, idx], out_cost[idx] = S, C
    return out_s, out_cost, out_conv, out_iter

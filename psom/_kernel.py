"""The compiled best-match search for full-grid PSOMs (numba).

The same algorithm as :func:`psom._search.levenberg_marquardt` plus the
discrete start and the restarts of :meth:`psom.PSOM.complete`, written per
query and run in parallel over the batch.  The numpy engine stays the
reference (``net.engine = "numpy"``); the tests hold the two together.

Per query and iteration the manifold and its Jacobian are contracted axis by
axis (last axis first), as :func:`psom._basis.contract_grid` does, so the cost
is about ``2 N d / n_last`` multiply-adds rather than ``N d (m + 1)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# numba freezes these globals at compile time, and its on-disk cache watches this file only:
# after changing them in _search, edit this file too (or clear psom/__pycache__)
from ._search import GOOD_GAIN, POOR_GAIN


@njit(cache=True, inline="always", fastmath=True, error_model="numpy")
def _basis_1d(x, w, n, s, l, dl):
    """Lagrange basis values l[:n] and derivatives dl[:n] at s (first barycentric form)."""
    pv = 1.0
    pd = 0.0
    for j in range(n):  # prefix products of the factors before j, with derivatives
        l[j] = pv
        dl[j] = pd
        f = s - x[j]
        pd = pd * f + pv
        pv = pv * f
    sv = 1.0
    sd = 0.0
    for j in range(n - 1, -1, -1):  # times the suffix products after j
        lj = l[j] * sv
        dlj = dl[j] * sv + l[j] * sd
        f = s - x[j]
        sd = sd * f + sv
        sv = sv * f
        l[j] = w[j] * lj
        dl[j] = w[j] * dlj


@njit(cache=True, fastmath=True, error_model="numpy")
def _evaluate(s, m, counts, nodes, bw, Wt, L, DL, V, D, V2, D2, w_out, J_out):
    """w(s) into w_out (dc,), dw/ds into J_out (m, dc)."""
    for i in range(m):
        _basis_1d(nodes[i], bw[i], counts[i], s[i], L[i], DL[i])
    k = m - 1
    n = counts[k]
    R = Wt.shape[0]
    for r in range(R):
        acc = 0.0
        accd = 0.0
        for a in range(n):
            acc += Wt[r, a] * L[k, a]
            accd += Wt[r, a] * DL[k, a]
        V[r] = acc
        D[k, r] = accd
    for k in range(m - 2, -1, -1):
        n = counts[k]
        R2 = R // n
        for q in range(R2):
            acc = 0.0
            accd = 0.0
            for a in range(n):
                v = V[q * n + a]
                acc += v * L[k, a]
                accd += v * DL[k, a]
            V2[q] = acc
            D2[k, q] = accd
        for j in range(k + 1, m):
            for q in range(R2):
                acc = 0.0
                for a in range(n):
                    acc += D[j, q * n + a] * L[k, a]
                D2[j, q] = acc
        for q in range(R2):
            V[q] = V2[q]
        for j in range(k, m):
            for q in range(R2):
                D[j, q] = D2[j, q]
        R = R2
    dc = w_out.shape[0]
    for c in range(dc):
        w_out[c] = V[c]
        for j in range(m):
            J_out[j, c] = D[j, c]


@njit(cache=True, inline="always")
def _damping_factor(accept, rho):
    """_search.damping_factor for one query: accept bool, rho float -> 0.1, 1.0 or 10.0.

    Written as its two ``>``/``>=`` tests so that a NaN ratio raises the damping
    there and here alike (``rho < POOR_GAIN`` would leave it unchanged).
    """
    if accept and rho > GOOD_GAIN:
        return 0.1
    if accept and rho >= POOR_GAIN:
        return 1.0
    return 10.0


@njit(cache=True, error_model="numpy")
def _lm(s, xb, Pb, table, use_table, lo, hi, span, max_iter, tol, ftol, atol,
        m, counts, nodes, bw, Wt, L, DL, V, D, V2, D2):
    """Levenberg-Marquardt for one query from s (modified in place); returns cost, converged, iterations."""
    dc = xb.shape[0]
    w = np.empty(dc)
    J = np.empty((m, dc))
    wt = np.empty(dc)
    Jt = np.empty((m, dc))
    r = np.empty(dc)
    rt = np.empty(dc)
    s_try = np.empty(m)
    A = np.empty((m, m))
    M = np.empty((m, m))
    g = np.empty(m)
    y = np.empty(m)
    delta = np.empty(m)
    T = table.shape[0]
    steps_fixed = T - 1 if use_table else 0
    p = Pb if not use_table else table[0]
    _evaluate(s, m, counts, nodes, bw, Wt, L, DL, V, D, V2, D2, w, J)
    cost = 0.0
    diag = 0.0
    for c in range(dc):
        r[c] = w[c] - xb[c]
        cost += p[c] * r[c] * r[c]
        for i in range(m):
            diag += p[c] * J[i, c] * J[i, c]
    lam = max(1e-3 * diag / m, 1e-290)  # relative, as in _search.levenberg_marquardt
    nit = 0
    for t in range(max_iter):
        if use_table:
            p = table[min(t, steps_fixed)]
        if t > 0 and t <= steps_fixed:
            cost = 0.0
            for c in range(dc):
                cost += p[c] * r[c] * r[c]
        for i in range(m):
            gi = 0.0
            for c in range(dc):
                gi += p[c] * J[i, c] * r[c]
            g[i] = gi
            for j in range(i + 1):
                a = 0.0
                for c in range(dc):
                    a += p[c] * J[i, c] * J[j, c]
                A[i, j] = a
                A[j, i] = a
        # active set: freeze a coordinate on the box whose descent points out of it
        for i in range(m):
            if (s[i] <= lo[i] and g[i] > 0) or (s[i] >= hi[i] and g[i] < 0):
                g[i] = 0.0
                for j in range(m):
                    A[i, j] = 0.0
                    A[j, i] = 0.0
                A[i, i] = 1.0
        # Cholesky of A + lam I, in place in the lower triangle of M
        for i in range(m):
            for j in range(m):
                M[i, j] = A[i, j]
            M[i, i] += lam
        for j in range(m):
            acc = M[j, j]
            for k in range(j):
                acc -= M[j, k] * M[j, k]
            M[j, j] = np.sqrt(max(acc, 1e-300))
            for i in range(j + 1, m):
                acc = M[i, j]
                for k in range(j):
                    acc -= M[i, k] * M[j, k]
                M[i, j] = acc / M[j, j]
        for i in range(m):
            acc = g[i]
            for k in range(i):
                acc -= M[i, k] * y[k]
            y[i] = acc / M[i, i]
        for i in range(m - 1, -1, -1):
            acc = y[i]
            for k in range(i + 1, m):
                acc -= M[k, i] * delta[k]
            delta[i] = acc / M[i, i]
        step = 0.0
        for i in range(m):
            v = s[i] - delta[i]
            v = min(max(v, lo[i]), hi[i])
            s_try[i] = v
            step = max(step, abs(v - s[i]) / span[i])
        _evaluate(s_try, m, counts, nodes, bw, Wt, L, DL, V, D, V2, D2, wt, Jt)
        c_try = 0.0
        for c in range(dc):
            rt[c] = wt[c] - xb[c]
            c_try += p[c] * rt[c] * rt[c]
        nit += 1
        accept = c_try < cost
        # the gain ratio, as in _search.gain_ratio
        pred = 0.0
        for i in range(m):
            y[i] = s[i] - s_try[i]  # y is free again after the solve: the step taken
        for i in range(m):
            ad = 0.0
            for j in range(m):
                ad += A[i, j] * y[j]
            pred += y[i] * (2.0 * g[i] - ad)
        if pred > 0:
            rho = (cost - c_try) / pred
        else:
            rho = np.inf if c_try < cost else 0.0
        c_old = cost
        lam_old = lam
        if accept:
            for i in range(m):
                s[i] = s_try[i]
            for c in range(dc):
                r[c] = rt[c]
                for i in range(m):
                    J[i, c] = Jt[i, c]
            cost = c_try
        lam *= _damping_factor(accept, rho)
        if t < steps_fixed:
            continue
        small = (c_old - c_try <= ftol * c_old) or (step <= tol) or (c_try <= atol)
        trace = 0.0
        for i in range(m):
            trace += A[i, i]
        stuck = (not accept) and lam_old > 1e8 * (trace / m + 1e-300)
        if (accept and small) or stuck or ((not accept) and step <= tol):
            return cost, True, nit
    return cost, False, nit


def _complete_grid(nodes, counts, bw, Wt, Wn, x, P, table, use_table, s0, use_s0, lo, hi,
                  max_iter, n_trials, tol, ftol, threshold, atol,
                  out_s, out_cost, out_conv, out_iter, out_trials):
    """Discrete start, LM and restarts for every query (rows of x), in parallel."""
    B, dc = x.shape
    m = counts.shape[0]
    N = Wn.shape[0]
    nmax = nodes.shape[1]
    R0 = Wt.shape[0]
    K = max(n_trials - (1 if use_s0 else 0), 1)
    K = min(K, N)
    span = hi - lo
    strides = np.empty(m, np.int64)
    acc_stride = 1
    for i in range(m - 1, -1, -1):
        strides[i] = acc_stride
        acc_stride *= counts[i]
    for b in prange(B):
        L = np.empty((m, nmax))
        DL = np.empty((m, nmax))
        V = np.empty(R0)
        D = np.empty((m, R0))
        V2 = np.empty(R0)
        D2 = np.empty((m, R0))
        xb = x[b]
        Pb = P[b]
        p0 = table[0] if use_table else Pb
        # the K nodes closest under the first weights, best first (insertion)
        rank = np.full(K, -1, np.int64)
        rdist = np.full(K, np.inf)
        for a in range(N):
            dist = 0.0
            for c in range(dc):
                e = Wn[a, c] - xb[c]
                dist += p0[c] * e * e
            if dist < rdist[K - 1]:
                k = K - 1
                while k > 0 and rdist[k - 1] > dist:
                    rdist[k] = rdist[k - 1]
                    rank[k] = rank[k - 1]
                    k -= 1
                rdist[k] = dist
                rank[k] = a
        best_cost = np.inf
        best_conv = False
        s = np.empty(m)
        for trial in range(n_trials):
            if trial == 0 and use_s0:
                for i in range(m):
                    s[i] = min(max(s0[b, i], lo[i]), hi[i])
            else:
                k = trial - (1 if use_s0 else 0)
                if k >= K:
                    break
                a = rank[k]
                for i in range(m):
                    ai = (a // strides[i]) % counts[i]
                    v = nodes[i, ai]
                    if ai == 0:
                        v += (nodes[i, 1] - nodes[i, 0]) / 3.0
                    if ai == counts[i] - 1:
                        v -= (nodes[i, ai] - nodes[i, ai - 1]) / 3.0
                    s[i] = v
            cost, conv, nit = _lm(s, xb, Pb, table, use_table, lo, hi, span, max_iter, tol, ftol, atol[b],
                                  m, counts, nodes, bw, Wt, L, DL, V, D, V2, D2)
            out_iter[b] += nit
            out_trials[b] += 1
            if cost < best_cost or out_trials[b] == 1:  # the first trial counts even at cost inf
                best_cost = cost
                best_conv = conv
                for i in range(m):
                    out_s[b, i] = s[i]
            if best_cost <= threshold[b]:
                break
        out_cost[b] = best_cost
        out_conv[b] = best_conv


#: the batch in parallel over the cores; small batches run serially, where
#: waking the thread pool would cost more than the search itself
complete_grid_parallel = njit(cache=True, parallel=True, error_model="numpy")(_complete_grid)
complete_grid_serial = njit(cache=True, error_model="numpy")(_complete_grid)


def complete_grid(*args):
    """:func:`_complete_grid`, parallel for batches of 64 queries and more."""
    fn = complete_grid_parallel if args[5].shape[0] >= 64 else complete_grid_serial
    fn(*args)

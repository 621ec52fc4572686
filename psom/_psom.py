"""The Parameterized Self-Organizing Map and its Local variant."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ._basis import _lagrange_basis, _tensor_basis, barycentric_weights, contract_grid, lagrange_columns
from ._checks import integer, real_array, real_number
from ._nodes import grid_points, validate_axes
from ._search import CompletionResult, Schedule, levenberg_marquardt
from ._threads import one_blas_thread

__all__ = ["PSOM", "LocalPSOM"]


class PSOM:
    """A continuous associative memory through a grid of reference vectors.

    The manifold ``w(s) = sum_a H_a(s) w_a`` passes through every reference
    vector ``w_a``; ``H_a`` is the product of 1-D Lagrange polynomials over the
    node coordinates of each axis.  Which components of ``x`` are inputs is
    chosen per query by the weights ``p`` of :meth:`complete`, so one network
    maps forward, backward, or any mix.

    Parameters
    ----------
    axes : sequence of m (n_i,) float arrays
        Node coordinates per axis, strictly increasing (equidistant, Chebyshev
        zeros, or anything else; see :func:`psom.chebyshev_nodes`), in units
        that give the axes comparable spans: the search's damping is one
        number for all axes (radians beside millimetres converge worse far
        off the manifold; README, psom section).
    weights : (n_1, ..., n_m, d) float array
        The reference vectors (training samples) at the grid nodes.
    margin : float or (m,) floats, default 0.1
        The search box in ``S``: each axis' node range widened by this
        fraction of its span on both sides (one fraction per axis where
        given as m numbers: e.g. a box that ends exactly at joint limits
        lying beyond Chebyshev nodes of different counts).

    Attributes
    ----------
    m : int, manifold dimension
    d : int, embedding dimension
    axes : tuple of m arrays, read-only
    weights : (n_1, ..., n_m, d) array, read-only; assign a new array to
        change the reference vectors (what is derived from them follows)
    shape : tuple, ``(n_1, ..., n_m)``
    """

    def __init__(self, axes, weights, margin=0.1):
        self._axes = tuple(_read_only(a) for a in validate_axes(axes))
        self._weights = _read_only(_validate_weights(weights, self._axes))
        self.margin = margin  # after the axes: a per-axis margin is checked against their number
        self._prepare()

    def __setstate__(self, state):
        # pickle and deepcopy hand back writeable copies, and views (the flat weights) as separate arrays:
        # lock the copies again and derive the rest anew, or an in-place edit would desynchronise them
        self.__dict__.update(state)
        self._axes = tuple(_read_only(a) for a in self._axes)
        self._weights = _read_only(self._weights)
        self._margin = _validate_margin(self._margin, len(self._axes))  # a per-axis array locked again
        self._prepare()

    # The network's state is derived from axes and weights: edited in place
    # (or weights replaced without a refresh) the manifold, the search and
    # basis() @ weights disagreed without a word.
    @property
    def axes(self):
        """tuple of m (n_i,) read-only arrays: the node coordinates per axis."""
        return self._axes

    @property
    def weights(self):
        """(n_1, ..., n_m, d) read-only array: the reference vectors; assigning one re-derives the network."""
        return self._weights

    @weights.setter
    def weights(self, value):
        self._weights = _read_only(_validate_weights(value, self._axes))
        self._weights_changed()

    @property
    def margin(self):
        """float >= 0 or (m,) floats >= 0 (read-only array): the search box's margin, a fraction of each axis' span."""
        return self._margin

    @margin.setter
    def margin(self, value):
        self._margin = _validate_margin(value, len(self._axes))

    # -- construction -----------------------------------------------------

    @classmethod
    def from_function(cls, axes, func, **kwargs):
        """Build the network by sampling ``func`` at the grid nodes.

        Parameters
        ----------
        axes : sequence of m (n_i,) arrays
        func : callable ``(N, m) -> (N, d)``
            Evaluated once on all node positions (C order).
        **kwargs : passed to the constructor (``margin``; for :class:`LocalPSOM` also ``window``, ``max_shifts``).
        """
        axes = validate_axes(axes)
        if not callable(func):
            raise TypeError(f"func must be a callable (N, m) -> (N, d), got {type(func).__name__}")
        pts = grid_points(axes)
        shape = pts.shape[:-1]
        vals = real_array(func(pts.reshape(-1, len(axes))), "func's return value")
        if vals.ndim != 2 or vals.shape[0] != pts[..., 0].size:
            raise ValueError(f"func must return an (N, d) array for N={pts[..., 0].size} node positions, got shape {vals.shape}")
        if not np.all(np.isfinite(vals)):
            raise ValueError(f"func returned non-finite values at {int((~np.isfinite(vals)).any(axis=1).sum())} node positions")
        return cls(axes, vals.reshape(shape + (vals.shape[1],)), **kwargs)

    def _prepare(self):
        self.m = len(self.axes)
        self.shape = self.weights.shape[:-1]
        self._bw = [_axis_weights(a, i) for i, a in enumerate(self.axes)]
        self._node_s = grid_points(self.axes).reshape(-1, self.m)
        self._node_idx = np.stack(np.unravel_index(np.arange(int(np.prod(self.shape))), self.shape), axis=-1)
        self._a_lo = np.array([a[0] for a in self.axes])
        self._a_hi = np.array([a[-1] for a in self.axes])
        self._weights_changed()

    def _weights_changed(self):
        """Refresh what is derived from the weights (after construction or learning)."""
        self.d = self.weights.shape[-1]
        self._W = self.weights.reshape(-1, self.d)
        # weights with d first, last grid axis last: the layout contract_grid wants
        self._WT = np.moveaxis(self.weights, -1, 0).reshape(-1, self.shape[-1]).copy()
        self._var = self._W.var(axis=0)
        self._trees = {}
        self._col_cache = {}

    @property
    def box(self):
        """(lo, hi) : the search box in ``S``, each (m,)."""
        return self._box(self.margin)

    def _box(self, margin):
        """The node range widened by ``margin`` (a float or (m,)) of each axis' span: (lo, hi), each (m,)."""
        span = self._a_hi - self._a_lo
        return self._a_lo - margin * span, self._a_hi + margin * span

    # -- evaluation -------------------------------------------------------

    def manifold(self, s):
        """The manifold point ``w(s)``.

        Parameters
        ----------
        s : (m,) or (B, m) float

        Returns
        -------
        w : (d,) or (B, d) float
        """
        s2, single = self._as_batch(s, self.m, "s")
        w = self._manifold_for(s2)
        return w[0] if single else w

    __call__ = manifold

    def jacobian(self, s):
        """The Jacobian ``dw/ds``.

        Parameters
        ----------
        s : (m,) or (B, m) float

        Returns
        -------
        J : (d, m) or (B, d, m) float
        """
        s2, single = self._as_batch(s, self.m, "s")
        J = self._blocked(self._jacobian_block, s2, self._eval_elements(True))
        return J[0] if single else J

    def _jacobian_block(self, s):
        per_axis = [lagrange_columns(self.axes[i], s[:, i], self._bw[i]) for i in range(self.m)]
        return np.stack(contract_grid(self._WT, per_axis)[1]).transpose(2, 1, 0)

    def basis(self, s):
        """The basis functions ``H_a(s)`` of all N nodes (C order), (N,) or (B, N)."""
        s2, single = self._as_batch(s, self.m, "s")
        H = self._basis(s2, derivative=False)
        return H[0] if single else H

    def _basis(self, s, derivative=True):
        per_axis = [_lagrange_basis(self.axes[i], s[:, i], self._bw[i], derivative=derivative) for i in range(self.m)]
        if not derivative:
            per_axis = [(l, None) for l in per_axis]
        return _tensor_basis(per_axis, derivative=derivative)

    # -- associative completion ------------------------------------------

    def complete(self, x, p, s0=None, *, max_iter=50, max_restarts=4, tol=1e-10, ftol=1e-7, restart_cost=1e-4, margin=None):
        """Associative completion: the best match ``s*`` of ``x`` under ``p``.

        Parameters
        ----------
        x : (d,) or (B, d) float
            Queries; components with ``p_k = 0`` are outputs and may be NaN.
        p : (d,) or (B, d) float >= 0, or :class:`Schedule`
            Component weights of the cost ``sum_k p_k (x_k - w_k(s))^2``;
            a :class:`Schedule` changes them over the iterations.  They also
            set the inputs' scales: inputs in units of very different
            spread (pixels beside metres) need weights near ``1 / var_k``.
        s0 : (m,) or (B, m) float, optional
            Warm start (the previous frame, the current pose), tried first;
            clipped to the search box (:attr:`box`).
        max_iter : int
            Levenberg-Marquardt iterations per trial.
        max_restarts : int
            Further trials from the distance-ranked nodes while the cost stays
            above ``restart_cost``.
        tol : float
            Convergence when the step is below this fraction of the box, or
            the residual below this fraction of the input spread.
        ftol : float
            Convergence when an accepted step lowers the cost by less than
            this fraction (a minimum whose residual is not zero).
        restart_cost : float
            Restart threshold as a fraction of the spread of the input
            components (``sum_k p_k var_k`` over the nodes); the default
            1e-4 restarts while the residual exceeds about 1 % of that spread,
            so that queries without an exact solution do not run every
            restart.  For exact inverse queries, where a local minimum under
            that threshold would be a wrong answer, lower it (1e-12: an
            ordinary 3-DOF arm's 1.1 % of such answers off by up to 4 mm
            vanish for 2 % more time) and, for a strongly nonlinear map, raise
            ``max_restarts`` (e.g. 30); ``cost`` of the result tells the
            cases apart.
        margin : float or (m,) floats, optional
            Overrides the network's search-box margin for this call.

        Returns
        -------
        CompletionResult
        """
        x2, P, schedule, single = self._check_query(x, p)
        B = x2.shape[0]
        if s0 is not None:
            s0 = self._as_batch(s0, self.m, "s0")[0]
            if s0.shape[0] not in (1, B):
                raise ValueError(f"s0 must have shape ({self.m},) or ({B}, {self.m}), got {s0.shape}")
            s0 = np.broadcast_to(s0, (B, self.m))
        # as every count in psom: TypeError for a non-integer (5.0), ValueError below 0
        max_iter, max_restarts = integer(max_iter, "max_iter", 0), integer(max_restarts, "max_restarts", 0)
        tol, ftol, restart_cost = (_non_negative(v, name) for v, name in
                                   ((tol, "tol"), (ftol, "ftol"), (restart_cost, "restart_cost")))
        margin = self.margin if margin is None else _validate_margin(margin, self.m)
        span = self._a_hi - self._a_lo
        lo, hi = self._box(margin)

        # Only the input components (p > 0 somewhere) enter the search: the
        # iteration evaluates the manifold on those columns alone.
        if schedule is None:
            cols = np.flatnonzero(np.any(P > 0, axis=0))
            table, Pc = None, P[:, cols]
        else:
            cols = np.flatnonzero(np.any(schedule > 0, axis=0))
            table, Pc = schedule[:, cols], None
        xc = x2[:, cols]
        out = self._complete_columns(cols, xc, None if table is not None else Pc, table, s0, lo, hi,
                                     max_iter, max_restarts, (tol, ftol), restart_cost)
        best_s = out[0]
        w = self._manifold_for(best_s)
        eps = 1e-9 * span
        outside = np.any((best_s < self._a_lo - eps) | (best_s > self._a_hi + eps), axis=1)
        # With a box no wider than the node range (margin 0) s* cannot leave it:
        # a best match held on the border while the cost pulls outwards marks
        # a query beyond the trained region as well.
        on_lo, on_hi = best_s <= lo + eps, best_s >= hi - eps
        held = ~outside & np.any(on_lo | on_hi, axis=1)
        if held.any():
            p_last = P[held] if schedule is None else np.broadcast_to(schedule[-1], (int(held.sum()), self.d))
            g = np.einsum("bk,bkm->bm", p_last * (w[held] - x2[held]), self.jacobian(best_s[held]))
            scale = (p_last @ self._var)[:, None] + 1e-300
            pull = 1e-6 * scale / span
            outside[held] = np.any((on_lo[held] & (g > pull)) | (on_hi[held] & (g < -pull)), axis=1)
        cost = out[1]
        if schedule is not None and max_iter < schedule.shape[0]:
            # the iterations ended before the final row was in force (iteration
            # t uses row t, so max_iter = T - 1 still ends on row T - 2):
            # report the cost under the final weights, as documented
            cost = ((w - x2) ** 2) @ schedule[-1]
        # a cost that overflowed (inputs near 1e155 and beyond): no converged
        # answer, and a query beyond the trained region by any measure
        finite = np.isfinite(cost)
        res = CompletionResult(w, best_s, cost, out[2] & finite, outside | ~finite, out[3], out[4])
        return res._squeeze() if single else res

    #: queries per block of the numpy search: keeps a block's temporaries in cache (fewer on a big grid)
    chunk = 2048

    #: the search engines this class offers (see :attr:`engine`)
    engines = ("numba", "numpy")
    _engine = "numba"

    @property
    def engine(self):
        """The search engine, one of :attr:`engines`.

        "numba": the compiled, parallel search (:mod:`psom._kernel`); "numpy":
        the vectorised reference implementation.  Both give the same results,
        up to rounding; where several positions fit a query equally well (a
        component that no weighted input depends on) rounding decides the
        restart that wins, and the two may return different ``s`` of one cost.
        Setting another name is a ValueError (it used to run the numpy search
        silently, and "numba" on a LocalPSOM searched the whole grid).
        """
        return self._engine

    @engine.setter
    def engine(self, value):
        if not isinstance(value, str) or value not in self.engines:
            raise ValueError(f"engine must be one of {', '.join(map(repr, self.engines))} for a "
                             f"{type(self).__name__}, got {value!r}")
        self._engine = value

    def _complete_columns(self, cols, x, P, table, s0, lo, hi, max_iter, max_restarts, tol, restart_cost):
        """Discrete start, LM search and restarts on the input columns ``cols``.

        Each trial runs over all queries still above the restart threshold, in
        blocks of :attr:`chunk`, so that the few hard queries that need
        restarts share their iterations.
        """
        B = x.shape[0]
        dc = cols.size
        if table is None:
            p_first = p_final = P
        else:
            p_first = np.broadcast_to(table[0], (B, dc))
            p_final = np.broadcast_to(table[-1], (B, dc))
        tol, ftol = tol
        scale = p_final @ self._var[cols] + 1e-300
        threshold = restart_cost * scale
        atol = (tol ** 2) * scale

        n_trials_max = max_restarts + 1
        if self.engine == "numba":
            return self._complete_compiled(cols, x, P, table, s0, lo, hi, max_iter, n_trials_max, tol, ftol,
                                           threshold, atol)
        # far beyond the manifold the cost overflows: the result says so (cost inf, converged False,
        # outside True), as the compiled engine's does, without numpy's warnings
        with one_blas_thread(), np.errstate(over="ignore", invalid="ignore"):
            return self._complete_vectorised(cols, x, P, p_first, table, s0, lo, hi, max_iter, n_trials_max, tol,
                                             ftol, threshold, atol)

    def _complete_vectorised(self, cols, x, P, p_first, table, s0, lo, hi, max_iter, n_trials_max, tol, ftol,
                             threshold, atol):
        """The numpy search: trials from ranked nodes (or ``s0``) over the queries still above ``threshold``."""
        B = x.shape[0]
        # a big grid's blocks are smaller: their temporaries grow with the grid
        chunk = max(1, min(integer(self.chunk, "chunk", 1), self._block_elements // self._search_elements(cols.size)))
        n_nodes = max(n_trials_max - (1 if s0 is not None else 0), 1)
        ranked = np.concatenate([self._rank_nodes(x[c:c + chunk], p_first[c:c + chunk], n_nodes, cols)
                                 for c in range(0, B, chunk)])

        best_s = np.zeros((B, self.m))
        best_cost = np.full(B, np.inf)
        best_conv = np.zeros(B, bool)
        n_iter = np.zeros(B, int)
        n_trials = np.zeros(B, int)
        todo = np.arange(B)
        for trial in range(n_trials_max):
            if todo.size == 0:
                break
            if s0 is not None and trial == 0:
                start = np.clip(s0[todo], lo, hi)
            else:
                k = trial - (1 if s0 is not None else 0)
                if k >= ranked.shape[1]:
                    break
                start = self._node_start(ranked[todo, k])
            for c in range(0, todo.size, chunk):
                idx = todo[c:c + chunk]
                s, cost, conv, nit = self._search(cols, x[idx].T, None if table is not None else P[idx].T, table,
                                                  start[c:c + chunk].T, lo, hi, max_iter, tol, ftol, atol[idx])
                s = s.T
                n_iter[idx] += nit
                n_trials[idx] += 1
                # the first trial always counts: with a cost that overflows to inf none
                # is better, and s* stayed at zero, possibly outside the box
                better = (cost < best_cost[idx]) | (n_trials[idx] == 1)
                bi = idx[better]
                best_s[bi], best_cost[bi], best_conv[bi] = s[better], cost[better], conv[better]
            todo = todo[best_cost[todo] > threshold[todo]]
        return best_s, best_cost, best_conv, n_iter, n_trials

    def _complete_compiled(self, cols, x, P, table, s0, lo, hi, max_iter, n_trials, tol, ftol, threshold, atol):
        """The same search, compiled and parallel over queries (:mod:`psom._kernel`)."""
        from ._kernel import complete_grid

        B = x.shape[0]
        nmax = max(self.shape)
        nodes = np.zeros((self.m, nmax))
        bw = np.zeros((self.m, nmax))
        for i, a in enumerate(self.axes):
            nodes[i, :a.size] = a
            bw[i, :a.size] = self._bw[i]
        WT, Wn = self._columns(cols)
        use_table = table is not None
        out = (np.zeros((B, self.m)), np.zeros(B), np.zeros(B, bool), np.zeros(B, np.int64), np.zeros(B, np.int64))
        complete_grid(nodes, np.array(self.shape, np.int64), bw, WT, np.ascontiguousarray(Wn),
                      np.ascontiguousarray(x), np.ascontiguousarray(P) if P is not None else np.zeros((B, x.shape[1])),
                      np.ascontiguousarray(table) if use_table else np.zeros((1, x.shape[1])), use_table,
                      np.ascontiguousarray(s0) if s0 is not None else np.zeros((1, self.m)), s0 is not None,
                      lo, hi, int(max_iter), int(n_trials), float(tol), float(ftol),
                      np.ascontiguousarray(threshold), np.ascontiguousarray(atol), *out)
        return out

    def _columns(self, cols):
        """The weights restricted to components ``cols``, in contract_grid layout (cached)."""
        key = cols.tobytes()
        cache = self.__dict__.setdefault("_col_cache", {})
        if key not in cache:
            if len(cache) > 16:
                cache.clear()
            W = self.weights[..., cols]
            cache[key] = (np.moveaxis(W, -1, 0).reshape(-1, self.shape[-1]).copy(), W.reshape(-1, cols.size))
        return cache[key]

    def _search(self, cols, x, P, table, start, lo, hi, max_iter, tol, ftol, atol):
        """LM from ``start`` (m, b) for queries ``x`` (dc, b); see :func:`levenberg_marquardt`."""
        WT = self._columns(cols)[0]

        def evaluate(s, idx):
            per_axis = [lagrange_columns(self.axes[i], s[i], self._bw[i]) for i in range(self.m)]
            w, dw = contract_grid(WT, per_axis)
            return w, np.stack(dw)

        return levenberg_marquardt(evaluate, x, P, table, start, lo, hi, max_iter, tol, atol, ftol)

    def _manifold_for(self, s):
        return self._blocked(self._manifold_block, s, self._eval_elements(False))

    def _eval_elements(self, derivative):
        """Temporaries per query of one evaluation (float64 elements), for :meth:`_blocked`."""
        return (self.m + 1 if derivative else 1) * self._WT.shape[0]

    def _search_elements(self, dc):
        """Temporaries per query of the numpy search on ``dc`` input components: the evaluation and the ranking."""
        return (self.m + 1) * dc * (self._WT.shape[0] // self.d) + self._W.shape[0]

    def _manifold_block(self, s):
        per_axis = [lagrange_columns(self.axes[i], s[:, i], self._bw[i], False) for i in range(self.m)]
        return contract_grid(self._WT, per_axis)[0].T

    #: float64 elements one block of queries may hold in its largest temporaries
    _block_elements = 1 << 22

    def _blocked(self, fn, s, per_query):
        """``fn`` over blocks of the rows of ``s``, concatenated.

        ``per_query`` is the size of ``fn``'s temporaries per row: a big grid
        (4^6 nodes in 12-D: 12 288 elements a point) evaluated all at once held
        1.2 GB for 10 000 points, and its time grew with that.
        """
        b = max(1, self._block_elements // max(int(per_query), 1))
        if s.shape[0] <= b:
            return fn(s)
        return np.concatenate([fn(s[c:c + b]) for c in range(0, s.shape[0], b)])

    def _rank_nodes(self, x, P, k, cols):
        """Indices (B, k) of the k nodes closest to ``x`` under ``P``, best first.

        ``x`` and ``P`` hold only the components ``cols``.  Nodes that share
        those components (the joints an input does not depend on: a SCARA's
        wrist for a target position) tie exactly; they are ranked by node
        index, as the compiled engine ranks them, so that both start from the
        same node (the k-d tree and argsort put tied nodes in any order).
        """
        rows, members = self._node_groups(cols)
        N = self._W.shape[0]
        k = min(k, N)
        ranked = self._rank_rows(rows, members[:, 0], x, P, min(k, rows.shape[0]), cols)
        if members.shape[1] == 1:
            return members[ranked, 0]
        flat = members[ranked].reshape(x.shape[0], -1)  # each group's nodes, ascending, -1 padded
        order = np.argsort(flat < 0, axis=1, kind="stable")
        return np.take_along_axis(flat, order, axis=1)[:, :k]

    def _node_groups(self, cols):
        """The distinct rows of the weights on ``cols`` (U, dc) and their nodes (U, M): ascending, -1 padded (cached)."""
        key = b"groups" + cols.tobytes()
        cache = self.__dict__.setdefault("_col_cache", {})
        if key not in cache:
            Wc = self._columns(cols)[1] + 0.0  # + 0.0: -0.0 and 0.0 are one value
            N = Wc.shape[0]
            rows, inv = np.unique(Wc, axis=0, return_inverse=True)
            inv = inv.ravel()
            if rows.shape[0] == N:
                cache[key] = (self._columns(cols)[1], np.arange(N)[:, None])
            else:
                order = np.argsort(inv, kind="stable")
                counts = np.bincount(inv, minlength=rows.shape[0])
                first = np.concatenate([[0], np.cumsum(counts)[:-1]])
                members = np.full((rows.shape[0], counts.max()), -1)
                members[inv[order], np.arange(N) - first[inv[order]]] = order
                cache[key] = (rows, members)
        return cache[key]

    def _rank_rows(self, Wc, first, x, P, k, cols):
        """Indices (B, k) of the k rows of ``Wc`` closest to ``x`` under ``P``; ties go to the lower ``first``."""
        N = Wc.shape[0]
        uniform = np.all(P == P[0])
        if uniform and N > 128:
            # a k-d tree over the weighted input components: O(log N) per query
            p = P[0]
            key = cols.tobytes() + p.tobytes()
            tree = self._trees.get(key)
            if tree is None:
                if len(self._trees) > 8:
                    self._trees.clear()
                tree = self._trees[key] = cKDTree(Wc * np.sqrt(p))
            dist, idx = tree.query(x * np.sqrt(p), k=k)
            dist, idx = dist.reshape(x.shape[0], k), idx.reshape(x.shape[0], k)
            order = np.lexsort((first[idx], dist), axis=1)
            return np.take_along_axis(idx, order, axis=1)
        # centred: with components far from the origin (1e6 and more) the
        # expanded |w|^2 - 2 x.w loses the distances and ranks nodes at random
        c = Wc.mean(axis=0)
        Wc, x = Wc - c, x - c
        D = (P @ (Wc ** 2).T) - 2.0 * ((x * P) @ Wc.T)
        if k < N:
            part = np.argpartition(D, k - 1, axis=1)[:, :k]
        else:
            part = np.broadcast_to(np.arange(N), D.shape)
        order = np.lexsort((first[part], np.take_along_axis(D, part, axis=1)), axis=1)
        return np.take_along_axis(part, order, axis=1)

    def _node_start(self, flat):
        """Start positions at nodes; border nodes shifted inwards by 1/3 interval."""
        idx = self._node_idx[flat]
        s = self._node_s[flat].copy()
        for i, a in enumerate(self.axes):
            first = idx[:, i] == 0
            last = idx[:, i] == len(a) - 1
            s[first, i] += (a[1] - a[0]) / 3.0
            s[last, i] -= (a[-1] - a[-2]) / 3.0
        return s

    # -- learning ----------------------------------------------------------

    def learn(self, x, epsilon=0.1, p=None):
        """Online refinement ``w_a += epsilon * H_a(s*) (x - w(s*))``.

        Parameters
        ----------
        x : (d,) or (B, d) float
            Complete training samples, applied one after the other.
        epsilon : float in (0, 1]
            Learning rate.
        p : (d,) float, optional
            Weights of the best-match search (default: all components).

        Returns
        -------
        self
        """
        x2, single = self._as_batch(x, self.d, "x", allow_nan=True)
        if not np.all(np.isfinite(x2)):
            raise ValueError("x must be finite: learning needs complete samples")
        epsilon = real_number(epsilon, "epsilon")
        if not 0 < epsilon <= 1:
            raise ValueError(f"epsilon must lie in (0, 1], got {epsilon}")
        p = np.ones(self.d) if p is None else p
        W = self.weights.reshape(-1, self.d).copy()
        for xi in x2:
            res = self.complete(xi, p)
            H = self.basis(res.s)
            W += epsilon * H[:, None] * (xi - H @ W)[None, :]
            self.weights = W.reshape(self.weights.shape)
        return self

    # -- persistence -------------------------------------------------------

    def save(self, path):
        """Write the network to ``path`` (.npz; layout in :mod:`psom._io`)."""
        from ._io import save

        save(self, path)

    # -- validation helpers ----------------------------------------------

    @staticmethod
    def _as_batch(v, n, name, allow_nan=False):
        a = real_array(v, name)
        if a.ndim == 1 and a.shape[0] == n:
            a, single = a[None, :], True
        elif a.ndim == 2 and a.shape[1] == n:
            single = False
        else:
            raise ValueError(f"{name} must have shape ({n},) or (B, {n}), got {a.shape}")
        if a.shape[0] == 0:
            raise ValueError(f"{name} is an empty batch (shape {a.shape}): give at least one row")
        # parameter-space positions must be finite; queries may hold NaN in their output components
        if not allow_nan and not np.all(np.isfinite(a)):
            raise ValueError(f"{name} holds NaN or inf")
        return a, single

    def _check_query(self, x, p):
        x2, single = self._as_batch(x, self.d, "x", allow_nan=True)
        B = x2.shape[0]
        if isinstance(p, Schedule):
            table = p.validated(self.d)
            active = np.any(table > 0, axis=0)
            schedule, P = table, None
            pmask = np.broadcast_to(active, x2.shape)
        else:
            if p is None:  # np.asarray(None, float) is a 0-d NaN: it was "p must have shape (3,) ..., got ()"
                raise TypeError("p must be an array of weights or a psom.Schedule, got None")
            try:
                P = np.asarray(p, dtype=float)
            except (TypeError, ValueError):
                raise TypeError("p must be an array of weights or a psom.Schedule") from None
            if P.ndim == 1:
                if P.shape[0] != self.d:
                    raise ValueError(f"p must have length d={self.d}, got {P.shape[0]}")
                P = np.broadcast_to(P, (B, self.d))
            elif P.shape != (B, self.d):
                raise ValueError(f"p must have shape ({self.d},) or ({B}, {self.d}), got {P.shape}")
            if not np.all(np.isfinite(P)) or np.any(P < 0):
                raise ValueError("p must hold finite weights p_k >= 0")
            if np.any(~np.any(P > 0, axis=1)):
                raise ValueError("p must have at least one positive component (an input) per query")
            schedule, pmask = None, P > 0
        bad = ~np.isfinite(x2) & pmask
        if np.any(bad):
            k = int(np.argwhere(bad)[0][1])
            raise ValueError(f"x holds NaN or inf in component {k}, whose weight p is > 0")
        x2 = np.where(np.isfinite(x2), x2, 0.0)
        return x2, P, schedule, single

    def __repr__(self):
        return f"{type(self).__name__}(shape={self.shape}, d={self.d})"


class LocalPSOM(PSOM):
    """A PSOM that recalls on a ``window`` sized sub-grid around the best match.

    The discrete search runs over the whole grid; the continuous search uses
    only the ``k x ... x k`` nodes around the best node, so the cost per query
    does not grow with the grid.  After each search the window is placed anew
    around ``s*`` and the search repeated while the window moves: odd windows
    centre on the node nearest to ``s*``, even windows on the node interval
    that holds ``s*`` (Walter 1997).

    Parameters
    ----------
    axes, weights, margin : as for :class:`PSOM`
    window : int >= 2
        Nodes per axis of the sub-grid (at most the grid's size per axis).
    max_shifts : int
        How often the window may move per trial.  Where the moves run out
        with ``s*`` held on the border of its window's region while the
        manifold still falls beyond it, the answer is not a minimum and is
        flagged ``converged=False`` (its cost may still be small).
    """

    # per-query windows: the vectorised search only (the compiled one would search the whole grid)
    engines = ("numpy",)
    _engine = "numpy"

    def __init__(self, axes, weights, window=3, margin=0.1, max_shifts=4):
        self._window = window
        self.max_shifts = max_shifts
        super().__init__(axes, weights, margin=margin)

    @property
    def window(self):
        """int: nodes per axis of the sub-grid (fixed; another window is another network)."""
        return self._window

    @property
    def max_shifts(self):
        """int >= 0: how often the window may move per trial."""
        return self._max_shifts

    @max_shifts.setter
    def max_shifts(self, ms):
        # as every count in psom: TypeError for a non-integer, ValueError below the least
        self._max_shifts = integer(ms, "max_shifts", 0)

    def _prepare(self):
        super()._prepare()
        k = integer(self.window, "window", 2)
        if k > min(self.shape):
            raise ValueError(f"window={k} exceeds the grid's {min(self.shape)} nodes on its smallest axis")
        self._window = k
        # every window's local node coordinates and barycentric weights, per axis
        self._win_nodes = [np.lib.stride_tricks.sliding_window_view(a, k) for a in self.axes]
        self._win_bw = [barycentric_weights(wn) for wn in self._win_nodes]
        strides = np.array([int(np.prod(self.shape[i + 1:])) for i in range(self.m)])
        off = np.stack(np.unravel_index(np.arange(k ** self.m), (k,) * self.m), axis=-1)
        self._strides = strides
        self._win_offsets = off @ strides  # (k^m,) flat offsets inside a window

    def _window_start(self, s):
        """Window start indices (b, m) for positions ``s`` (b, m)."""
        k = self.window
        start = np.empty(s.shape, int)
        for i, a in enumerate(self.axes):
            if k % 2:
                c = np.abs(s[:, i, None] - a[None, :]).argmin(axis=1)
                st = c - (k - 1) // 2
            else:
                iv = np.clip(np.searchsorted(a, s[:, i], side="right") - 1, 0, len(a) - 2)
                st = iv - (k // 2 - 1)
            start[:, i] = np.clip(st, 0, len(a) - k)
        return start

    def _local(self, s, start, derivative=True, cols=None):
        per_axis = [_lagrange_basis(self._win_nodes[i][start[:, i]], s[:, i], self._win_bw[i][start[:, i]], derivative)
                    for i in range(self.m)]
        if not derivative:
            per_axis = [(l, None) for l in per_axis]
        W = self._W if cols is None else self._columns(cols)[1]
        Wl = W[(start @ self._strides)[:, None] + self._win_offsets[None, :]]  # (b, k^m, d)
        return _tensor_basis(per_axis, derivative), Wl

    def _search(self, cols, x, P, table, start, lo, hi, max_iter, tol, ftol, atol):
        B = x.shape[1]
        s = start.copy()  # (m, B)
        win = self._window_start(s.T)
        prev = np.full_like(win, -1)
        cost = np.zeros(B)
        conv = np.zeros(B, bool)
        n_iter = np.zeros(B, int)
        todo = np.arange(B)
        used = win.copy()  # the window each query's last search ran in
        for _ in range(self.max_shifts + 1):
            st, c, cv, nit = levenberg_marquardt(self._window_evaluator(win[todo], cols), x[:, todo],
                                                 None if P is None else P[:, todo], table, s[:, todo], lo, hi,
                                                 max_iter, tol, atol[todo], ftol)
            s[:, todo], cost[todo], conv[todo] = st, c, cv
            n_iter[todo] += nit
            used[todo] = win[todo]
            new = self._window_start(st.T)
            moved = np.any(new != win[todo], axis=1)
            # a window that moves back to the one it came from would ping-pong
            # between two cells (s* on their border): keep the current result
            back = np.all(new == prev[todo], axis=1)
            prev[todo] = win[todo]
            win[todo] = new
            todo = todo[moved & ~back]
            if todo.size == 0:
                break
        # the windows still moving when max_shifts ran out (not a ping-pong, which ends the loop early)
        spent = np.zeros(B, bool)
        spent[todo] = True
        # A search that ended with its window still moving (ping-pong between
        # two cells, or max_shifts spent) found s* outside the region its
        # window serves, so manifold(s*) -- the next window's -- is not what
        # it fitted.  Search once more in the next window and in the last, each
        # confined to its region: the returned x is then its window's, and cost
        # describes it.
        at = self._window_start(s.T)
        off = np.flatnonzero(np.any(at != used, axis=1))
        if off.size:
            p_off = (P[:, off] if table is None else np.repeat(table[-1][:, None], off.size, axis=1))

            def confined(wins):
                rlo, rhi = self._window_region(wins)
                blo, bhi = np.maximum(rlo.T, lo[:, None]), np.minimum(rhi.T, hi[:, None])
                return levenberg_marquardt(self._window_evaluator(wins, cols), x[:, off], p_off, None,
                                           np.clip(s[:, off], blo, bhi), blo, bhi, max_iter, tol, atol[off], ftol)

            # the better answer is kept (the last window's on a tie): where a solution lies in the other
            # window's region, the last window's confined search ends on its border
            (s1, c1, v1, n1), (s2, c2, v2, n2) = confined(used[off]), confined(at[off])
            better = c2 < c1
            s[:, off], cost[off], conv[off] = np.where(better, s2, s1), np.where(better, c2, c1), np.where(better, v2, v1)
            n_iter[off] += n1 + n2
            # Where the moves ran out, an answer held on its region's border with the cost still falling
            # across it is no minimum, though its cost can be under the restart threshold: not converged.
            # (After a ping-pong the two pieces of the manifold meet in a minimum on their border: it is one.)
            conv[off] &= ~(spent[off] & self._held_on_region_border(
                np.where(better[:, None], at[off], used[off]), cols, s[:, off], x[:, off], p_off, lo, hi))
        # every s* now lies in the region of the window its cost was taken on: cost describes manifold(s*)
        return s, cost, conv, n_iter

    def _held_on_region_border(self, wins, cols, s, x, p, lo, hi):
        """(b,) bool: ``s`` (m, b) lies on a border of its window's region, inside the search box, with the
        cost still falling across it, on this window's piece of the manifold and on the neighbour's.

        The pieces of neighbouring windows need not meet (odd windows jump at
        their borders): where the neighbour's piece pulls back, or starts
        higher, the border holds a minimum of the manifold.  The threshold on
        the pull is the one :meth:`PSOM.complete` uses for a best match held
        on the box.
        """
        rlo, rhi = (r.T for r in self._window_region(wins))
        span = (self._a_hi - self._a_lo)[:, None]
        scale = (p * self._var[cols][:, None]).sum(0) + 1e-300
        pull = 1e-6 * scale / span
        eps = 1e-9 * span

        def piece(w_starts, q):  # cost, J^T P r (m, .) and J^T P J (., m, m) at s[:, q] in windows w_starts
            w, J = self._window_evaluator(w_starts, cols)(s[:, q], np.arange(q.size))
            r, pq = w - x[:, q], p[:, q]
            return (pq * r * r).sum(0), (J * (pq * r)[None]).sum(1), np.einsum("ikb,jkb->bij", J * pq[None], J)

        def lower_along(q, way):  # the manifold itself (any window) is lower somewhere on s + t way
            found = np.zeros(q.size, bool)
            for t in (1.0, 0.3, 0.1, 1e-2, 1e-3, 1e-4, 1e-6):
                sp = np.clip(s[:, q] + t * way, lo[:, None], hi[:, None])
                c_p = (p[:, q] * (self.manifold(sp.T)[:, cols].T - x[:, q]) ** 2).sum(0)
                found |= c_p < c[q] - 1e-9 * scale[q]
            return found

        every = np.arange(s.shape[1])
        c, g, _ = piece(wins, every)
        on_lo = np.isfinite(rlo) & (s <= rlo + eps) & (s > lo[:, None] + eps) & (g > pull)
        on_hi = np.isfinite(rhi) & (s >= rhi - eps) & (s < hi[:, None] - eps) & (g < -pull)
        held = np.zeros(s.shape[1], bool)
        for i in range(self.m):
            for side, sign in ((on_lo, -1.0), (on_hi, 1.0)):
                q = np.flatnonzero(side[i] & ~held)
                if q.size == 0:
                    continue
                across = s[:, q].copy()
                across[i] += sign * 4 * eps[i, 0]  # a step over the border: the neighbour's window
                _, g_n, A_n = piece(self._window_start(across.T), q)
                # the neighbour piece's Gauss-Newton step (its valley may run aslant, where the
                # gradient barely descends), and a short straight way over the border
                damp = 1e-9 * np.trace(A_n, axis1=1, axis2=2)[:, None, None] + 1e-300
                step = -np.linalg.solve(A_n + damp * np.eye(self.m), g_n.T[..., None])[..., 0].T
                straight = np.zeros_like(step)
                straight[i] = sign * 1e-2 * span[i, 0]
                held[q] |= lower_along(q, step) | lower_along(q, straight)
        return held

    def _window_evaluator(self, starts, cols):
        """The search's ``evaluate`` on fixed windows ``starts`` (b, m), one per query."""
        def evaluate(sv, idx):
            (H, dH), Wl = self._local(sv.T, starts[idx], cols=cols)
            return np.matmul(H[:, None, :], Wl)[:, 0].T, np.matmul(dH, Wl).transpose(1, 2, 0)
        return evaluate

    def _window_region(self, start):
        """Where each window serves: the positions whose :meth:`_window_start` is ``start`` (b, m).

        Returns ``(lo, hi)``, (b, m) each, shrunk by 1e-9 of the node span
        so that a position on the edge still picks this window (infinite
        towards the grid's ends, where the window is clipped).
        """
        k = self.window
        lo, hi = np.empty(start.shape), np.empty(start.shape)
        for i, a in enumerate(self.axes):
            n, st, eps = len(a), start[:, i], 1e-9 * (a[-1] - a[0])
            if k % 2:  # the window of the nearest node c = st + (k - 1) / 2; ties go to the lower node
                mids = 0.5 * (a[:-1] + a[1:])
                c_lo = np.where(st == 0, 0, st + (k - 1) // 2)
                c_hi = np.where(st == n - k, n - 1, st + (k - 1) // 2)
                lo[:, i] = np.where(c_lo == 0, -np.inf, mids[np.maximum(c_lo - 1, 0)] + eps)
                hi[:, i] = np.where(c_hi == n - 1, np.inf, mids[np.minimum(c_hi, n - 2)] - eps)
            else:  # the window of the node interval iv = st + k / 2 - 1 holding s
                iv_lo = np.where(st == 0, 0, st + k // 2 - 1)
                iv_hi = np.where(st == n - k, n - 2, st + k // 2 - 1)
                lo[:, i] = np.where(iv_lo == 0, -np.inf, a[iv_lo] + eps)
                hi[:, i] = np.where(iv_hi == n - 2, np.inf, a[np.minimum(iv_hi + 1, n - 1)] - eps)
        return lo, hi

    def _manifold_block(self, s):
        Hs, Wl = self._local(s, self._window_start(s), derivative=False)
        return np.matmul(Hs[:, None, :], Wl)[:, 0]

    def _eval_elements(self, derivative):
        return self.window ** self.m * (self.d + (self.m + 1 if derivative else 1))

    def _search_elements(self, dc):
        return self.window ** self.m * (dc + self.m + 1) + self._W.shape[0]

    def manifold(self, s):
        """The local manifold point: the window around ``s`` interpolates."""
        s2, single = self._as_batch(s, self.m, "s")
        w = self._manifold_for(s2)
        return w[0] if single else w

    __call__ = manifold

    def basis(self, s):
        """The local basis: ``H_a(s)`` of the window around ``s``, zero elsewhere; (N,) or (B, N).

        ``basis(s) @ weights.reshape(N, d)`` is :meth:`manifold`, and
        :meth:`learn` moves only the window's nodes.
        """
        s2, single = self._as_batch(s, self.m, "s")
        start = self._window_start(s2)
        Hs, _ = self._local(s2, start, derivative=False)
        H = np.zeros((s2.shape[0], self._W.shape[0]))
        np.put_along_axis(H, (start @ self._strides)[:, None] + self._win_offsets[None, :], Hs, axis=1)
        return H[0] if single else H

    def jacobian(self, s):
        """The Jacobian of the local manifold around ``s``, (d, m) or (B, d, m)."""
        s2, single = self._as_batch(s, self.m, "s")
        J = self._blocked(self._jacobian_block, s2, self._eval_elements(True))
        return J[0] if single else J

    def _jacobian_block(self, s):
        (_, dH), Wl = self._local(s, self._window_start(s))
        return np.swapaxes(np.matmul(dH, Wl), 1, 2)


def _validate_weights(weights, axes):
    W = real_array(weights, "weights")
    shape = tuple(len(a) for a in axes)
    if W.ndim != len(axes) + 1 or W.shape[:-1] != shape:
        raise ValueError(f"weights must have shape {shape + ('d',)} to match axes, got {W.shape}")
    if W.shape[-1] < 1:
        raise ValueError("weights must have at least one component (d >= 1)")
    if not np.all(np.isfinite(W)):
        raise ValueError("weights holds non-finite values")
    return W.copy()


def _read_only(a):
    """``a`` (an array this network owns) locked against writes."""
    a.flags.writeable = False
    return a


def _axis_weights(a, i):
    """The barycentric weights of axis ``i``, or a ValueError naming ``axes[i]``."""
    try:
        return barycentric_weights(a)
    except ValueError:
        raise ValueError(f"axes[{i}] spans {a[-1] - a[0]:g} over {a.size} nodes: the products of its node "
                         "differences leave float range; give it in other units") from None


def _non_negative(v, name):
    """``v`` as a finite float >= 0, or TypeError/ValueError naming ``name``."""
    v = real_number(v, name)
    if not np.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {v}")
    return v


def _validate_margin(margin, m):
    """A float, or a read-only (m,) array for one margin per axis; finite and >= 0."""
    if np.ndim(margin) == 0:
        margin = real_number(margin, "margin")  # not float(): that takes "0.1" and True
        if not np.isfinite(margin) or margin < 0:
            raise ValueError(f"margin must be finite and >= 0, got {margin}")
        return margin
    if np.asarray(margin).dtype.kind == "b":  # as the scalar margin refuses True
        raise TypeError("margin must be numbers, got booleans")
    a = real_array(margin, "margin")
    if a.shape != (m,):
        raise ValueError(f"margin must be one number or one per axis, shape ({m},), got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"margin must be finite and >= 0 on every axis, got {a.tolist()}")
    return _read_only(a.astype(float))

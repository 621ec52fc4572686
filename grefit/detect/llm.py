"""Local Linear Map networks (Ritter), the paper's fingertip-detector baseline.

An LLM net has nodes ``a`` with a reference vector ``w_a`` in input space, an
output vector ``y_a`` and a matrix ``B_a``.  The winner ``a*`` is the node
whose ``w_a`` is closest to the input ``x`` (winner-take-all); the output is

    F(x) = y_a* + B_a* (x - w_a*).

Training has the two classical parts:

* competitive learning of the reference vectors, ``Δw_a* = ε_w (x - w_a*)``
  (online, ε_w decaying), which tiles input space into Voronoi cells;
* least-mean-squares learning of the local linear maps,
  ``Δy_a* = ε_y (t - F(x))`` and ``ΔB_a* = ε_B (t - F(x)) (x - w_a*)^T / |x - w_a*|²``
  (normalised LMS), online over the data for a few epochs.

Everything is numpy; training draws samples in a fixed order from ``seed``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LocalLinearMap"]


class LocalLinearMap:
    """A winner-take-all Local Linear Map ``R^d_in -> R^d_out``.

    Parameters
    ----------
    n_nodes : int
        Number of nodes (Voronoi cells).
    seed : int
        Seed for the initial node choice and the sample order.
    """

    def __init__(self, n_nodes, seed=0):
        if int(n_nodes) < 1:
            raise ValueError("n_nodes must be >= 1")
        self.n_nodes = int(n_nodes)
        self.seed = int(seed)
        self.w = None  # (n, d_in)
        self.y = None  # (n, d_out)
        self.B = None  # (n, d_out, d_in)

    # ------------------------------------------------------------------ apply
    def winners(self, x):
        """Index of the closest reference vector for each row of ``x`` (N, d_in)."""
        x = np.asarray(x, dtype=np.float64)
        # |x - w|^2 = |x|^2 - 2 x.w + |w|^2 ; |x|^2 is constant per row
        d = (self.w * self.w).sum(1)[None, :] - 2.0 * x @ self.w.T
        return np.argmin(d, axis=1)

    def predict(self, x):
        """``y_a* + B_a* (x - w_a*)`` for each row of ``x``: (N, d_in) -> (N, d_out)."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        a = self.winners(x)
        dx = x - self.w[a]
        return self.y[a] + np.einsum("noi,ni->no", self.B[a], dx)

    __call__ = predict

    # ------------------------------------------------------------------ train
    def fit(self, x, t, mask=None, epochs_w=4, epochs_lms=8, eps_w=(0.3, 0.005), eps_y=(0.5, 0.02),
            eps_b=(0.3, 0.01), x_val=None, t_val=None):
        """Train on inputs ``x`` (N, d_in) and targets ``t`` (N, d_out).

        ``mask`` (N, d_out) in [0, 1] weighs each target's LMS error (0: the
        target is unknown for that sample, e.g. tip coordinates of an image
        without a hand).

        First competitive learning places the reference vectors, then online
        LMS fits ``y_a`` and ``B_a`` of the winners.  Learning rates decay
        exponentially from the first to the second value of each pair.

        Returns
        -------
        list of float
            Mean squared training error after each LMS epoch (on ``x_val``,
            ``t_val`` when given).
        """
        x = np.asarray(x, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        if x.ndim != 2 or t.ndim != 2 or len(x) != len(t):
            raise ValueError("x and t must be (N, d_in) and (N, d_out) with the same N")
        n, d_in = x.shape
        d_out = t.shape[1]
        m = np.ones_like(t) if mask is None else np.asarray(mask, dtype=np.float64)
        rng = np.random.default_rng(self.seed)
        k = min(self.n_nodes, n)
        self.n_nodes = k
        self.w = x[rng.choice(n, size=k, replace=False)].copy()
        # --- competitive learning (online winner-take-all, decaying rate)
        total = max(1, epochs_w * n)
        step = 0
        for _ in range(epochs_w):
            for i in rng.permutation(n):
                eps = eps_w[0] * (eps_w[1] / eps_w[0]) ** (step / total)
                xi = x[i]
                d = ((self.w - xi) ** 2).sum(1)
                a = int(np.argmin(d))
                self.w[a] += eps * (xi - self.w[a])
                step += 1
        # dead nodes (never winning) are moved onto the worst-served samples
        a_all = self.winners(x)
        counts = np.bincount(a_all, minlength=k)
        dead = np.flatnonzero(counts == 0)
        if len(dead):
            far = np.argsort(-((x - self.w[a_all]) ** 2).sum(1))[: len(dead)]
            self.w[dead[: len(far)]] = x[far]
            a_all = self.winners(x)
        # --- LMS: start from each cell's mean target and zero slopes
        sums = np.zeros((k, d_out))
        wsum = np.zeros((k, d_out))
        np.add.at(sums, a_all, t * m)
        np.add.at(wsum, a_all, m)
        glob = (t * m).sum(0) / np.maximum(m.sum(0), 1e-9)
        self.y = np.where(wsum > 0, sums / np.maximum(wsum, 1e-9), glob)
        self.B = np.zeros((k, d_out, d_in))
        history = []
        total = max(1, epochs_lms * n)
        step = 0
        for _ in range(epochs_lms):
            for i in rng.permutation(n):
                frac = step / total
                ey = eps_y[0] * (eps_y[1] / eps_y[0]) ** frac
                eb = eps_b[0] * (eps_b[1] / eps_b[0]) ** frac
                a = a_all[i]
                dx = x[i] - self.w[a]
                err = (t[i] - (self.y[a] + self.B[a] @ dx)) * m[i]
                self.y[a] += ey * err
                self.B[a] += eb * np.outer(err, dx) / (dx @ dx + 1e-9)
                step += 1
            if x_val is None:
                history.append(float((((self.predict(x) - t) ** 2) * m).sum() / max(m.sum(), 1e-9)))
            else:
                history.append(float(((self.predict(x_val) - np.asarray(t_val)) ** 2).mean()))
        return history

    # ------------------------------------------------------------------ I/O
    def to_arrays(self, prefix):
        """The net's arrays under ``prefix`` keys (for one .npz holding several nets)."""
        return {f"{prefix}w": self.w.astype(np.float32), f"{prefix}y": self.y.astype(np.float32),
                f"{prefix}B": self.B.astype(np.float32)}

    @classmethod
    def from_arrays(cls, arrays, prefix):
        w = np.asarray(arrays[f"{prefix}w"], dtype=np.float64)
        net = cls(len(w))
        net.w = w
        net.y = np.asarray(arrays[f"{prefix}y"], dtype=np.float64)
        net.B = np.asarray(arrays[f"{prefix}B"], dtype=np.float64)
        return net

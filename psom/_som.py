"""Kohonen's Self-Organizing Map, to order samples of unknown topology onto a grid."""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import linear_sum_assignment

from ._checks import real_array
from ._nodes import equidistant_nodes

__all__ = ["SOM"]

#: leading principal spreads closer than this ratio count as alike: their axes are an arbitrary frame
DEGENERATE_SPREAD = 1.3


class SOM:
    """A batch Kohonen SOM on a rectangular grid of any dimension.

    Each epoch assigns every sample to its best-matching node and moves every
    node to the neighbourhood-weighted mean of the samples; the Gaussian
    neighbourhood shrinks from ``sigma`` to ``sigma_end`` over the epochs.  With
    ``init="pca"`` the result is deterministic; ``random_state`` seeds the
    ``"random"`` initialisation.  The PCA start spreads the grid axes along
    the data's principal axes; where more than one way of pairing them is
    possible (grid axes of different lengths, data of similar spread along
    its leading axes) every distinct pairing is trained and the one with the
    smallest quantisation error kept, since a map started across the data's
    shape stays twisted.  Where the data spread alike along several axes
    (a cube of samples) their principal axes are an arbitrary frame, and a
    map started in it can stay twisted too: there (leading spreads within a
    ratio of :data:`DEGENERATE_SPREAD`) ``n_rotations`` more starts, the PCA
    frame turned by fixed random rotations, are trained as well.  PCA
    starts are trained twice, from the broad default first neighbourhood,
    which pulls a start to a point and unfolds it again, and from one node's
    width, which keeps a start that already fits.  Shuffled samples of a
    4×4×4 cube came out in order 13 times in 20 with the pairings alone (60
    epochs, broad start only) and 60 in 60 now; of a 4×4×4 box with spans
    (1, 2, 3) and Gaussian noise of σ = 0.01 2 in 30 before, 30 in 30 now;
    of a box with spans (0.6, 1.5, 1.5) 8 in 20 before and 28 in 30 now
    noise-free, but with that noise only 1 and 13 in 30.  No start
    guarantees the order: check it where it matters.  A fit trains up to
    ``2 (1 + n_rotations)`` maps per distinct pairing, each ``n_epochs``
    long (a 4×4×4 cube: 10 maps, about 0.1 s).

    Parameters
    ----------
    shape : tuple of int
        Nodes per grid axis, e.g. ``(5, 5)``.
    n_epochs : int
    sigma, sigma_end : float
        Neighbourhood width in node units at the first and last epoch;
        ``sigma`` defaults to half the largest grid size.
    init : {"pca", "random"}
    random_state : int, numpy Generator or None
    n_rotations : int, >= 0
        Extra PCA starts in a rotated frame (``init="pca"``, two or more grid
        axes, leading spreads alike); each costs one more training.

    Attributes
    ----------
    weights_ : (*shape, d) float, the fitted node vectors
    quantization_error_ : float, mean distance of the samples to their node
    """

    def __init__(self, shape, n_epochs=200, sigma=None, sigma_end=0.3, init="pca", random_state=None,
                 n_rotations=4):
        self.shape = shape
        self.n_epochs = n_epochs
        self.sigma = sigma
        self.sigma_end = sigma_end
        self.init = init
        self.random_state = random_state
        self.n_rotations = n_rotations

    def fit(self, X):
        """Fit the map to samples ``X``.

        Parameters
        ----------
        X : (n, d) float

        Returns
        -------
        self
        """
        X = self._check_X(X)
        shape = self._check_shape()
        if self.init not in ("pca", "random"):
            raise ValueError(f"init must be 'pca' or 'random', got {self.init!r}")
        if isinstance(self.n_epochs, bool) or not isinstance(self.n_epochs, (int, np.integer)) or self.n_epochs < 1:
            raise ValueError(f"n_epochs must be a positive integer, got {self.n_epochs!r}")
        r = self.n_rotations
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise ValueError(f"n_rotations must be a non-negative integer, got {r!r}")
        grid = np.stack(np.unravel_index(np.arange(int(np.prod(shape))), shape), axis=-1).astype(float)
        d2_grid = ((grid[:, None, :] - grid[None, :, :]) ** 2).sum(-1)
        for name in ("sigma", "sigma_end"):
            v = getattr(self, name)
            if v is None and name == "sigma":
                continue
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"{name} must be a number, got {type(v).__name__}")
        s0 = float(self.sigma) if self.sigma is not None else max(shape) / 2.0
        s1 = float(self.sigma_end)
        if not (s0 > 0 and s1 > 0 and np.isfinite(s0) and np.isfinite(s1)):
            raise ValueError(f"sigma and sigma_end must be finite and > 0, got {s0} and {s1}")
        rs = self.random_state
        generator = (np.random.Generator, np.random.BitGenerator, np.random.SeedSequence)
        if rs is not None and not isinstance(rs, generator) and (
                isinstance(rs, (bool, np.bool_)) or not isinstance(rs, (int, np.integer)) or rs < 0):
            raise ValueError(f"random_state must be None, a non-negative integer or a numpy Generator, got {rs!r}")
        # the broad default first neighbourhood (half the grid) pulls any start to a point and unfolds it
        # again, which undoes a PCA start that already fit (on noisy samples of a 4x4x4 box it came out folded
        # 59 times in 60); a narrow one (one node) keeps it: PCA starts are trained with both
        widths = [s0] if self.sigma is not None or self.init != "pca" or s0 <= 1.0 else [s0, 1.0]
        best = None
        for start in self._initials(X, shape, grid):
            for width in widths:
                W = self._train(X, start, d2_grid, width, s1)
                qe = float(np.mean(np.sqrt(((X - W[self._bmu(X, W)]) ** 2).sum(-1))))
                # ties (float noise between equal maps) keep the earlier pairing; the
                # margin is relative, an absolute 1e-12 swallowed real differences
                # of data in small units (nanometres as metres)
                if best is None or qe < best[1] * (1.0 - 1e-12):
                    best = (W, qe)
        W, qe = best
        self.weights_ = W.reshape(tuple(shape) + (X.shape[1],))
        self.quantization_error_ = qe
        return self

    def _train(self, X, W, d2_grid, s0, s1):
        for e in range(self.n_epochs):
            sig = s0 * (s1 / s0) ** (e / max(self.n_epochs - 1, 1))
            bmu = self._bmu(X, W)
            h = np.exp(-d2_grid[:, bmu] / (2 * sig * sig))  # (nodes, samples)
            W = (h @ X) / np.maximum(h.sum(axis=1, keepdims=True), 1e-300)
        return W

    def _initials(self, X, shape, grid):
        """The starting node vectors: one random draw, or every distinct PCA pairing of grid and data axes,
        in the principal frame and in ``n_rotations`` turned ones."""
        n_nodes = grid.shape[0]
        if self.init == "random":
            rng = np.random.default_rng(self.random_state)
            return [X[rng.choice(X.shape[0], n_nodes, replace=X.shape[0] < n_nodes)].astype(float)]
        # PCA: spread the grid along the leading principal axes of the data
        mean = X.mean(axis=0)
        U, S, Vt = np.linalg.svd(X - mean, full_matrices=False)
        std = S / np.sqrt(max(X.shape[0] - 1, 1))
        axes = [i for i in np.argsort([-n for n in shape], kind="stable") if shape[i] >= 2][:Vt.shape[0]]
        k = len(axes)
        if k == 0:  # every grid axis a single node: the map is the mean
            return [np.tile(mean, (n_nodes, 1))]
        # the PCA frame itself, then turned by fixed rotations (deterministic, whatever random_state says)
        frames = [np.eye(k)]
        # only where two of the leading spreads are alike is the frame arbitrary (each start costs a training)
        alike = k >= 2 and bool(np.any(std[1:k] > std[:k - 1] / DEGENERATE_SPREAD))
        if alike:
            turn = np.random.default_rng(0)
            for _ in range(self.n_rotations):
                q, r = np.linalg.qr(turn.normal(size=(k, k)))
                frames.append(q * np.sign(np.diag(r)))
        # the grid's node coordinates in [-1, 1], (nodes, k), for each distinct pairing of grid axes with principal
        # axes: the longest grid axis along the first principal axis first
        pairings, seen = [], set()
        for order in itertools.permutations(axes):
            sizes = tuple(shape[i] for i in order)
            if sizes in seen:  # swapping two grid axes of one length gives the same map
                continue
            seen.add(sizes)
            pairings.append(np.stack([equidistant_nodes(shape[i], -1.0, 1.0)[grid[:, i].astype(int)] for i in order],
                                     axis=1))
        spread = 1.7 * std[:k, None] * Vt[:k]  # (k, d): the grid's half-extent along each principal axis
        return [mean + (coord @ frame.T) @ spread for frame in frames for coord in pairings]

    @staticmethod
    def _bmu(X, W):
        # centred first: with a large offset (positions 1e8 from the origin)
        # |w|^2 - 2 x.w cancels the distances away entirely
        c = W.mean(axis=0)
        X, W = X - c, W - c
        D = (W ** 2).sum(1)[None, :] - 2.0 * X @ W.T
        return D.argmin(axis=1)

    def predict(self, X):
        """Grid index of each sample's best-matching node, (n, len(shape)) int."""
        self._check_fitted()
        X = self._check_X(X, self.weights_.shape[-1])
        W = self.weights_.reshape(-1, self.weights_.shape[-1])
        return np.stack(np.unravel_index(self._bmu(X, W), self.weights_.shape[:-1]), axis=-1)

    def order(self, X):
        """Arrange exactly one sample per node, following the fitted map.

        The samples are matched one-to-one to the nodes by minimal total
        squared distance (an assignment problem), so a PSOM can be built on the
        real samples rather than on the SOM's averaged node vectors.

        Parameters
        ----------
        X : (N, d) float, N = number of nodes

        Returns
        -------
        ordered : (*shape, d) float, ``ordered[a]`` the sample placed at node ``a``
        """
        self._check_fitted()
        X = self._check_X(X, self.weights_.shape[-1])
        W = self.weights_.reshape(-1, X.shape[1])
        if X.shape[0] != W.shape[0]:
            raise ValueError(f"X must hold exactly one sample per node ({W.shape[0]}), got {X.shape[0]}")
        # summed one component at a time: the (N, N, d) differences of a 4^6
        # grid in 12-D took 1.6 GB; the (N, N) cost alone is what is needed
        cost = np.zeros((W.shape[0], X.shape[0]))
        for c in range(X.shape[1]):
            cost += (W[:, c, None] - X[None, :, c]) ** 2
        rows, cols = linear_sum_assignment(cost)
        out = np.empty_like(W)
        out[rows] = X[cols]
        return out.reshape(self.weights_.shape)

    def to_psom(self, X=None, axes=None, **kwargs):
        """A PSOM through the fitted node vectors, or through ``order(X)``.

        Parameters
        ----------
        X : (N, d) float, optional
            If given, the network is built on these samples, ordered by :meth:`order`.
        axes : sequence of arrays, optional
            Node coordinates; default ``0 … n_i - 1`` per axis.
        """
        from ._psom import PSOM

        self._check_fitted()
        if min(self.weights_.shape[:-1]) < 2:
            raise ValueError(f"to_psom needs at least 2 nodes on every grid axis, this SOM's shape is "
                             f"{self.weights_.shape[:-1]}")
        W = self.weights_ if X is None else self.order(X)
        if axes is None:
            axes = [np.arange(n, dtype=float) for n in W.shape[:-1]]
        return PSOM(axes, W, **kwargs)

    def _check_shape(self):
        try:
            items = tuple(self.shape)
        except TypeError:
            raise TypeError(f"shape must be a tuple of integers, got {self.shape!r}") from None
        if any(isinstance(n, bool) or not isinstance(n, (int, np.integer)) for n in items):
            raise TypeError(f"shape must be a tuple of integers, got {self.shape!r}")
        shape = tuple(int(n) for n in items)
        if not shape or any(n < 1 for n in shape):
            raise ValueError(f"shape must be a non-empty tuple of positive integers, got {self.shape!r}")
        return shape

    @staticmethod
    def _check_X(X, d=None):
        X = real_array(X, "X")
        if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] < 1:
            raise ValueError(f"X must have shape (n, d) with n, d >= 1, got {X.shape}")
        if d is not None and X.shape[1] != d:
            raise ValueError(f"X must have {d} columns like the fitted map, got {X.shape[1]}")
        if not np.all(np.isfinite(X)):
            raise ValueError("X holds non-finite values")
        return X

    def _check_fitted(self):
        if not hasattr(self, "weights_"):
            raise RuntimeError("this SOM is not fitted yet: call fit(X) first")

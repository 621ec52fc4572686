"""Gabor-jet image encoding and PCA, the input side of the LLM detector.

A :class:`GaborBank` holds complex Gabor kernels (``n_orient`` orientations ×
the given wavelengths).  :meth:`GaborBank.jets` filters a grey image with each
kernel, takes the magnitude of the complex response (phase-invariant local
energy), averages it over the grid cell and samples it on a regular grid: the
"Gabor jets" of the paper's encoding.  :class:`PCA` then reduces the jets to
the LLM's input dimension.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["GaborBank", "PCA"]


class GaborBank:
    """Complex Gabor filters and jet sampling on a grid.

    Parameters
    ----------
    wavelengths : sequence of float
        Wavelengths in pixels; the envelope's sigma is ``0.56 · wavelength``
        (about one octave of bandwidth).
    n_orient : int
        Orientations, evenly over 180°.
    grid : (int, int)
        Jets sampled on ``grid[0]`` columns × ``grid[1]`` rows.
    """

    def __init__(self, wavelengths=(4.0, 8.0), n_orient=4, grid=(8, 8)):
        self.wavelengths = tuple(float(w) for w in wavelengths)
        self.n_orient = int(n_orient)
        self.grid = (int(grid[0]), int(grid[1]))
        self.kernels = []
        for lam in self.wavelengths:
            sigma = 0.56 * lam
            half = int(np.ceil(2.5 * sigma))
            yy, xx = np.mgrid[-half:half + 1, -half:half + 1].astype(np.float64)
            env = np.exp(-(xx ** 2 + yy ** 2) / (2 * sigma ** 2))
            for j in range(self.n_orient):
                th = np.pi * j / self.n_orient
                u = xx * np.cos(th) + yy * np.sin(th)
                even = env * np.cos(2 * np.pi * u / lam)
                even -= env * (even.sum() / env.sum())  # zero DC: insensitive to brightness
                odd = env * np.sin(2 * np.pi * u / lam)
                norm = np.sqrt((even ** 2).sum() + (odd ** 2).sum())
                self.kernels.append(((even / norm).astype(np.float32), (odd / norm).astype(np.float32)))

    @property
    def n_features(self):
        return len(self.kernels) * self.grid[0] * self.grid[1] + self.grid[0] * self.grid[1]

    def jets(self, grey):
        """Features of one grey image (H, W) uint8/float: Gabor magnitudes and mean intensity per grid cell.

        Returns a float32 vector of length :attr:`n_features`.
        """
        g = np.asarray(grey, np.float32) * (1.0 / 255.0)
        h, w = g.shape
        gx, gy = self.grid
        size = (gx, gy)
        out = [cv2.resize(g, size, interpolation=cv2.INTER_AREA).ravel()]
        for even, odd in self.kernels:
            re = cv2.filter2D(g, cv2.CV_32F, even, borderType=cv2.BORDER_REFLECT)
            im = cv2.filter2D(g, cv2.CV_32F, odd, borderType=cv2.BORDER_REFLECT)
            # not cv2.magnitude: its IPP path rounds by the buffers' alignment, so the same image gave other bits
            mag = np.sqrt(re * re + im * im)
            out.append(cv2.resize(mag, size, interpolation=cv2.INTER_AREA).ravel())
        return np.concatenate(out).astype(np.float32)

    def jets_many(self, greys):
        """:meth:`jets` for each image of a stack (N, H, W) -> (N, n_features)."""
        return np.stack([self.jets(g) for g in greys]) if len(greys) else np.zeros((0, self.n_features), np.float32)


class PCA:
    """Mean removal and projection on the leading principal axes (one common scale)."""

    def __init__(self, n_components):
        self.n_components = int(n_components)
        self.mean = None
        self.components = None  # (d, k)

    def fit(self, x):
        x = np.asarray(x, np.float64)
        self.mean = x.mean(0)
        xc = x - self.mean
        # economy SVD of the centred data
        _, s, vt = np.linalg.svd(xc, full_matrices=False)
        k = min(self.n_components, vt.shape[0])
        # one common scale (the first component gets unit variance): the
        # relative variances stay, so winner search weighs the strong axes most
        std = s[0] / np.sqrt(max(1, len(x) - 1))
        self.components = vt[:k].T / max(std, 1e-9)
        return self

    def transform(self, x):
        return (np.asarray(x, np.float64) - self.mean) @ self.components

    def to_arrays(self, prefix):
        return {f"{prefix}mean": self.mean.astype(np.float32), f"{prefix}comp": self.components.astype(np.float32)}

    @classmethod
    def from_arrays(cls, arrays, prefix):
        comp = np.asarray(arrays[f"{prefix}comp"], np.float64)
        p = cls(comp.shape[1])
        p.mean = np.asarray(arrays[f"{prefix}mean"], np.float64)
        p.components = comp
        return p

"""Saving and loading networks as plain .npz files.

Layout (every entry a plain numpy array, readable without this package)::

    format    str    "psom-npz-1"
    kind      str    "PSOM" or "LocalPSOM"
    weights   (n_1, ..., n_m, d) float64   reference vectors
    axis_0 … axis_{m-1}   (n_i,) float64  node coordinates per axis
    margin    float64  search-box margin (fraction of each axis' span)
    window    int64    LocalPSOM only: nodes per axis of the sub-grid
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

__all__ = ["save", "load"]

FORMAT = "psom-npz-1"


def save(net, path):
    """Write ``net`` (a PSOM or LocalPSOM) to ``path`` atomically."""
    from ._psom import LocalPSOM

    path = os.fspath(path)
    if not path.endswith(".npz"):
        raise ValueError(f"path must end in .npz, got {path!r}")
    arrays = {"format": np.array(FORMAT), "kind": np.array(type(net).__name__ if isinstance(net, LocalPSOM) else "PSOM"),
              "weights": net.weights, "margin": np.array(net.margin)}
    for i, a in enumerate(net.axes):
        arrays[f"axis_{i}"] = a
    if isinstance(net, LocalPSOM):
        arrays["window"] = np.array(net.window)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(suffix=".npz", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load(path):
    """Read a network written by :func:`save`.

    Returns
    -------
    PSOM or LocalPSOM
    """
    from ._psom import PSOM, LocalPSOM

    try:
        with np.load(os.fspath(path), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise ValueError(f"path {os.fspath(path)!r} is not a readable .npz file: {e}") from None
    if str(data.get("format", "")) != FORMAT:
        raise ValueError(f"path {os.fspath(path)!r} is not a {FORMAT} file")
    m = sum(1 for k in data if k.startswith("axis_"))
    axes = [data[f"axis_{i}"] for i in range(m)]
    kind = str(data["kind"])
    margin = float(data["margin"])
    if kind == "LocalPSOM":
        return LocalPSOM(axes, data["weights"], window=int(data["window"]), margin=margin)
    if kind == "PSOM":
        return PSOM(axes, data["weights"], margin=margin)
    raise ValueError(f"unknown network kind {kind!r} in {os.fspath(path)!r}")

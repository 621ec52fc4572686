"""Saving and loading networks as plain .npz files.

Layout (every entry a plain numpy array, readable without this package)::

    format    str    "psom-npz-1"
    kind      str    "PSOM" or "LocalPSOM"
    weights   (n_1, ..., n_m, d) float64   reference vectors
    axis_0 … axis_{m-1}   (n_i,) float64  node coordinates per axis
    margin    float64  search-box margin (fraction of each axis' span), () or (m,)
    window    int64    LocalPSOM only: nodes per axis of the sub-grid
    max_shifts int64   LocalPSOM only, optional (default 4): window moves per trial
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import tempfile
import zipfile
import zlib

import numpy as np

__all__ = ["save", "load"]

FORMAT = "psom-npz-1"


class NoSuchFileError(FileNotFoundError, ValueError):
    """:func:`load` of a path that does not exist: a FileNotFoundError, and a ValueError like every other bad path."""


def save(net, path):
    """Write ``net`` (a PSOM or LocalPSOM) to ``path`` atomically."""
    from ._psom import PSOM, LocalPSOM

    if not isinstance(net, PSOM):
        raise TypeError(f"net must be a PSOM or LocalPSOM, got {type(net).__name__}")
    path = _path(path)
    if not path.endswith(".npz"):
        raise ValueError(f"path must end in .npz, got {path!r}")
    if os.path.isdir(path):
        raise ValueError(f"path {path!r} is a directory")
    arrays = {"format": np.array(FORMAT), "kind": np.array(type(net).__name__ if isinstance(net, LocalPSOM) else "PSOM"),
              "weights": net.weights, "margin": np.array(net.margin)}
    for i, a in enumerate(net.axes):
        arrays[f"axis_{i}"] = a
    if isinstance(net, LocalPSOM):
        arrays["window"] = np.array(net.window)
        arrays["max_shifts"] = np.array(net.max_shifts)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"path {path!r}: no such directory {folder!r}")
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)


@contextlib.contextmanager
def atomic_path(path):
    """Write ``path`` atomically: yields a temporary path beside it (same suffix), renamed over ``path`` on success.

    The file gets the mode a plain ``open()`` would give it.  On an exception
    the temporary file is removed and ``path`` is left as it was.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=os.path.splitext(path)[1], dir=folder)
    except OSError as e:  # its message named the hidden temporary name, not the caller's path
        raise type(e)(e.errno, f"cannot write {path!r}: {e.strerror}") from None
    os.close(fd)
    try:
        yield tmp
        umask = os.umask(0)  # mkstemp makes the file private (0600): give it the mode a plain open() would
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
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

    path = _path(path)
    if not os.path.exists(path):
        raise NoSuchFileError(errno.ENOENT, f"path {path!r}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as e:  # truncated, bad CRC
        raise ValueError(f"path {path!r} is not a readable .npz file ({type(e).__name__})") from None
    except (AttributeError, TypeError):  # a plain .npy array: np.load gives no archive
        raise ValueError(f"path {path!r} is not a .npz archive") from None
    if _text(data.get("format")) != FORMAT:
        raise ValueError(f"path {path!r} is not a {FORMAT} file")
    m = sum(1 for k in data if re.fullmatch(r"axis_\d+", k))
    missing = [k for k in ("kind", "weights", "margin", *(f"axis_{i}" for i in range(m))) if k not in data]
    if missing:
        raise ValueError(f"path {path!r}: {FORMAT} file lacks {', '.join(missing)}")
    axes = [data[f"axis_{i}"] for i in range(m)]
    kind = _text(data["kind"])
    margin = data["margin"] if np.ndim(data["margin"]) == 1 else _scalar(data, "margin", path)  # one per axis, or one
    if kind not in ("PSOM", "LocalPSOM"):
        raise ValueError(f"unknown network kind {kind!r} in {path!r}")
    try:
        if kind == "LocalPSOM":
            if "window" not in data:
                raise ValueError("a LocalPSOM file lacks window")
            window = _scalar(data, "window", path, int)
            max_shifts = _scalar(data, "max_shifts", path, int) if "max_shifts" in data else 4
            return LocalPSOM(axes, data["weights"], window=window, margin=margin, max_shifts=max_shifts)
        return PSOM(axes, data["weights"], margin=margin)
    except (TypeError, ValueError) as e:  # the file's content, not the caller's argument: a ValueError naming the file
        msg = str(e)
        raise ValueError(msg if msg.startswith(f"path {path!r}") else f"path {path!r}: {msg}") from None


def _path(path):
    try:
        return os.fspath(path)
    except TypeError:
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}") from None


def _text(a):
    """The string held by a 0-d array, or None."""
    a = np.asarray(a) if a is not None else None
    if a is None or a.ndim != 0 or a.dtype.kind not in "US":
        return None
    # bytes (a file written with np.bytes_) read as "b'PSOM'" in the unknown-kind message
    return a.item().decode("utf-8", "replace") if a.dtype.kind == "S" else str(a)


def _scalar(data, key, path, kind=float):
    a = np.asarray(data[key])
    if a.ndim != 0 or a.dtype.kind not in ("iu" if kind is int else "iuf"):
        raise ValueError(f"path {path!r}: {key} must be a single {'integer' if kind is int else 'number'}, "
                         f"got {a.dtype} of shape {a.shape}")
    return kind(a)

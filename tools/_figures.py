"""What the README's figure scripts share: their arguments, the refusal to overwrite, matplotlib off-screen, the atomic write."""

from __future__ import annotations

import argparse
import os
import sys


def add_force(ap, what="existing outputs"):
    """The ``--force`` flag: without it a script keeps what is already there."""
    ap.add_argument("--force", action="store_true", help=f"overwrite {what}")


def require_range(ap, args, **bounds):
    """A usage error (exit status 2) for an integer option outside its ``(low, high)`` bounds (``high`` None: open).

    ``require_range(ap, args, n=(1, None))`` checks ``--n``; a size of 0 would
    otherwise end in a traceback, or in an empty table that looks like a result.
    """
    for name, (low, high) in bounds.items():
        value = getattr(args, name)
        if value < low or (high is not None and value > high):
            flag = "--" + name.replace("_", "-")
            ap.error(f"{flag} must be at least {low}, got {value}" if high is None
                     else f"{flag} must lie in {low}..{high}, got {value}")


def refuse_existing(prog, paths, force):
    """Exit with status 2 and a one-line message if one of ``paths`` exists and ``force`` is not set.

    Called before the work, so that a long run never ends in a refusal.
    """
    if force:
        return
    for path in map(os.fspath, paths):
        if os.path.exists(path):
            print(f"{prog}: error: {os.path.normpath(path)} exists (use --force to overwrite)", file=sys.stderr)
            sys.exit(2)


#: what matplotlib's savefig (``save``) and OpenCV's imwrite (``save_image``) are asked to write here
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def check_out_file(ap, path, force, suffixes, flag="--out"):
    """Usage errors (exit status 2), before the work, for an output file ``path``.

    A folder at ``path``, a suffix the writer does not know (matplotlib named
    the random suffix of its temporary file), a file where a parent folder
    should be, or an existing file without ``force``: each ended in a
    traceback after the whole run.  Missing parent folders are made when the
    file is written.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        ap.error(f"{flag} {path} is a folder; give a file name")
    if os.path.splitext(path)[1].lower() not in suffixes:
        ap.error(f"{flag} must end in {', '.join(suffixes)}, got {os.path.basename(path)!r}")
    parent = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        ap.error(f"{flag} {path}: {parent} is a file, not a folder")
    refuse_existing(ap.prog, [path], force)


def check_out_dir(ap, path, flag="--out"):
    """A usage error (exit status 2) where the output folder ``path`` exists as something else."""
    if path is not None and os.path.exists(path) and not os.path.isdir(path):
        ap.error(f"{flag} {path} exists and is not a folder")


def parse_args(argv, description, n, n_help, seed, out, min_n=1):
    """``--n``, ``--seed``, ``--out`` (a figure file) with these defaults and ``--force``.

    ``--n`` below ``min_n``, a negative seed, and an ``--out`` that
    :func:`check_out_file` refuses (an existing one without ``--force``) are
    usage errors.
    """
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--n", type=int, default=n, help=n_help)
    ap.add_argument("--seed", type=int, default=seed)
    ap.add_argument("--out", default=str(out))
    add_force(ap, "an existing --out file")
    args = ap.parse_args(argv)
    require_range(ap, args, n=(min_n, None), seed=(0, None))
    check_out_file(ap, args.out, args.force, FIGURE_SUFFIXES)
    return args


def pyplot():
    """matplotlib's pyplot on the off-screen Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path, dpi=110):
    """Write ``fig`` to ``path`` atomically (a half-written figure never replaces the committed one)."""
    from psom._io import atomic_path

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)


def save_image(rgb, path):
    """Write an RGB uint8 image to ``path`` (PNG by its suffix) atomically; SystemExit if OpenCV cannot."""
    import cv2

    from psom._io import atomic_path

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_path(path) as tmp:
        try:
            ok = cv2.imwrite(tmp, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        except cv2.error:  # no writer for the suffix
            ok = False
        if not ok:
            raise SystemExit(f"could not write {path} (OpenCV writes the format its suffix names: .png, .jpg, ...)")

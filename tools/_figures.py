"""What the README's figure scripts share: their arguments, matplotlib off-screen, the atomic write."""

from __future__ import annotations

import argparse


def parse_args(argv, description, n, n_help, seed, out, min_n=1):
    """``--n``, ``--seed`` and ``--out`` with these defaults; ``--n`` below ``min_n`` is a usage error."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--n", type=int, default=n, help=n_help)
    ap.add_argument("--seed", type=int, default=seed)
    ap.add_argument("--out", default=str(out))
    args = ap.parse_args(argv)
    if args.n < min_n:
        ap.error(f"--n must be at least {min_n}")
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

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)

#!/usr/bin/env python
"""Sweep the CNN detector's withholding threshold (``ambiguity_gap``) on validation renders.

    .venv/bin/python tools/detector_thresholds.py                 # 2000 renders of seed 102, the committed weights
    .venv/bin/python tools/detector_thresholds.py --n 400 --seed 101 --weights DIR/detector_cnn.pt

A tip whose stage-1 map has a second candidate within ``ambiguity_gap``
logits of its peak is not reported (``grefit.detect.cnn.AMBIGUITY_GAP``).
For each threshold this prints, over the visible tips of held-out renders
(``grefit.detect.evaluate.heldout_set``, the renders of ``grefit detect-eval``;
use seeds other than the evaluation's 7 and 11), the share of the reported
tips withheld, the gross errors (> 10 px) left, the mean and 95th-percentile
pixel error with the one-sided 95 % upper bound of each (a bootstrap over the
frames, ``--boot`` resamples, seeded), the miss rate and the false-tip rate.
Withholding only zeroes confidences, so one detection pass serves every
threshold.

The rule behind ``AMBIGUITY_GAP``: the smallest threshold of the sweep whose
upper bounds meet the issue's targets (mean <= 1.0 px, p95 <= 2.5 px), so
that a fresh held-out set meets them too, not merely the validation set on
average; the last line names it.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("__EGL_VENDOR_LIBRARY_FILENAMES", "/usr/share/glvnd/egl_vendor.d/50_mesa.json")

GAPS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
GROSS_PX = 10.0
TARGET_MEAN_PX, TARGET_P95_PX = 1.0, 2.5  # the detection issue's accuracy targets


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="held-out renders (default 2000)")
    ap.add_argument("--seed", type=int, default=102, help="their seed (default 102; not detect-eval's 7 or 11)")
    ap.add_argument("--weights", default=None, help="CNN weights (default: the committed ones)")
    ap.add_argument("--gaps", default=",".join(str(g) for g in GAPS), help="thresholds to try, comma-separated")
    ap.add_argument("--boot", type=int, default=1000, help="bootstrap resamples of the frames (default 1000)")
    args = ap.parse_args(argv)
    try:
        gaps = [float(g) for g in args.gaps.split(",") if g.strip()]
    except ValueError:
        ap.error(f"--gaps must be numbers separated by commas, got {args.gaps!r}")
    if not gaps or not all(np.isfinite(g) and g >= 0 for g in gaps):  # NaN would withhold every tip
        ap.error(f"--gaps must be numbers >= 0, got {args.gaps!r}")
    if args.n <= 0:
        ap.error(f"--n must be positive, got {args.n}")
    if args.boot <= 0:
        ap.error(f"--boot must be positive, got {args.boot}")

    import torch

    from grefit.detect.cnn import CNNDetector, _to_tensor, peak_gap, shrink
    from grefit.detect.evaluate import detect_all, heldout_set, reported

    images, tips, visible, hand = heldout_set(args.n, seed=args.seed, progress=True)
    det = CNNDetector.load(args.weights, threads=2, ambiguity_gap=None)
    d = detect_all(det, images)
    with torch.inference_mode():
        gap = np.concatenate([peak_gap(det.coarse(_to_tensor(shrink(images[j:j + 32], det.coarse.down)))[0])
                              for j in range(0, len(images), 32)])
    vis = visible & hand[:, None]
    hidden = hand[:, None] & ~visible
    err = np.linalg.norm(d.xy - tips, axis=-1)
    base = reported(d)
    print(f"{args.n} renders of seed {args.seed}: {int(vis.sum())} visible tips, {int(hidden.sum())} hidden")
    print("gap (logits) | withheld | gross > 10 px | mean px (95 % upper) | p95 px (95 % upper) | miss rate | false-tip rate")
    resamples = np.random.default_rng(0).integers(0, args.n, size=(args.boot, args.n))  # frames, drawn with replacement
    chosen = None
    for g in [None] + gaps:
        rep = base if g is None else base & (gap >= g)
        used = vis & rep
        e = err[used]
        withheld = (vis & base & ~rep).sum() / max(1, (vis & base).sum())
        stats, ok = "    n/a          |    n/a         ", False  # no tip reported
        if e.size:
            upper = _upper_bounds(err, used, resamples)
            stats = f"{e.mean():7.3f} ({upper[0]:6.3f}) | {np.percentile(e, 95):6.3f} ({upper[1]:6.3f})"
            ok = upper[0] <= TARGET_MEAN_PX and upper[1] <= TARGET_P95_PX
        if ok and g is not None and chosen is None:
            chosen = g
        print(f"{'none' if g is None else f'{g:g}':>12} | {withheld:8.2%} | {int((e > GROSS_PX).sum()):5d} | "
              f"{stats} | {(vis & ~rep).sum() / max(1, vis.sum()):9.4f} | "
              f"{(hidden & rep).sum() / max(1, hidden.sum()):.3f}")
    print("smallest threshold whose upper bounds meet mean <= 1.0 px and p95 <= 2.5 px: "
          + ("none of the sweep" if chosen is None else f"{chosen:g}"))
    return 0


def _upper_bounds(err, used, resamples, level=95.0):
    """One-sided ``level`` % bootstrap upper bounds of the mean and the 95th percentile of ``err[used]``.

    ``resamples`` (k, n) are frame indices drawn with replacement: the tips of
    a frame stay together, as they share its hand and its scene.
    """
    means, p95s = [], []
    for idx in resamples:
        e = err[idx][used[idx]]
        if e.size:
            means.append(e.mean())
            p95s.append(np.percentile(e, 95))
    return np.percentile(means, level), np.percentile(p95s, level)


if __name__ == "__main__":
    sys.exit(main())

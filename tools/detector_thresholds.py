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
that the detector meets them with 95 % confidence, not merely this draw of
validation frames (a single fresh set adds its own scatter and can still miss
by a little); the last line names it.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
os.environ.setdefault("__EGL_VENDOR_LIBRARY_FILENAMES", "/usr/share/glvnd/egl_vendor.d/50_mesa.json")

GAPS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
GROSS_PX = 10.0
TARGET_MEAN_PX, TARGET_P95_PX = 1.0, 2.5  # the detection issue's accuracy targets
# the table's header cells; each column is as wide as its header
COLUMNS = ("gap (logits)", "withheld", "gross > 10 px", "mean px (95 % upper)", "p95 px (95 % upper)",
           "miss rate", "false-tip rate")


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
    if args.seed < 0:
        ap.error(f"--seed must be non-negative, got {args.seed}")

    import torch

    from grefit.detect.cnn import CNNDetector, _to_tensor, peak_gap, shrink
    from grefit.detect.evaluate import detect_all, heldout_set, reported

    try:  # before the renders: a wrong path should not cost them
        det = CNNDetector.load(args.weights, threads=2, ambiguity_gap=None)
    except (OSError, ValueError) as e:  # the loader names the file and what it is not
        ap.error(f"--weights: {e}")
    images, tips, visible, hand = heldout_set(args.n, seed=args.seed, progress=True)
    d = detect_all(det, images)
    with torch.inference_mode():
        gap = np.concatenate([peak_gap(det.coarse(_to_tensor(shrink(images[j:j + 32], det.coarse.down)))[0])
                              for j in range(0, len(images), 32)])
    vis = visible & hand[:, None]
    hidden = hand[:, None] & ~visible
    err = np.linalg.norm(d.xy - tips, axis=-1)
    base = reported(d)
    print(f"{args.n} renders of seed {args.seed}: {int(vis.sum())} visible tips, {int(hidden.sum())} hidden")
    print(" | ".join(COLUMNS))
    chosen = None
    for g in [None] + gaps:
        rep = base if g is None else base & (gap >= g)
        used = vis & rep
        e = err[used]
        withheld = (vis & base & ~rep).sum() / max(1, (vis & base).sum())
        mean = p95 = "n/a"  # no tip reported
        if e.size:
            upper = _upper_bounds(err, used, args.boot)
            mean, p95 = (f"{s:.3f} ({u:.3f})" for s, u in zip((e.mean(), np.percentile(e, 95)), upper))
            # a NaN bound (no resample held a reported tip) meets nothing
            if upper[0] <= TARGET_MEAN_PX and upper[1] <= TARGET_P95_PX and g is not None:
                chosen = g if chosen is None else min(chosen, g)  # --gaps may come in any order
        cells = ("none" if g is None else f"{g:g}", f"{withheld:.2%}", str(int((e > GROSS_PX).sum())), mean, p95,
                 f"{(vis & ~rep).sum() / max(1, vis.sum()):.4f}", f"{(hidden & rep).sum() / max(1, hidden.sum()):.3f}")
        print(" | ".join(c.rjust(len(h)) for c, h in zip(cells, COLUMNS)))
    print(f"smallest threshold whose upper bounds meet mean <= {TARGET_MEAN_PX} px and p95 <= {TARGET_P95_PX} px: "
          + ("none of the sweep" if chosen is None else f"{chosen:g}"))
    return 0


def _resamples(n, k, seed=0):
    """``k`` resamples of ``n`` frames, drawn with replacement, seeded: (n,) frame indices each.

    One at a time, so that ``--boot`` costs time, not memory; the same ``seed``
    gives every threshold the same resamples.
    """
    rng = np.random.default_rng(seed)
    for _ in range(k):
        yield rng.integers(0, n, size=n)


def _upper_bounds(err, used, boot, level=95.0, seed=0):
    """One-sided ``level`` % bootstrap upper bounds of the mean and the 95th percentile of ``err[used]``.

    ``err``, ``used`` (n, 5): per-tip pixel errors and whether a tip counts.
    ``boot`` resamples of the frames (:func:`_resamples`), so that the tips of
    a frame stay together, as they share its hand and its scene; a resample
    holding no counted tip has no statistic and is left out.  Returns (mean
    bound, p95 bound) in px, NaN where no resample held a counted tip.
    """
    means, p95s = [], []
    for idx in _resamples(len(err), boot, seed):
        e = err[idx][used[idx]]
        if e.size:
            means.append(e.mean())
            p95s.append(np.percentile(e, 95))
    if not means:
        return np.nan, np.nan
    return np.percentile(means, level), np.percentile(p95s, level)


if __name__ == "__main__":
    sys.exit(main())

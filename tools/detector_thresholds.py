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
pixel error, the miss rate and the false-tip rate.  Withholding only zeroes
confidences, so one detection pass serves every threshold.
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="held-out renders (default 2000)")
    ap.add_argument("--seed", type=int, default=102, help="their seed (default 102; not detect-eval's 7 or 11)")
    ap.add_argument("--weights", default=None, help="CNN weights (default: the committed ones)")
    ap.add_argument("--gaps", default=",".join(str(g) for g in GAPS), help="thresholds to try, comma-separated")
    args = ap.parse_args(argv)
    try:
        gaps = [float(g) for g in args.gaps.split(",") if g.strip()]
    except ValueError:
        ap.error(f"--gaps must be numbers separated by commas, got {args.gaps!r}")
    if not gaps or not all(np.isfinite(g) and g >= 0 for g in gaps):  # NaN would withhold every tip
        ap.error(f"--gaps must be numbers >= 0, got {args.gaps!r}")
    if args.n <= 0:
        ap.error(f"--n must be positive, got {args.n}")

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
    print("gap (logits) | withheld | gross > 10 px | mean px | p95 px | miss rate | false-tip rate")
    for g in [None] + gaps:
        rep = base if g is None else base & (gap >= g)
        e = err[vis & rep]
        withheld = (vis & base & ~rep).sum() / max(1, (vis & base).sum())
        stats = f"{e.mean():7.3f} | {np.percentile(e, 95):6.3f}" if e.size else "    n/a |    n/a"  # no tip reported
        print(f"{'none' if g is None else f'{g:g}':>12} | {withheld:8.2%} | {int((e > GROSS_PX).sum()):5d} | "
              f"{stats} | {(vis & ~rep).sum() / max(1, vis.sum()):9.4f} | "
              f"{(hidden & rep).sum() / max(1, hidden.sum()):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

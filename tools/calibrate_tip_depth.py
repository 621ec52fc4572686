"""Calibrate the stereo measurement model of the fingertips: data/stereo_calibration.json.

A template matched around a fingertip sees the spherical cap's shaded surface
(at the tip's depth) and the cap's outline, whose disparity is that of the
cap's centre; the measured disparity lies in between:

    d_measured = d_tip + k (d_centre - d_tip)

This tool renders random coupled postures with the default rig and palm
placement, measures the disparity at the true fingertip pixels of the tips
visible in both views (``grefit.stereo.TipStereo``), and fits ``k`` by
iteratively reweighted least squares (Huber).  The PSOMs then embed the point
stereo observes (``grefit.posture``), so the bias does not reach the angles.

    .venv/bin/python tools/calibrate_tip_depth.py [--n 300] [--seed 7] [--half 5] [--write [--force]]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def measure(n, seed, stereo_options, batch=50):
    from grefit.evaluation import random_test_postures, render_pairs
    from grefit.hand import FINGERS, HandModel
    from grefit.rig import default_palm_pose, default_rig
    from grefit.stereo import TipStereo, depth_range_for

    hand = HandModel()
    rig, palm = default_rig(), default_palm_pose()
    opts = {"depth_range": depth_range_for(palm)}
    opts.update(stereo_options)
    st = TipStereo(rig, **opts)
    radius = np.array([float(np.asarray(hand.radii[f])[-1]) for f in FINGERS])
    angles = random_test_postures(n, seed, hand)
    y, x, ok_all = [], [], []
    for s in range(0, n, batch):
        a = angles[s:s + batch]
        lefts, rights, labels = render_pairs(a, rig, palm)
        px = np.stack([l["pixels_left"] for l in labels])
        vis = np.stack([l["visible"] & l["visible_right"] for l in labels])
        m = st.measure(lefts, rights, px, valid=vis)
        frames = hand.forward(a)
        axis = np.stack([frames[:, 1 + 3 * f + 2, :3, 1] for f in range(5)], axis=1)
        tips_h = hand.fingertips(a)
        cen_c = palm.apply(tips_h - radius[None, :, None] * axis)
        tip_c = palm.apply(tips_h)
        d_tip = st.disparity_of(tip_c.reshape(-1, 3)).reshape(-1, 5)
        d_cen = st.disparity_of(cen_c.reshape(-1, 3)).reshape(-1, 5)
        use = m.ok & vis
        y.append((m.disparity - d_tip)[use])
        x.append((d_cen - d_tip)[use])
        ok_all.append((use.sum(), vis.sum()))
    return np.concatenate(x), np.concatenate(y), np.sum(ok_all, axis=0)


def fit_huber(x, y, delta=0.5, iters=20):
    """k minimising the Huber loss of y - k x (IRLS)."""
    w = np.ones_like(x)
    k = 0.0
    for _ in range(iters):
        k = float((w * x * y).sum() / max((w * x * x).sum(), 1e-12))
        r = np.abs(y - k * x)
        w = np.where(r <= delta, 1.0, delta / np.maximum(r, 1e-12))
    return k


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=300, help="random postures (default 300)")
    ap.add_argument("--seed", type=int, default=7, help="seed (default 7; evaluate uses others)")
    ap.add_argument("--half", type=int, default=5, help="template half size of TipStereo (default 5)")
    ap.add_argument("--write", action="store_true", help="write data/stereo_calibration.json")
    ap.add_argument("--force", action="store_true", help="with --write: replace an existing data/stereo_calibration.json")
    args = ap.parse_args(argv)
    from tools._figures import refuse_existing, require_range

    require_range(ap, args, n=(1, None), half=(2, None), seed=(0, None))  # half: TipStereo's smallest template
    path = ROOT / "data" / "stereo_calibration.json"
    if args.write:  # before the measurement: a refusal costs nothing
        refuse_existing(ap.prog, [path], args.force)
    options = {"half": args.half}
    x, y, (n_used, n_vis) = measure(args.n, args.seed, options)
    if len(x) == 0:  # e.g. a template wider than the fingertips' neighbourhood: nothing to fit (an IndexError)
        print(f"{ap.prog}: error: no tip of {n_vis} visible was measured with --half {args.half}; nothing to fit",
              file=sys.stderr)
        return 2
    k = fit_huber(x, y)
    res0, res1 = np.abs(y), np.abs(y - k * x)
    doc = {
        "tip_depth_mix": round(k, 4),
        "stereo_options": options,
        "model": "d_measured = d_tip + k (d_centre - d_tip); disparities in pixels of the rectified left view",
        "fit": {
            "n_postures": args.n, "seed": args.seed, "n_tips": int(n_used), "n_visible_tips": int(n_vis),
            "abs_error_px_before": {"median": float(np.median(res0)), "mean": float(res0.mean()),
                                    "p90": float(np.percentile(res0, 90))},
            "abs_error_px_after": {"median": float(np.median(res1)), "mean": float(res1.mean()),
                                   "p90": float(np.percentile(res1, 90))},
        },
        "command": f"tools/calibrate_tip_depth.py --n {args.n} --seed {args.seed} --half {args.half} --write",
    }
    print(json.dumps(doc, indent=2))
    if args.write:
        from grefit.rig import atomic_write

        text = json.dumps(doc, indent=2) + "\n"
        atomic_write(path, lambda tmp: Path(tmp).write_text(text))
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

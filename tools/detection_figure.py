"""docs/detection.png: the detectors on held-out renders, as ``grefit detect-eval`` measures them.

Left: crops of held-out left views (640x480) round visible fingertips, the
true tip (green circle), the CNN's answer (magenta cross) and the LLM
baseline's (cyan x, where it falls inside the crop); the top row five tips
drawn at random, the bottom row the CNN's five largest errors. Right: the
share of visible tips within a pixel error, per detector, with the CNN's
targets (mean 1.0 px, 95th percentile 2.5 px) marked.

    .venv/bin/python tools/detection_figure.py [--n 500] [--seed 7] [--out docs/detection.png] [--force]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CROP = 96  # side of an example crop, image pixels


def _errors(detector, images, tips, visible, hand):
    """Pixel errors on the visible tips a detector reports (detect-eval's rule), NaN elsewhere; and its xy."""
    from grefit.detect.evaluate import detect_all, reported_errors

    det = detect_all(detector, images)
    return reported_errors(det, tips, visible, hand), det.xy


def _crop(image, centre):
    h, w = image.shape[:2]
    x0 = int(np.clip(round(centre[0]) - CROP // 2, 0, w - CROP))
    y0 = int(np.clip(round(centre[1]) - CROP // 2, 0, h - CROP))
    return image[y0:y0 + CROP, x0:x0 + CROP], np.array([x0, y0], float)


def main(argv=None):
    from tools._figures import parse_args, pyplot, save

    args = parse_args(argv, "detection figure for the README", 500,
                      "held-out frames (default 500, as the README's seed-7 row)", 7, ROOT / "docs" / "detection.png",
                      min_n=10)
    plt = pyplot()
    import torch

    from grefit.detect import CNNDetector, LLMDetector
    from grefit.detect.evaluate import heldout_set
    from grefit.hand import FINGERS

    torch.set_num_threads(2)
    images, tips, visible, hand = heldout_set(args.n, args.seed, progress=True)
    cnn_err, cnn_xy = _errors(CNNDetector.load(), images, tips, visible, hand)
    llm_err, llm_xy = _errors(LLMDetector.load(), images, tips, visible, hand)

    rng = np.random.default_rng(args.seed)
    ok = np.argwhere(np.isfinite(cnn_err))
    k = min(5, len(ok))  # a tiny set may report fewer tips
    typical = ok[rng.choice(len(ok), k, replace=False)]
    worst = ok[np.argsort(cnn_err[ok[:, 0], ok[:, 1]])[::-1][:k]]

    fig = plt.figure(figsize=(14, 5.2))
    grid = fig.add_gridspec(2, 7, width_ratios=[1, 1, 1, 1, 1, 0.12, 3.4])
    for row, picks in enumerate((typical, worst)):
        for col, (i, k) in enumerate(picks):
            ax = fig.add_subplot(grid[row, col])
            crop, org = _crop(images[i], 0.5 * (tips[i, k] + cnn_xy[i, k]))
            ax.imshow(crop, extent=(-0.5, CROP - 0.5, CROP - 0.5, -0.5))
            t, c, m = tips[i, k] - org, cnn_xy[i, k] - org, llm_xy[i, k] - org
            ax.plot(*t, "o", mfc="none", mec="lime", ms=9, mew=1.5)
            ax.plot(*c, "+", color="magenta", ms=11, mew=1.8)
            if np.all((m >= 0) & (m < CROP)):
                ax.plot(*m, "x", color="cyan", ms=8, mew=1.5)
            ax.set_xlim(-0.5, CROP - 0.5)
            ax.set_ylim(CROP - 0.5, -0.5)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{FINGERS[k]}: {cnn_err[i, k]:.1f} px", fontsize=9)
            if col == 0:
                ax.set_ylabel("random tips" if row == 0 else "largest CNN errors", fontsize=9)
    ax = fig.add_subplot(grid[:, 6])
    for name, err, colour in (("CNN", cnn_err, "magenta"), ("LLM baseline", llm_err, "tab:cyan")):
        e = np.sort(err[np.isfinite(err)])
        ax.semilogx(np.maximum(e, 1e-2), np.arange(1, len(e) + 1) / len(e), color=colour,
                    label=f"{name}: mean {e.mean():.3f}, p95 {np.percentile(e, 95):.3f} px")
    ax.axvline(2.5, color="grey", ls="--", lw=1)
    ax.axhline(0.95, color="grey", ls=":", lw=1)
    ax.text(2.7, 0.5, "target p95\n2.5 px", color="grey", fontsize=8)
    ax.set_xlim(0.05, 500)
    ax.set_ylim(0, 1.0)
    ax.set_xlabel("pixel error at 640×480 (log scale)")
    ax.set_ylabel("share of the visible tips it reports")
    ax.set_title(f"held-out renders: {args.n} frames, seed {args.seed}, "
                 f"{int(np.sum(visible & hand[:, None]))} visible tips", fontsize=10)
    ax.legend(loc="lower right", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    fig.text(0.01, 0.01, "green circle: true tip; magenta +: CNN; cyan x: LLM baseline (where inside the crop); "
             f"crops {CROP}×{CROP} px", fontsize=8)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    save(fig, args.out)
    print(f"wrote {args.out}: CNN mean {np.nanmean(cnn_err):.3f} px, LLM mean {np.nanmean(llm_err):.3f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Render the README's stereo pair: docs/stereo_pair.png.

Left and right views of the default rig side by side, the hand in the ``--gesture``
posture (default point) slightly turned out of the fronto-parallel pose; each fingertip label
is marked (green circle: visible in that view, red cross: covered).

Usage: python tools/render_stereo_figure.py [--out docs/stereo_pair.png] [--gesture NAME] [--force]

An existing --out file is kept unless --force; the figure is written atomically.
"""

from __future__ import annotations

import argparse
import os
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from grefit.render import Renderer, RenderStyle  # noqa: E402
from grefit.rig import PalmPose, default_palm_pose, default_rig  # noqa: E402
from grefit.synth import GESTURES, render_stereo  # noqa: E402
from tools._figures import IMAGE_SUFFIXES, add_force, check_out_file, save_image  # noqa: E402


def annotate(img, pixels, visible):
    out = np.ascontiguousarray(img)
    for (u, v), vis in zip(pixels, visible):
        c = (int(round(u * 4)), int(round(v * 4)))
        if vis:
            cv2.circle(out, c, 28, (40, 220, 60), 2, cv2.LINE_AA, shift=2)
        else:
            d = 20
            cv2.line(out, (c[0] - d, c[1] - d), (c[0] + d, c[1] + d), (230, 40, 40), 2, cv2.LINE_AA, shift=2)
            cv2.line(out, (c[0] - d, c[1] + d), (c[0] + d, c[1] - d), (230, 40, 40), 2, cv2.LINE_AA, shift=2)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "docs", "stereo_pair.png"))
    ap.add_argument("--gesture", default="point", choices=sorted(GESTURES))
    add_force(ap, "an existing --out file")
    args = ap.parse_args(argv)
    check_out_file(ap, args.out, args.force, IMAGE_SUFFIXES)
    rig, base = default_rig(), default_palm_pose()
    turn = cv2.Rodrigues(np.radians([12.0, -20.0, 0.0]))[0]  # about the hand's x and y axes
    palm = PalmPose(base.R @ turn, base.t + [0.0, 0.0, -0.02])
    style = RenderStyle(background="plain", background_rgb=(0.18, 0.2, 0.24), light_dir=(-0.4, -0.6, -1.0))
    left, right, label = render_stereo(GESTURES[args.gesture], rig, palm, style, Renderer(*rig.image_size))
    pair = np.hstack([
        annotate(left, label["pixels_left"], label["visible"]),
        np.full((rig.height, 8, 3), 255, np.uint8),
        annotate(right, label["pixels_right"], label["visible_right"]),
    ])
    save_image(pair, args.out)
    print(f"wrote {os.path.normpath(args.out)} ({os.path.getsize(args.out) // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

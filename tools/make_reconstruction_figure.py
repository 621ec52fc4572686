"""docs/reconstruction.png: hand postures and their reconstruction (after the paper's Fig. 11).

Each column is the last frame of a short rendered clip (12 frames) in which
the hand moves from a relaxed posture into a named gesture, processed as
``grefit process`` does (warm starts; a digit whose tip is not found holds
its last angles).  Top row: the left camera image with the detected
fingertips marked (green: measured, red: not found / hidden, the digit
held); bottom row: the hand model rendered at the recovered angles.

    .venv/bin/python tools/make_reconstruction_figure.py [--detector cnn|llm|oracle] [--out docs/reconstruction.png] [--force]

An existing --out file is kept unless --force; the figure is written atomically.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

GESTURE_NAMES = ("pinch", "victory", "relaxed", "point")


def main(argv=None):
    ap = argparse.ArgumentParser(description="reconstruction figure for the README")
    ap.add_argument("--detector", choices=("cnn", "llm", "oracle"), default="cnn")
    ap.add_argument("--out", default=str(ROOT / "docs" / "reconstruction.png"))
    ap.add_argument("--cell", type=int, default=240, help="width of one image in the figure (px)")
    ap.add_argument("--seed", type=int, default=5)
    from tools._figures import IMAGE_SUFFIXES, add_force, check_out_file, require_range, save_image

    add_force(ap, "an existing --out file")
    args = ap.parse_args(argv)
    require_range(ap, args, cell=(16, None), seed=(0, None))
    check_out_file(ap, args.out, args.force, IMAGE_SUFFIXES)

    from grefit.detect.common import Detections
    from grefit.evaluation import render_pairs
    from grefit.hand import HandModel
    from grefit.pipeline import Pipeline, load_detector
    from grefit.render import Renderer
    from grefit.rig import default_palm_pose, default_rig
    from grefit.synth import GESTURES

    rig, palm = default_rig(), default_palm_pose()
    rng = np.random.default_rng(args.seed)
    hand_angles = np.stack([GESTURES[n] for n in GESTURE_NAMES])
    # a little natural variation on the named gestures, kept within the limits and coupled
    hand = HandModel()
    hand_angles = hand.clip(hand.couple(hand_angles + rng.normal(0.0, 4.0, hand_angles.shape)))
    det = None if args.detector == "oracle" else load_detector(args.detector)
    pipe = Pipeline(rig, palm, det)
    t = np.linspace(0.0, 1.0, 12)[:, None]
    last = []
    for goal in hand_angles:
        clip = hand.couple((1 - t) * GESTURES["relaxed"][None, :] + t * goal[None, :])
        lefts, rights, labels = render_pairs(clip, rig, palm)
        dets = right = None
        if det is None:  # the true tip pixels in both views
            dets, right = (Detections(np.stack([l[f"pixels_{v}"] for l in labels]).astype(float),
                                      np.stack([l[key] for l in labels]).astype(float), np.ones(len(labels), bool))
                           for v, key in (("left", "visible"), ("right", "visible_right")))
        pipe.reset()
        r = pipe.process(np.arange(len(labels)), lefts, rights, detections=dets, right_detections=right)
        last.append((lefts[-1], labels[-1], r.detections_px[-1], r.found[-1], r.angles_deg[-1], r.tips_cam[-1]))
    lefts, labels, det_px, found, angles, tips = (list(x) for x in zip(*last))
    ren = Renderer(*rig.image_size)
    w, h = rig.image_size
    scale = args.cell / w
    top, bottom = [], []
    for i in range(len(labels)):
        img = lefts[i].copy()
        for f in range(5):
            u, v = det_px[i][f]
            if np.all(np.isfinite([u, v])):
                colour = (40, 220, 60) if found[i][f] else (230, 40, 40)
                cv2.circle(img, (int(round(u)), int(round(v))), 7, colour, 2, lineType=cv2.LINE_AA)
        rec = ren.render(angles[i], rig, "left", palm).rgb
        size = (args.cell, int(round(h * scale)))
        top.append(cv2.resize(img, size, interpolation=cv2.INTER_AREA))
        bottom.append(cv2.resize(rec, size, interpolation=cv2.INTER_AREA))
    fig = np.vstack([np.hstack(top), np.hstack(bottom)])
    cv2.putText(fig, f"input (left view), tips: {args.detector}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (255, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(fig, "reconstruction (20 joint angles)", (6, top[0].shape[0] + 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                (255, 255, 255), 1, cv2.LINE_AA)
    out = Path(args.out)
    save_image(fig, out)
    gt = np.stack([l["fingertips_cam"] for l in labels])
    err = 1000.0 * np.linalg.norm(np.stack(tips) - gt, axis=2)
    print(f"wrote {out} ({out.stat().st_size // 1024} KiB); fingertip errors (mm) per posture (* not found):")
    for name, e, f in zip(GESTURE_NAMES, err, found):
        print(f"  {name:<8} " + " ".join(f"{x:5.1f}{'' if ok else '*'}" for x, ok in zip(e, f)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``grefit demo``: synthesise a short stereo clip, process it, show how well it went.

1. ``grefit synth`` a smooth random hand motion with the default rig and palm
   placement into ``out/demo/`` (left.mp4, right.mp4, rig.yaml, labels.json);
2. ``grefit process`` it with ``--render`` (angles.csv, fingertips.csv,
   summary.json and reconstruction.mp4: the input beside the reconstruction);
3. compare the written angles with the clip's ground truth, and evaluate the
   pipeline on a few random postures (``grefit evaluate``), and print both.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from psom._cli import UsageError, check_seed

from ..stereo import DEFAULT_STEREO_MODE


def add_arguments(p):
    p.add_argument("--out", default="out/demo", metavar="DIR", help="output folder (default out/demo)")
    p.add_argument("--frames", type=int, default=60, metavar="N", help="clip length (default 60)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--detector", choices=("cnn", "llm", "oracle"), default="cnn",
                   help="fingertip detector; oracle = the clip's true tip pixels (default cnn)")
    p.add_argument("--n-eval", type=int, default=100, metavar="N", help="random postures to evaluate (default 100; 0: none)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--force", action="store_true",
                   help="write into an --out folder that holds files of something other than an earlier demo")


#: Marks a folder as the demo's own: a later demo may overwrite what it holds without --force.
MARKER = ".grefit-demo"


def check_out_folder(out, force):
    """UsageError unless ``out`` is new, empty, an earlier demo's folder, or ``force`` is given."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).exists() and not force:
        raise UsageError(f"{out} holds files that an earlier demo did not write (use --force to write into it)")


def clip_accuracy(out_dir, hand=None):
    """Errors of ``out_dir``'s angles.csv / fingertips.csv against its labels.json."""
    from ..hand import FINGERS, HandModel
    from ..posture import finger_joint_index
    from ._inputs import load_angles_csv

    hand = hand or HandModel()
    out_dir = Path(out_dir)
    doc = json.loads((out_dir / "labels.json").read_text())
    frames, angles = load_angles_csv(out_dir / "angles.csv", hand)
    labels = {int(f["frame"]): f for f in doc["frames"]}
    found = np.zeros((len(frames), 5), bool)
    tips = np.zeros((len(frames), 5, 3))
    row_of = {int(f): i for i, f in enumerate(frames)}
    with open(out_dir / "fingertips.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            i, f = row_of[int(row["frame"])], FINGERS.index(row["finger"])
            found[i, f] = row["found"] == "1"
            tips[i, f] = [float(row["x"]), float(row["y"]), float(row["z"])]
    gt_tips = np.array([labels[int(f)]["fingertips_cam"] for f in frames])
    gt_ang = np.array([labels[int(f)]["angles_deg"] for f in frames])
    vis = np.array([np.asarray(labels[int(f)]["visible"]) & np.asarray(labels[int(f)]["visible_right"]) for f in frames])
    err = 1000.0 * np.linalg.norm(tips - gt_tips, axis=2)
    aerr = np.stack([np.abs(angles[:, finger_joint_index(f)] - gt_ang[:, finger_joint_index(f)]) for f in range(5)], 1)
    used = vis & found
    return {
        "n_frames": int(len(frames)),
        "visible_tips": int(vis.sum()),
        "measured_tips": int(used.sum()),
        "fingertip_mean_mm": float(err[used].mean()) if used.any() else None,
        "fingertip_max_mm": float(err[used].max()) if used.any() else None,
        "angle_mean_deg": float(aerr[used].mean()) if used.any() else None,
        "all_tips_mean_mm": float(err.mean()),
    }


def run(args):
    from . import evaluate as evaluate_cmd
    from . import process as process_cmd
    from . import synth as synth_cmd
    from ._inputs import make_out_dir

    if args.frames <= 0:
        raise UsageError(f"--frames must be positive, got {args.frames}")
    if args.n_eval < 0:
        raise UsageError(f"--n-eval must not be negative, got {args.n_eval}")
    check_seed(args.seed)
    out = Path(args.out)
    check_out_folder(out, args.force)
    make_out_dir(out)
    (out / MARKER).touch()
    oracle = args.detector == "oracle"
    synth_cmd.run(argparse.Namespace(out_dir=str(out), frames=args.frames, seed=args.seed, rig=None, postures=None,
                                     fps=30.0, palm=None, background="plain", noise=0.0, blur=0.0, force=True,
                                     quiet=args.quiet))
    process_cmd.run(argparse.Namespace(left=str(out / "left.mp4"), right=str(out / "right.mp4"), side_by_side=False,
                                       rig=str(out / "rig.yaml"), palm=None, out=str(out), render=True, mono=False,
                                       force=True, detector=None if oracle else args.detector,
                                       labels=str(out / "labels.json") if oracle else None, refine=0, batch=32,
                                       no_right_check=False, stereo=DEFAULT_STEREO_MODE,
                                       quiet=args.quiet))
    acc = clip_accuracy(out)
    summary = json.loads((out / "summary.json").read_text())
    print()
    print(f"clip: {acc['n_frames']} frames, {acc['measured_tips']} of {acc['visible_tips']} visible fingertips measured")
    print(f"  fingertip error mean {acc['fingertip_mean_mm']:.2f} mm, max {acc['fingertip_max_mm']:.2f} mm; "
          f"angle error mean {acc['angle_mean_deg']:.2f} deg" if acc["measured_tips"] else "  no fingertip measured")
    if summary.get("frames_per_second"):
        print(f"  processing {summary['frames_per_second']:.0f} stereo pairs/s (decode + detect + stereo + PSOM, "
              "after a warm-up batch)")
    print(f"  outputs in {out}/: angles.csv fingertips.csv summary.json reconstruction.mp4")
    if args.n_eval > 0:
        from ..evaluation import evaluate_postures, random_test_postures
        from ..rig import default_palm_pose, default_rig

        s = evaluate_postures(random_test_postures(args.n_eval, args.seed + 1), default_rig(), default_palm_pose(),
                              detector=args.detector, progress=not args.quiet)
        print()
        print(evaluate_cmd.format_summary(s))
    return 0

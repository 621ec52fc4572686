"""``grefit synth OUT_DIR``: synthetic stereo video with per-frame ground truth.

Writes ``left.mp4``, ``right.mp4`` (mp4v), ``rig.yaml`` (the rig used) and
``labels.json`` (:func:`grefit.synth.render_stereo` labels, one per frame),
each atomically; existing files are kept unless ``--force``.  ``--hand-length``
sets the rendered hand's size (default 185 mm); labels.json records it as
``hand_length_mm``.

The videos are mp4v at OpenCV's fixed bit rate (about 0.5 bit per pixel,
not adjustable through ``cv2.VideoWriter``): on the plain background the
decoded frames are within about 41 dB PSNR of the renders. The labels come
from the geometry, not from the decoded images.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from psom._cli import UsageError, check_seed

from ._inputs import add_hand_length_argument, hand_from_args

OUTPUTS = ("left.mp4", "right.mp4", "rig.yaml", "labels.json")


def add_arguments(p):
    p.add_argument("out_dir", metavar="OUT_DIR", help="output folder (created if missing)")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="number of frames (default 60; with --postures, one frame per posture)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--rig", metavar="RIG.yaml", help="stereo rig, OpenCV FileStorage YAML (default data/rig.yaml)")
    p.add_argument("--postures", metavar="POSTURES.json",
                   help="JSON list of {joint name: degrees} objects, one frame each (missing joints are 0)")
    p.add_argument("--fps", type=float, default=30.0, metavar="F", help="frame rate (default 30)")
    add_hand_length_argument(p, "the rendered hand (recorded in labels.json)")
    p.add_argument("--palm", metavar="PALM.json", help="palm pose hand -> left camera (default data/palm_pose.json)")
    p.add_argument("--background", choices=("plain", "noise", "clutter"), default="plain", help="background (default plain)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--noise", type=float, default=0.0, metavar="SIGMA", help="sensor noise sigma, 8-bit units (default 0)")
    p.add_argument("--blur", type=float, default=0.0, metavar="SIGMA", help="blur sigma, pixels (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")


def _postures(args, hand):
    from ..synth import smooth_trajectory
    from ._inputs import load_postures_json

    if args.postures:
        angles = load_postures_json(args.postures, hand)
        if args.frames is not None and args.frames != len(angles):  # the file decides: one frame per posture
            raise UsageError(f"--frames {args.frames} does not match the {len(angles)} posture(s) of {args.postures} "
                             "(one frame per posture; leave --frames out)")
        return angles
    n = 60 if args.frames is None else args.frames
    if n <= 0:
        raise UsageError(f"--frames must be positive, got {n}")
    return smooth_trajectory(n, np.random.default_rng(args.seed), fps=args.fps, hand=hand)


def run(args):
    from tqdm import tqdm

    from ..hand import FINGERS, JOINT_NAMES
    from ..render import Renderer, RenderError, RenderStyle
    from ..rig import atomic_write
    from ..synth import label_to_json, render_stereo
    from ..video import VideoSink
    from ._inputs import check_fps, check_writable, load_palm_pose, load_rig, make_out_dir, note_radians

    check_seed(args.seed)
    hand = hand_from_args(args)
    check_fps(args.fps)
    for option, v in (("--noise", args.noise), ("--blur", args.blur)):  # nan / inf were RenderStyle's traceback
        if not (np.isfinite(v) and v >= 0):
            raise UsageError(f"{option} must be a finite number >= 0, got {v!r}")
    out = Path(args.out_dir)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} exists and is not a folder")
    rig, palm = load_rig(args.rig), load_palm_pose(args.palm)
    if rig.width % 2 or rig.height % 2:  # OpenCV's mp4v writer would cut the frames to another size than the rig's
        raise UsageError(f"rig: {args.rig or 'data/rig.yaml'}: the image size is {rig.width}x{rig.height}, but mp4v "
                         f"video holds only even widths and heights")
    angles = _postures(args, hand)
    check_writable([out / name for name in OUTPUTS], args.force)
    try:
        renderer = Renderer(*rig.image_size, hand=hand)
    except (RenderError, ValueError) as e:  # no EGL, or views larger than this OpenGL renders
        raise UsageError(str(e)) from None
    make_out_dir(out)  # after the renderer: a refused run leaves no folder behind
    if args.postures:
        note_radians(angles, args.postures)
    style = RenderStyle(background=args.background, noise_sigma=args.noise, blur_sigma=args.blur, seed=args.seed)
    rng = np.random.default_rng(args.seed + 1)
    labels = []
    try:  # the sinks drop their partial files on any error, so nothing half-written is left
        with VideoSink(out / "left.mp4", args.fps, rig.image_size) as left, \
                VideoSink(out / "right.mp4", args.fps, rig.image_size) as right:
            for i, a in enumerate(tqdm(angles, desc="synth", unit="frame", mininterval=0.5,
                                       disable=getattr(args, "quiet", False))):
                lrgb, rrgb, label = render_stereo(a, rig, palm, style, renderer, rng, hand=hand)
                left.write(lrgb)
                right.write(rrgb)
                labels.append(label_to_json(label, frame=i))
    except OSError as e:
        raise UsageError(f"cannot write the videos: {e}") from None
    doc = {
        "format": "grefit-labels-1",
        "n_frames": len(labels),
        "fps": args.fps,
        "seed": args.seed,
        "rig": "rig.yaml",
        "videos": {"left": "left.mp4", "right": "right.mp4"},
        "joint_names": list(JOINT_NAMES),
        "fingers": list(FINGERS),
        "units": {"angles": "degrees", "lengths": "metres, left camera frame unless noted", "pixels": "OpenCV (u, v)"},
        "fingertip": "far end of the distal segment on its axis (its surface pole), grefit.hand",
        "hand_length_mm": hand.hand_length_mm,
        "frames": labels,
    }
    text = json.dumps(doc, separators=(",", ":"))
    try:  # a full disk: one line, not a traceback (the videos stay; with --force, the old labels are not kept beside them)
        rig.save(out / "rig.yaml")
        atomic_write(out / "labels.json", lambda tmp: Path(tmp).write_text(text))
    except OSError as e:
        for name in ("left.mp4", "right.mp4"):
            (out / name).unlink(missing_ok=True)
        raise UsageError(f"cannot write the clip: {e.strerror or e}") from None
    print(f"wrote {len(labels)} frames to {out}/ ({', '.join(OUTPUTS)})")
    return 0
